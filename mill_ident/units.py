"""Named units, limits and numerical defaults in one place (see shared/spec/model.md)."""

from __future__ import annotations

#: Drive command saturation, V (model.md: sat(u) = clip(u, -10, 10)).
U_SATURATION_V = 10.0
#: DAC word length of the rig's analogue output, bits, over ±U_SATURATION_V.
DAC_BITS = 16
#: Width of the asymmetry ramp s(v), mm/s (dissertation section 2.5.3).
VB_DEFAULT_MM_S = 0.05
#: Default integrator sub-steps per sample (model.md "Integrating the model").
SUBSTEPS_DEFAULT = 8
#: Reference sub-steps for the accuracy check.
SUBSTEPS_REFERENCE = 50

#: Controller type codes shared by the kernels (campaign-format.md `controller.type`).
CONTROLLER_CODES = {"none": 0, "p": 1, "pi": 2, "pd": 3, "pid": 4, "pv": 5}
#: Gains each controller type takes, with their units.
CONTROLLER_GAINS = {
    "p": {"kp": "V/mm"},
    "pi": {"kp": "V/mm", "ki": "V/(mm s)"},
    "pd": {"kp": "V/mm", "kd": "V s/mm"},
    "pid": {"kp": "V/mm", "ki": "V/(mm s)", "kd": "V s/mm"},
    "pv": {"kp": "1/s", "kv": "V s/mm"},
}

#: Run kinds of the campaign format.
RUN_KINDS = ("ripple", "rigid", "static", "dynamic", "step", "tracking")
