"""Named units, limits and numerical defaults in one place (see docs/model.md)."""

from __future__ import annotations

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

#: Run kinds of the campaign format.
RUN_KINDS = ("ripple", "rigid", "static", "dynamic", "presliding", "step", "tracking")

#: Fewest samples a run of each kind must have for its stage (campaign checks). A presliding
#: run's 2000 are 2 s at the twin's 1 ms: one burst of 3 cycles at 2 Hz (1.5 s) and its holds.
MIN_SAMPLES_BY_KIND = {"ripple": 2000, "rigid": 500, "static": 500, "dynamic": 2000, "presliding": 2000,
                       "step": 500, "tracking": 2000}
#: Kinds whose runs must carry a reference column `r` and a `controller`.
CLOSED_LOOP_KINDS = ("presliding", "step", "tracking")
#: Kinds logged without feedback: an `r` column there is suspicious.
OPEN_LOOP_KINDS = ("dynamic",)
#: Kinds that always move the axis by many millimetres (travel under 1 mm hints at metres).
MOVING_KINDS = ("ripple", "rigid", "step", "tracking")
#: Native columns of a run file (campaign-format.md "Run files").
NATIVE_COLUMNS = ("t", "u", "x", "r", "u_comp")
#: Run-file extensions and the format each names.
RUN_FILE_FORMATS = {".csv": "CSV", ".h5": "HDF5", ".hdf5": "HDF5", ".mat": "MATLAB",
                    ".tdms": "TDMS", ".parquet": "Parquet"}

#: |u| at or above this, V, counts as saturated (warning, not error).
U_SATURATION_WARN_V = 9.99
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
