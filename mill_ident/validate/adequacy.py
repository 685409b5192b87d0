"""Does the model hold? The verdict of the adequacy tests and what each found (issue 22).

Each test (`residuals`, `frf`, `stroke`) returns its own typed result; what it concluded
reaches the verdict as `Finding` s:

- ``passed`` True: the test ran and the data agree with the model;
- ``passed`` False: the data show something the model cannot explain, named in ``message``
  with its size in ``quantities`` ("the drive applies the command 1.0 sample (1.0 ms) late");
- ``passed`` None: the test could not be run on this data, ``message`` says why.

`assess` makes the verdict: ``inadequate`` when any finding failed, ``undetermined`` when
no test could run, else ``adequate``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Iterable

from ..schema.names import VERDICT_ADEQUATE, VERDICT_INADEQUATE, VERDICT_UNDETERMINED, VERDICTS

__all__ = ["Quantity", "Finding", "Adequacy", "assess", "VERDICTS", "VERDICT_ADEQUATE", "VERDICT_INADEQUATE",
           "VERDICT_UNDETERMINED"]


@dataclass(frozen=True)
class Quantity:
    """A named number with its unit ("delay", 1.0, "samples")."""

    name: str
    value: float
    unit: str

    def to_dict(self) -> dict[str, Any]:
        """validate.json form; a non-finite value becomes null."""
        value = float(self.value)
        return {"name": self.name, "value": value if math.isfinite(value) else None, "unit": self.unit}


@dataclass(frozen=True)
class Finding:
    """One adequacy test's conclusion on one run (``run`` None: on the campaign).

    ``statistic`` and ``threshold`` are in the test's own unit (its docs): the test fails when
    the statistic exceeds the threshold. Both are nan when the test could not run.
    """

    test: str
    run: str | None
    statistic: float
    threshold: float
    passed: bool | None
    message: str
    quantities: tuple[Quantity, ...] = ()

    def to_dict(self) -> dict[str, Any]:
        """One entry of validate.json's ``adequacy.findings``."""
        def num(x: float) -> float | None:
            return float(x) if math.isfinite(x) else None

        return {"test": self.test, "run": self.run, "statistic": num(self.statistic),
                "threshold": num(self.threshold), "passed": self.passed, "message": self.message,
                "quantities": [q.to_dict() for q in self.quantities]}


@dataclass(frozen=True)
class Adequacy:
    """The verdict and every test's finding, failed ones first."""

    verdict: str
    findings: tuple[Finding, ...]

    @property
    def failed(self) -> tuple[Finding, ...]:
        """The findings that say the model does not hold."""
        return tuple(f for f in self.findings if f.passed is False)

    def to_dict(self) -> dict[str, Any]:
        """validate.json's ``adequacy``."""
        return {"verdict": self.verdict, "findings": [f.to_dict() for f in self.findings]}


def assess(findings: Iterable[Finding]) -> Adequacy:
    """The verdict of ``findings`` (module docstring), failed findings first, then passed, then not run."""
    found = tuple(findings)
    order = {False: 0, True: 1, None: 2}
    ranked = tuple(sorted(found, key=lambda f: order[f.passed]))
    if any(f.passed is False for f in found):
        verdict = VERDICT_INADEQUATE
    elif any(f.passed is True for f in found):
        verdict = VERDICT_ADEQUATE
    else:
        verdict = VERDICT_UNDETERMINED
    return Adequacy(verdict, ranked)
