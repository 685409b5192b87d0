"""The contour suites' runs as plain-text tables (um), beside the dissertation's numbers."""

from __future__ import annotations

from .r3_runs import R3CaseResult
from .suite import CaseResult


def text_table(head: str, rows: list[str]) -> str:
    """A plain-text table: the header line, a rule of dashes as wide, then the rows."""
    return "\n".join([head, "-" * len(head), *rows])


def format_table(results: list[CaseResult]) -> str:
    """The results beside the dissertation's numbers (um; '-' where the text gives none)."""
    head = (f"{'path':<8} {'feed':>6} {'case':<8} {'ctrl':<6} | {'max':>6} {'mean':>6} {'std':>6} | "
            f"{'diss max':>8} {'mean':>6} {'std':>6} | sat")

    def f(x):
        return "-" if x is None else f"{x:.2f}"

    def row(r: CaseResult) -> str:
        d = r.dissertation or {}
        m = r.metrics
        return (f"{r.spec.path_name:<8} {r.feed_mm_s:>6.2f} {r.spec.case:<8} {r.spec.controller:<6} | "
                f"{m.max_um:>6.2f} {m.mean_um:>6.2f} {m.std_um:>6.2f} | {f(d.get('max')):>8} "
                f"{f(d.get('mean')):>6} {f(d.get('std')):>6} | {r.run.saturated_samples}")

    return text_table(head, [row(r) for r in results])


def format_r3_table(results: list[R3CaseResult]) -> str:
    """The runs as a table (um), with the dissertation's numbers where it gives them."""
    head = (f"{'frame':<10} {'controller':<16} {'estimate':<10} | {'max':>6} {'mean':>6} {'std':>6} | "
            f"{'diss max':>8} | {'cost max':>9} | sat")

    def row(r: R3CaseResult) -> str:
        m = r.metrics
        d = (r.dissertation or {}).get("max")
        return (f"{r.spec.frame:<10} {r.spec.controller:<16} {r.spec.estimate:<10} | {m.max_um:>6.3f} "
                f"{m.mean_um:>6.3f} {m.std_um:>6.3f} | {('-' if d is None else f'{d:.1f}'):>8} | "
                f"{r.frame_cost_max:>9.2e} | {r.run.saturated_samples}")

    return text_table(head, [row(r) for r in results])
