"""EMPS: which disturbance model the bootstrap's replicates must carry on a real record (issue 10).

The EMPS benchmark (datasets/EMPS, a real ball-screw drive) is fitted by the rigid stage; its
0.95 intervals are then made by the parametric bootstrap with the two disturbance models of
`IntervalSettings.noise_spectrum`: "white" (the level that matches the logged command residual
below 20 Hz) and "shaped" (the logged residual's octave-band spectrum, `identify/noise_shape.py`).
Printed, for the record's command residual (logged u minus the noise-free replay), the power per
band of the log, of one white replicate and of one shaped replicate; then for K, c_v, f_c and the
offset: the rigid stage's own standard deviation (white residual), the Newey-West (HAC)
standard deviation of the same IDIM-IV estimate at several lags (the regression's design and
residual are captured from `identify.rigid._iv`, the estimator's last step), each bootstrap's
replicate spread, its interval, and whether it holds the benchmark's published estimate
(another estimator's, IDIM-LS, with its own standard deviation; docs/model.md converts them).

    python experiments/emps_intervals.py [--replicates 20]

Takes about 10 s. experiments/README.md records the output under "Interval coverage", EMPS.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from mill_ident.campaign import load_campaign
from mill_ident.identify import noise_shape, rigid
from mill_ident.identify.bootstrap import campaign_rig, compute_intervals, estimate_noise_level
from mill_ident.identify.interval_settings import IntervalSettings
from mill_ident.identify.pipeline import FitConfig, fit, point_fit
from mill_ident.model import replay

EMPS = Path(__file__).resolve().parents[1] / "datasets" / "EMPS"
#: docs/model.md "Real data: the EMPS benchmark", and PROVENANCE.md's standard deviations, / gtau.
PUBLISHED = {"K": (369.58, 369.58 * 0.1085 / 95.1089), "c_v": (0.0057895, 0.0057895 * 1.1460 / 203.5034),
             "f_c": (0.58018, 0.58018 * 0.1012 / 20.3935), "offset": (-0.090035, 0.090035 * 0.0444 / 3.1648)}
LAGS = (5, 20, 50, 100)


def newey_west_std(lags: tuple[int, ...]) -> dict[int, np.ndarray]:
    """HAC standard deviations of (K, c_v, f_c, offset) of the IDIM-IV estimate at each Bartlett lag."""
    captured: dict[str, np.ndarray] = {}
    original = rigid._iv

    def capture(phi, y, z):
        captured.update(phi=phi, y=y, z=z)
        return original(phi, y, z)

    rigid._iv = capture
    try:
        rigid.fit_rigid(load_campaign(EMPS).runs_of("rigid"))
    finally:
        rigid._iv = original
    phi, y, z = captured["phi"], captured["y"], captured["z"]
    theta, _ = original(phi, y, z)
    score = z * (y - phi @ theta)[:, None]
    bread = np.linalg.inv(z.T @ phi)
    out = {}
    for lag in lags:
        meat = score.T @ score
        for k in range(1, lag + 1):
            g = score[k:].T @ score[:-k]
            meat += (1 - k / (lag + 1)) * (g + g.T)
        out[lag] = np.sqrt(np.diag(rigid._motor_covariance(theta, bread @ meat @ bread.T)))
    resid = y - phi @ theta
    print(f"IDIM-IV residual ({y.size} decimated samples): autocorrelation "
          + ", ".join(f"lag {k} {np.corrcoef(resid[:-k], resid[k:])[0, 1]:.2f}" for k in (1, 5, 20, 50)))
    return out


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--replicates", type=int, default=20)
    args = parser.parse_args(argv)
    campaign = load_campaign(EMPS)
    point = fit(campaign, FitConfig(seed=0, intervals=IntervalSettings(method="none")))
    rig, run = campaign_rig(campaign), campaign.runs_of("rigid")[0]
    base = replay.simulate_run(run, point.params, rig=rig)
    T = base.sample_time
    residuals = {"logged": np.asarray(run.u) - base.u}
    results = {}
    for spectrum in ("white", "shaped"):
        settings = IntervalSettings(replicates=args.replicates, noise_spectrum=spectrum)
        noise = estimate_noise_level(campaign, point.params, rig=rig, spectrum=spectrum)
        xi = np.random.default_rng(1).standard_normal(run.n_samples)
        residuals[spectrum] = replay.simulate_run(run, point.params, rig=rig,
                                                  process_noise_V=noise.sample(xi, T)).u - base.u
        results[spectrum] = (noise, compute_intervals(campaign, point, settings, refit=point_fit))
    edges = np.asarray(results["shaped"][0].band_edges_hz)
    print("command residual power per band, V^2 (logged; one replicate of each model):")
    powers = {k: noise_shape.band_powers(v, T, edges) for k, v in residuals.items()}
    for i in range(len(edges) - 1):
        print(f"  {edges[i]:6.3g}-{edges[i + 1]:5.3g} Hz  logged {powers['logged'][i]:.2e}  "
              f"white {powers['white'][i]:.2e}  shaped {powers['shaped'][i]:.2e}  "
              f"gain {results['shaped'][0].band_gains[i]:.2f}")
    for spectrum, (noise, _) in results.items():
        print(f"{spectrum}: noise {noise.noise_std_V:.3g} V per sample")
    hac = newey_west_std(LAGS)
    stage = point.stages["rigid"].result.uncertainty
    print("| parameter | point | published (sd) | stage sd | Newey-West sd, lag " + ", ".join(map(str, LAGS))
          + " | white: sd, interval, holds published | shaped: sd, interval, holds published |")
    print("| --- " * 7 + "|")
    motor = point.params.motor
    for i, name in enumerate(("K", "c_v", "f_c", "offset")):
        ref, ref_sd = PUBLISHED[name]
        cells = []
        for spectrum in ("white", "shaped"):
            intervals = results[spectrum][1]
            reps = intervals.bootstrap.replicates[f"motor.{name}"]
            low, high = intervals.block["motor"][name]
            holds = "yes" if low <= ref <= high else "no"
            cells.append(f"{np.std(reps, ddof=1):.3g}, [{low:.5g}, {high:.5g}], {holds}")
        print(f"| {name} | {getattr(motor, name):.5g} | {ref:.5g} ({ref_sd:.2g}) | {stage[name]:.2g} | "
              + ", ".join(f"{hac[k][i]:.2g}" for k in LAGS) + " | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
