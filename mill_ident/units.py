"""Named units, limits and numerical defaults in one place (see docs/model.md).

Declared units (campaign-format.md "Units and axis type") go through ONE table here:
`X_UNITS` and `U_UNITS` map each accepted spelling to its dimension and its factor to the
campaign's canonical unit, which is what every stage works in: mm (linear) or deg (rotary)
for x, and V, A, N or N m for u. `CampaignUnits` carries a campaign's declared and canonical
units; `CampaignUnits.label` rewrites a model-unit string ("V s/mm") into the campaign's
("N·m s/deg").
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

#: Drive command saturation, V (model.md: sat(u) = clip(u, -10, 10)).
U_SATURATION_V = 10.0
#: DAC word length of the rig's analogue output, bits, over ±U_SATURATION_V.
DAC_BITS = 16
#: Width of the asymmetry ramp s(v), mm/s (dissertation section 2.5.3).
VB_DEFAULT_MM_S = 0.05
#: Default integrator sub-steps per sample (model.md "Integrating the model"): the
#: second-order scheme of `model._plant_kernels` stays within 1 µm of 50 sub-steps on the twin's runs.
SUBSTEPS_DEFAULT = 2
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

#: How far (relative) a run's sample interval / its ``controller.period_s`` may be from a whole number.
CONTROL_PERIOD_RTOL = 1e-6


def control_periods_per_sample(sample_time_s: float, period_s: float) -> int | None:
    """k = T / period_s, the loop's periods per logged sample (campaign-format.md
    ``controller.period_s``), or None when T is not a whole multiple k >= 1 of the period (within
    `CONTROL_PERIOD_RTOL`). The one rule the campaign check, the replays and the dynamic stage share."""
    ratio = sample_time_s / period_s
    k = round(ratio)
    if k < 1 or abs(ratio - k) > CONTROL_PERIOD_RTOL * ratio:
        return None
    return int(k)


#: Run kinds of the campaign format.
RUN_KINDS = ("ripple", "rigid", "static", "dynamic", "presliding", "step", "tracking", "frf")

#: Shortest run of each kind, s, its stage can use (campaign checks): the span the samples cover,
#: (n - 1) T plus one median interval T, so 500 samples at the twin's 1 ms are 0.5 s. A presliding
#: run's 2 s hold one burst of 3 cycles at 2 Hz (1.5 s) and its holds. Physical, not a sample count:
#: a 15 ms logger needs the same seconds as a 1 ms one. An frf run: one excitation period of 1 s after
#: a 1 s settling (its own excitation table asks for more: `FRF_MIN_PERIODS`).
MIN_DURATION_S_BY_KIND = {"ripple": 2.0, "rigid": 0.5, "static": 0.5, "dynamic": 2.0, "presliding": 2.0,
                          "step": 0.5, "tracking": 2.0, "frf": 2.0}
#: Kinds whose runs must carry a reference column `r` and a `controller`.
CLOSED_LOOP_KINDS = ("presliding", "step", "tracking", "frf")
#: Kinds logged without feedback: an `r` column there is suspicious.
OPEN_LOOP_KINDS = ("dynamic",)
#: Kinds that always move the axis by many millimetres (travel under 1 mm hints at metres).
MOVING_KINDS = ("ripple", "rigid", "step", "tracking")
#: The ``excitation`` table of an frf run (campaign-format.md): the signals and where it was added.
EXCITATION_SIGNALS = ("multisine", "chirp", "prbs", "noise")
EXCITATION_TARGETS = ("reference", "command")
#: Whole excitation periods (or, without a period, windows of 1/f_min_hz) an frf run needs after
#: ``start_s``: fewer than 1 is an error (no spectrum at all), fewer than FRF_MIN_PERIODS a warning
#: (too few to average: the frequency-response analysis reports its coherence undetermined).
FRF_MIN_PERIODS = 4
#: Saturated samples (|u| at U_SATURATION_WARN_FRACTION of the drive limit) an frf run's analysed span
#: may hold; beyond it the loop was not linear and the run is refused.
FRF_MAX_SATURATED_SAMPLES = 5
#: A frequency counts as excited when its line (campaign/checks.py `excited_lines`: the median Welch
#: spectrum of the reference's acceleration, segments of one period) is at least FRF_LINE_REL_FLOOR of
#: the band's largest line and, as a position, at least FRF_LINE_FLOOR_COUNTS encoder counts.
FRF_LINE_FLOOR_COUNTS = 0.05
FRF_LINE_REL_FLOOR = 1e-3
#: An frf excitation is broadband: at least FRF_MIN_LINES excited frequencies spanning at least
#: FRF_MIN_BAND_RATIO (f_high / f_low, an octave). One sinusoid (a tracking run) lights up a few
#: neighbouring bins of its window's main lobe, never this many.
FRF_MIN_LINES = 10
FRF_MIN_BAND_RATIO = 2.0
#: Segment, s, of the excitation test when the run's excitation has no period (its table gives none).
FRF_DEFAULT_SEGMENT_S = 1.0
#: A declared band edge further than this factor from the excited band's own edge gets a warning.
FRF_BAND_EDGE_TOLERANCE = 1.5
#: Native columns of a run file (campaign-format.md "Run files"); u_load only with known_load = { type = "column" }.
NATIVE_COLUMNS = ("t", "u", "x", "r", "u_comp", "u_load")
#: Kinds of a known load (campaign-format.md ``known_load``).
KNOWN_LOAD_TYPES = ("gravity", "constant", "column")
#: Run-file extensions and the format each names.
RUN_FILE_FORMATS = {".csv": "CSV", ".h5": "HDF5", ".hdf5": "HDF5", ".mat": "MATLAB",
                    ".tdms": "TDMS", ".parquet": "Parquet", ".txt": "text", ".dat": "text"}

#: |u| at or above this, V, counts as saturated (warning, not error).
U_SATURATION_WARN_V = 9.99
#: |u| at or above this fraction of the campaign's ``u_limit`` counts as saturated (9.99 V of 10 V).
U_SATURATION_WARN_FRACTION = U_SATURATION_WARN_V / U_SATURATION_V
#: A sample interval beyond these multiples of the median one is a gap / burst: error.
SAMPLING_GAP_FACTOR = 1.5
SAMPLING_BURST_FACTOR = 0.5
#: Relative deviation of a sample interval from the median beyond which jitter is reported.
SAMPLING_JITTER_WARN = 0.01
#: Median sample interval, s, above which t probably is not in seconds (warning).
SAMPLE_TIME_SUSPICIOUS_S = 0.1
#: Travel, mm, below which x on a moving run probably is in metres (warning).
TRAVEL_SUSPICIOUS_MM = 1.0
#: |u|, V, above which u probably is in mV (warning).
U_MILLIVOLT_SUSPICIOUS_V = 100.0
#: Window, s, of the moving average on encoder differences in `mill-ident inspect`.
INSPECT_SPEED_WINDOW_S = 0.005

#: Every accepted x unit: spelling -> (axis type, factor to the canonical unit of that axis type).
X_UNITS = {"mm": ("linear", 1.0), "m": ("linear", 1000.0), "um": ("linear", 1e-3), "µm": ("linear", 1e-3),
           "in": ("linear", 25.4), "deg": ("rotary", 1.0), "rad": ("rotary", 180.0 / math.pi),
           "rev": ("rotary", 360.0)}
#: The canonical x unit of each axis type: what the stages see.
CANONICAL_X = {"linear": "mm", "rotary": "deg"}
#: Every accepted u unit: spelling -> (canonical unit, factor to it).
U_UNITS = {"V": ("V", 1.0), "mV": ("V", 1e-3), "A": ("A", 1.0), "mA": ("A", 1e-3), "N": ("N", 1.0),
           "kN": ("N", 1e3), "N m": ("N m", 1.0), "N·m": ("N m", 1.0), "Nm": ("N m", 1.0), "N*m": ("N m", 1.0),
           "mN m": ("N m", 1e-3), "mNm": ("N m", 1e-3)}
#: How a canonical u unit is printed in labels (no space inside a unit).
U_DISPLAY = {"V": "V", "A": "A", "N": "N", "N m": "N·m"}
AXIS_TYPES = ("linear", "rotary")


@dataclass(frozen=True)
class CampaignUnits:
    """A campaign's units: declared in campaign.toml (``units``, ``axis_type``) and canonical.

    declared_x, declared_u: as written (defaults "mm", "V"). axis_type: "linear" | "rotary".
    x: canonical x unit the stages work in ("mm" | "deg"); u: canonical u unit ("V", "A", "N",
    "N m"). x_factor, u_factor: canonical units per declared unit (x_canonical = x_declared *
    x_factor).
    """

    declared_x: str = "mm"
    declared_u: str = "V"
    axis_type: str = "linear"
    x: str = "mm"
    u: str = "V"
    x_factor: float = 1.0
    u_factor: float = 1.0

    @classmethod
    def parse(cls, x: str = "mm", u: str = "V", axis_type: str | None = None) -> "CampaignUnits":
        """Check the spellings against `X_UNITS`/`U_UNITS`; ValueError naming what is wrong."""
        if x not in X_UNITS:
            raise ValueError(f"unknown x unit {x!r}; accepted: {', '.join(X_UNITS)}")
        if u not in U_UNITS:
            raise ValueError(f"unknown u unit {u!r}; accepted: {', '.join(U_UNITS)}")
        dimension, x_factor = X_UNITS[x]
        if axis_type is None:
            axis_type = dimension
        if axis_type not in AXIS_TYPES:
            raise ValueError(f"axis_type must be one of {', '.join(AXIS_TYPES)}, got {axis_type!r}")
        if axis_type != dimension:
            raise ValueError(f"axis_type = {axis_type!r} but units.x = {x!r} is a {dimension} unit")
        canonical_u, u_factor = U_UNITS[u]
        return cls(declared_x=x, declared_u=u, axis_type=axis_type, x=CANONICAL_X[axis_type], u=canonical_u,
                   x_factor=x_factor, u_factor=u_factor)

    @property
    def is_default(self) -> bool:
        """True for a linear axis in mm and V: what every campaign was before units were declared."""
        return self.x == "mm" and self.u == "V" and self.axis_type == "linear"

    @property
    def rotary(self) -> bool:
        """True on a rotary axis (x in deg)."""
        return self.axis_type == "rotary"

    @property
    def u_label(self) -> str:
        """The canonical u unit as printed ("N·m")."""
        return U_DISPLAY[self.u]

    def label(self, model_unit: str) -> str:
        """A unit string of model.md (in mm, µm and V) in this campaign's canonical units.

        ``"V s/mm"`` -> ``"N·m s/deg"``; ``"mm/(s² V)"`` -> ``"deg/(s² N·m)"``; µm becomes
        mdeg on a rotary axis, mV becomes mN·m, and the square of a compound unit is bracketed
        (``"V²"`` -> ``"(N·m)²"``). Unchanged for the default units. Works on whole messages too.
        """
        if self.is_default:
            return model_unit
        out = model_unit
        if self.x != "mm":
            out = re.sub(r"(?<![A-Za-zµ])µm(?![A-Za-z])", "m" + self.x, out)
            out = re.sub(r"(?<![A-Za-zµ])mm(?![A-Za-z])", self.x, out)
        if self.u != "V":
            u = self.u_label
            squared = f"({u})²" if any(c in u for c in " ·/") else f"{u}²"
            out = re.sub(r"(?<![A-Za-z])mV(?![A-Za-z])", "m" + u, out)
            out = re.sub(r"(?<![A-Za-z])V²", squared, out)
            out = re.sub(r"(?<![A-Za-z])V(?![A-Za-z])", u, out)
        return out

    def to_dict(self) -> dict[str, object]:
        """params.json ``units``: declared and canonical units and the axis type."""
        return {"axis_type": self.axis_type, "x": self.x, "u": self.u, "declared_x": self.declared_x,
                "declared_u": self.declared_u}

    @classmethod
    def from_dict(cls, data: dict) -> "CampaignUnits":
        """Inverse of `to_dict` (params.json ``units``); ValueError on an unknown unit."""
        return cls.parse(str(data.get("declared_x", data.get("x", "mm"))),
                         str(data.get("declared_u", data.get("u", "V"))), data.get("axis_type"))


#: The units of a campaign that declares none.
DEFAULT_UNITS = CampaignUnits()
