"""Settings of the digital twin: the rig and the experiments of dissertation chapter 2."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ..errors import MillIdentError
from ..model.params import Params
from ..units import DAC_BITS, SUBSTEPS_DEFAULT
from .effects import UnmodelledEffects
from .linear import make_linear_campaign


@dataclass(frozen=True)
class TwinConfig:
    """How the twin rig logs a campaign. Times in s, positions mm, speeds mm/s, control V."""

    name: str = "thesis-x"
    axis: str = "X"
    sample_time: float = 1e-3  # s, every run
    encoder_resolution: float = 2e-5  # mm per count (0.02 µm, section 2.1)
    dac_bits: int = DAC_BITS  # over ±10 V
    substeps: int = SUBSTEPS_DEFAULT
    process_noise: float = 0.002  # V, std of the white force disturbance per sample
    measurement_noise: float = 0.0  # mm, std of encoder noise before quantisation
    compensator_error: float = 0.02  # relative std of the rig compensator's parameter errors
    #: ripple jogs (2.3): speed, constant loads (V, as a disturbance), steady periods covered
    ripple_speed: float = 4.0
    ripple_loads: tuple[float, ...] = (-1.2, -0.6, 0.0, 0.6, 1.2)
    ripple_periods: float = 3.5
    ripple_settle: float = 3.0  # s before steady state is counted
    ramp_acceleration: float = 100.0  # mm/s^2, start of every jog's reference
    #: closed-loop bandwidth of the rig's PID (triple pole at -this, rad/s)
    pid_pole: float = 60.0
    #: rigid run (2.4): open loop, single direction
    rigid_duration: float = 3.0
    rigid_level: float = 0.7  # V, mean |u| (negative direction, as in the dissertation)
    rigid_swing: float = 0.3  # V, amplitude of the 0.5 Hz variation
    #: static runs (2.5.3)
    static_speeds: tuple[float, ...] = (-25.0, -20.0, -16.0, -12.0, -8.0, -5.0, -3.0, -2.0, -1.0, -0.5,
                                        0.5, 1.0, 2.0, 3.0, 5.0, 8.0, 12.0, 16.0, 20.0, 25.0)
    static_min_duration: float = 4.0
    static_max_duration: float = 12.0
    #: dynamic run (2.5.3): u = amplitude_ratio * (a0 + a1) * sin(2 pi f t)
    dynamic_duration: float = 20.0
    dynamic_amplitude_ratio: float = 1.10
    dynamic_frequency: float = 2.0  # Hz
    #: presliding run (model.md, "the presliding experiment"): the axis held by a PID at x0,
    #: r = x0 + a sin(2 pi f t) for each amplitude a (mm) in turn, a hold at x0 before each burst and
    #: after the last; compensation off. The default amplitudes are 0.5, 1, 2, 5, 10, 20, 50 µm.
    presliding_amplitudes: tuple[float, ...] = (0.0005, 0.001, 0.002, 0.005, 0.01, 0.02, 0.05)
    presliding_frequency: float = 2.0  # Hz
    presliding_cycles: int = 3  # whole cycles per burst
    presliding_hold: float = 0.5  # s at x0 before every burst and after the last
    #: triple closed-loop pole of the presliding run's PID, rad/s (see experiments.presliding_run)
    presliding_pid_pole: float = 150.0
    #: step run (2.6.1)
    step_kp: float = 0.5  # V/mm
    step_size: float = -4.0  # mm
    step_duration: float = 10.0
    #: tracking run (2.6.2)
    tracking_poles: tuple[float, float] = (131.95, 134.61)  # -re ± im j, rad/s
    tracking_amplitude: float = 5.0  # mm
    tracking_frequency: float = 0.4  # Hz
    tracking_duration: float = 50.0
    tracking_compensation_from: float = 25.0
    #: frf run (issue 22, experiments.frf_run): the jogs' PID on a jog at frf_speed (mm/s) with a
    #: multisine in r whose lines (every 1/frf_period_s Hz from frf_f_min_hz to frf_f_max_hz) each put
    #: frf_amplitude (V) into u; frf_settle_s (s) of rest, ramp, fade-in (frf_fade_s) and settling,
    #: then frf_periods whole periods. frf_phases: "schroeder" or "random" (drawn from the run's stream).
    frf_speed: float = 10.0  # mm/s
    frf_period_s: float = 1.0  # s
    frf_periods: int = 10
    frf_settle_s: float = 1.0  # s
    frf_fade_s: float = 0.3  # s
    frf_f_min_hz: float = 1.0  # Hz
    frf_f_max_hz: float = 200.0  # Hz
    frf_amplitude: float = 0.03  # V per line, in u
    frf_phases: str = "schroeder"
    #: file formats: long runs as gzip HDF5 beside CSV keep the shipped campaign small
    long_run_format: str = ".h5"
    short_run_format: str = ".csv"
    #: what the rig does that the model lacks (issue 22); all off by default (`effects`)
    effects: UnmodelledEffects = UnmodelledEffects()

    def __post_init__(self) -> None:
        if not self.sample_time > 0:
            raise MillIdentError(f"sample_time must be > 0 s, got {self.sample_time}")
        if len(self.ripple_loads) < 1:
            raise MillIdentError("ripple_loads needs at least one load")
        if not self.presliding_amplitudes or not all(a > 0 for a in self.presliding_amplitudes):
            raise MillIdentError(f"presliding_amplitudes must be positive (mm), got {self.presliding_amplitudes}")
        if not self.presliding_frequency > 0 or self.presliding_cycles < 1 or self.presliding_hold < 0:
            raise MillIdentError(f"presliding bursts need frequency > 0 Hz, cycles >= 1 and hold >= 0 s, got "
                                 f"{self.presliding_frequency}, {self.presliding_cycles}, {self.presliding_hold}")
        if not self.presliding_pid_pole > 0:
            raise MillIdentError(f"presliding_pid_pole must be > 0 rad/s, got {self.presliding_pid_pole}")
        self._check_frf()
        for fmt in (self.long_run_format, self.short_run_format):
            if fmt not in (".csv", ".h5"):
                raise MillIdentError(f"run format must be .csv or .h5, got {fmt!r}")

    def _check_frf(self) -> None:
        """The frf run's settings (experiments.frf_run): positive, a band on the period's grid below
        Nyquist, and a settling long enough for the ramp and the fade-in."""
        for name in ("frf_speed", "frf_period_s", "frf_fade_s", "frf_f_min_hz", "frf_f_max_hz", "frf_amplitude"):
            if not getattr(self, name) > 0:
                raise MillIdentError(f"{name} must be > 0, got {getattr(self, name)!r}")
        if isinstance(self.frf_periods, bool) or not isinstance(self.frf_periods, int) or self.frf_periods < 1:
            raise MillIdentError(f"frf_periods must be an integer >= 1, got {self.frf_periods!r}")
        if not self.frf_f_min_hz * self.frf_period_s >= 1.0 - 1e-9 or not self.frf_f_min_hz < self.frf_f_max_hz:
            raise MillIdentError(f"frf band needs 1/frf_period_s <= frf_f_min_hz < frf_f_max_hz, got "
                                 f"{self.frf_f_min_hz} Hz, {self.frf_f_max_hz} Hz, period {self.frf_period_s} s")
        if not self.frf_f_max_hz < 0.5 / self.sample_time:
            raise MillIdentError(f"frf_f_max_hz = {self.frf_f_max_hz} Hz must be below the Nyquist frequency "
                                 f"{0.5 / self.sample_time:g} Hz")
        ramp_end = 0.2 + self.frf_speed / self.ramp_acceleration
        if not self.frf_settle_s >= ramp_end + self.frf_fade_s:
            raise MillIdentError(f"frf_settle_s = {self.frf_settle_s} s must cover the jog's ramp (to {ramp_end:g} s) "
                                 f"and the fade-in ({self.frf_fade_s} s)")
        if self.frf_phases not in ("schroeder", "random"):
            raise MillIdentError(f"frf_phases must be 'schroeder' or 'random', got {self.frf_phases!r}")

    def make_campaign(self, truth: Params, out_dir: str | Path, *, seed: int = 0) -> Path:
        """Write this rig's campaign of ``truth`` to ``out_dir`` (`linear.make_linear_campaign`)."""
        return make_linear_campaign(truth, out_dir, config=self, seed=seed)
