"""The targets of the contour suites, measured: issue 12's on the dissertation suite
(`suite_checks`), issue 13's on the R^3 suite (`r3_checks`).

`r3_checks`: the optimised frame's cost <= 1e-3 where the trihedron's is >= 1; no saturated
sample with the optimised frame and some with the trihedron (task-frame, linear: ch. 4.6.2's
experiment); and the full controller (optimized, task-frame+ismc, substitute) cutting the max
contour error of the plain one (optimized, task-frame, linear) at least 3 x (ch. 4.6.3).
"""

from __future__ import annotations

from dataclasses import dataclass

from .r3_runs import R3CaseResult
from .suite import CaseResult

#: Targets of issue 13.
OPTIMIZED_COST_LIMIT = 1e-3
TRIHEDRON_COST_FLOOR = 1.0
ERROR_RATIO_FLOOR = 3.0


@dataclass(frozen=True)
class Check:
    """One target of a suite's "done when", measured (issue 12: `suite_checks`; issue 13: `r3_checks`)."""

    name: str
    value: float
    limit: float
    passed: bool
    text: str

    @classmethod
    def at_most(cls, name: str, value: float, limit: float, text: str) -> "Check":
        """The target value <= limit (value and limit in the unit ``name`` and ``text`` give)."""
        return cls(name, value, limit, value <= limit, text)

    @classmethod
    def at_least(cls, name: str, value: float, limit: float, text: str) -> "Check":
        """The target value >= limit (value and limit in the unit ``name`` and ``text`` give)."""
        return cls(name, value, limit, value >= limit, text)


def suite_checks(results: list[CaseResult]) -> list[Check]:
    """The targets: DSMCC |eps|max <= PID's / 3 on guitar and dog-bone at 20 and 30 mm/s and on the
    nominal circle; on the circle DSMCC's |eps|max changes <= 30 % under the payload, and under the
    step DSMCC's std <= 1.5 x nominal while PID's grows >= 3 x. Only the targets whose runs are present."""
    by = {(r.spec.path_name, r.feed_mm_s, r.spec.case, r.spec.controller): r.metrics for r in results}
    out = []
    for (path, feed, case, ctrl), m in by.items():
        if ctrl != "dsmcc" or case != "nominal":
            continue
        pid = by.get((path, feed, case, "pid"))
        if pid is None:
            continue
        ratio = m.max_um / pid.max_um
        out.append(Check.at_most(f"{path} {feed:.3g} mm/s: DSMCC/PID |eps|max", ratio, 1 / 3,
                                 f"{m.max_um:.2f} / {pid.max_um:.2f} um = {ratio:.2f} (<= 0.33)"))
    circle = {k[2:]: v for k, v in by.items() if k[0] == "circle"}
    nom_d, pay_d, step_d = circle.get(("nominal", "dsmcc")), circle.get(("payload", "dsmcc")), circle.get(("step", "dsmcc"))
    nom_p, step_p = circle.get(("nominal", "pid")), circle.get(("step", "pid"))
    if nom_d and pay_d:
        change = abs(pay_d.max_um - nom_d.max_um) / nom_d.max_um
        out.append(Check.at_most("circle payload: DSMCC |eps|max change", change, 0.30,
                                 f"{nom_d.max_um:.2f} -> {pay_d.max_um:.2f} um: {100 * change:.1f} % (<= 30 %)"))
    if nom_d and step_d:
        ratio = step_d.std_um / nom_d.std_um
        out.append(Check.at_most("circle step: DSMCC std step/nominal", ratio, 1.5,
                                 f"{nom_d.std_um:.3f} -> {step_d.std_um:.3f} um: x{ratio:.2f} (<= 1.5)"))
    if nom_p and step_p:
        ratio = step_p.std_um / nom_p.std_um
        out.append(Check.at_least("circle step: PID std step/nominal", ratio, 3.0,
                                  f"{nom_p.std_um:.3f} -> {step_p.std_um:.3f} um: x{ratio:.2f} (>= 3)"))
    return out


def r3_checks(results: list[R3CaseResult]) -> list[Check]:
    """Issue 13's targets on the runs present (module docstring)."""
    by = {(r.spec.group, r.spec.frame, r.spec.controller, r.spec.estimate): r for r in results}
    out = []
    for group in dict.fromkeys(r.spec.group for r in results):
        tri = by.get((group, "trihedron", "task-frame", "linear"))
        opt = by.get((group, "optimized", "task-frame", "linear"))
        full = by.get((group, "optimized", "task-frame+ismc", "substitute"))
        if opt is not None:
            out.append(Check.at_most(f"{group}: optimized frame cost max", opt.frame_cost_max,
                                       OPTIMIZED_COST_LIMIT, f"{opt.frame_cost_max:.2e} (<= {OPTIMIZED_COST_LIMIT:g})"))
        if tri is not None:
            out.append(Check.at_least(f"{group}: trihedron frame cost max", tri.frame_cost_max,
                                        TRIHEDRON_COST_FLOOR,
                                        f"{tri.frame_cost_max:.2f} (>= {TRIHEDRON_COST_FLOOR:g})"))
        if tri is not None and opt is not None:
            ok = opt.run.saturated_samples == 0 and tri.run.saturated_samples > 0
            out.append(Check(f"{group}: saturated samples optimized / trihedron (task-frame, linear)",
                               float(opt.run.saturated_samples), 0.0, ok,
                               f"{opt.run.saturated_samples} / {tri.run.saturated_samples} (0 / > 0)"))
        if opt is not None and full is not None:
            ratio = opt.metrics.max_um / full.metrics.max_um if full.metrics.max_um > 0 else float("inf")
            text = f"{opt.metrics.max_um:.3f} / {full.metrics.max_um:.3f} um = {ratio:.1f} (>= 3)"
            out.append(Check.at_least(f"{group}: plain / full controller |eps|max", ratio, ERROR_RATIO_FLOOR,
                                        text))
    return out
