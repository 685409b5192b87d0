"""Every name of mill-ident's output files, in one place: schema ids, file names, HDF5 datasets.

The stages write under these names, the report and batch read under them; nothing else
spells them. Changing a layout means changing the schema id's version here.

fit.h5 holds one dataset per artifact, at the path given below; a ``{index}`` is the
ripple run's position (0, 1, ...) in the campaign. validate.h5 holds one group per
validated run (`validate_group`), with the datasets ``VALIDATE_*`` below.
"""

from __future__ import annotations

import re

# --- schema ids -----------------------------------------------------------------------
#: params.json (campaign-format.md) and the fit document around it.
PARAMS_SCHEMA = "mill-ident/params/1"
#: fit.h5, root attribute ``schema``.
FIT_ARTIFACTS_SCHEMA = "mill-ident/fit-artifacts/1"
#: validate.json.
VALIDATE_SCHEMA = "mill-ident/validate/1"
#: validate.h5, root attribute ``schema``.
VALIDATE_SIGNALS_SCHEMA = "mill-ident/validate-signals/1"
#: batch.json, the per-campaign stamp of a batch.
BATCH_STAMP_SCHEMA = "mill-ident/batch-stamp/2"

# --- file names -----------------------------------------------------------------------
PARAMS_FILE = "params.json"
FIT_ARTIFACTS_FILE = "fit.h5"
VALIDATE_FILE = "validate.json"
VALIDATE_ARTIFACTS_FILE = "validate.h5"
REPORT_HTML_FILE = "report.html"
REPORT_PDF_FILE = "report.pdf"
BATCH_STAMP_FILE = "batch.json"
SUMMARY_CSV_FILE = "summary.csv"
SUMMARY_HTML_FILE = "summary.html"

#: The identification stages, in pipeline order (dissertation 2.3-2.5).
STAGES = ("ripple", "rigid", "static", "dynamic")
#: The params.json section each stage fills.
STAGE_SECTION = {"ripple": "ripple", "rigid": "motor", "static": "friction", "dynamic": "friction"}


def stage_key(stage: str, key: str) -> tuple[str, str]:
    """(section, name) of a key of a stage result's ``uncertainty`` or ``intervals``: a plain name
    is of the stage's section (`STAGE_SECTION`); "section.name" states a parameter of another
    section (the static stage's "motor.offset", identify/static.py)."""
    if "." in key:
        section, name = key.split(".", 1)
        return section, name
    return STAGE_SECTION[stage], key


# --- fit.h5: 2.3 force ripple (identify/ripple) ---------------------------------------
RIPPLE_RUN_X = "ripple/{index}/x_mm"  # equal-distance grid of the steady window
RIPPLE_RUN_U = "ripple/{index}/u_V"  # control resampled on that grid
RIPPLE_RUN_MODEL = "ripple/{index}/model_V"  # offset + trend + ripple model on the grid
RIPPLE_RUN_RIPPLE_MEASURED = "ripple/{index}/ripple_measured_V"  # control less offset and trend
RIPPLE_RUN_RIPPLE_MODEL = "ripple/{index}/ripple_model_V"  # f_r(x, u) on the grid (eq. 16-17)
RIPPLE_RUN_T = "ripple/{index}/t_s"  # raw time (thinned)
RIPPLE_RUN_U_RAW = "ripple/{index}/u_raw_V"  # raw control (thinned)
RIPPLE_RUN_SPECTRUM_FREQUENCY = "ripple/{index}/spectrum_frequency_per_mm"
RIPPLE_RUN_SPECTRUM_AMPLITUDE = "ripple/{index}/spectrum_amplitude_V"
RIPPLE_NOMINAL_U = "ripple/nominal_u_V"  # one per run
RIPPLE_AMPLITUDE = "ripple/amplitude_V"  # runs x orders, signed, at the model's phase
RIPPLE_AMPLITUDE_STD = "ripple/amplitude_std_V"  # runs x orders
RIPPLE_ORDERS = "ripple/orders"
RIPPLE_AMPLITUDE_CURVE_U = "ripple/amplitude_curve_u_V"  # nominal control of the fitted lines
RIPPLE_AMPLITUDE_CURVE = "ripple/amplitude_curve_V"  # curve points x orders: a_n u + b_n (eq. 17)

# --- fit.h5: 2.4 rigid body (identify/rigid) ------------------------------------------
RIGID_T_REGRESSION = "rigid/t_regression_s"
RIGID_A_MEASURED = "rigid/a_measured_mm_s2"
RIGID_A_PREDICTED = "rigid/a_predicted_mm_s2"
RIGID_A_ERROR = "rigid/a_error_mm_s2"
RIGID_T = "rigid/t_s"
RIGID_V_MEASURED = "rigid/v_measured_mm_s"
RIGID_V_SIMULATED = "rigid/v_simulated_mm_s"  # absent when the run could not be simulated
RIGID_V_ERROR = "rigid/v_error_mm_s"  # likewise

# --- fit.h5: 2.5 LuGre friction (identify/static, identify/dynamic) -------------------
STATIC_SPEED = "static/speed_mm_s"
STATIC_FRICTION = "static/friction_V"
STATIC_RESIDUAL = "static/residual_V"
STATIC_CURVE_SPEED = "static/curve_speed_mm_s"
STATIC_CURVE_FRICTION = "static/curve_friction_V"
STATIC_PSO_HISTORY = "static/pso_history"
DYNAMIC_T = "dynamic/t_s"
DYNAMIC_U = "dynamic/u_V"
DYNAMIC_X_MEASURED = "dynamic/x_measured_mm"
DYNAMIC_X_SIMULATED = "dynamic/x_simulated_mm"
DYNAMIC_V_SIMULATED = "dynamic/v_simulated_mm_s"
DYNAMIC_PSO_HISTORY = "dynamic/pso_history"
#: Further open-loop dynamic runs ({index} = 1, 2, ... among the campaign's dynamic runs; the
#: first one is under the DYNAMIC_* names above).
DYNAMIC_RUN_T = "dynamic/open_loop/{index}/t_s"
DYNAMIC_RUN_U = "dynamic/open_loop/{index}/u_V"
DYNAMIC_RUN_X_MEASURED = "dynamic/open_loop/{index}/x_measured_mm"
DYNAMIC_RUN_X_SIMULATED = "dynamic/open_loop/{index}/x_simulated_mm"

# --- fit.h5: the presliding runs of the dynamic stage (model.md, "the presliding experiment") --
#: One group per presliding run, {index} its position (0, 1, ...) among the campaign's presliding runs.
PRESLIDING_GROUP = "dynamic/presliding/{index}"
PRESLIDING_T = PRESLIDING_GROUP + "/t_s"
PRESLIDING_R = PRESLIDING_GROUP + "/r_mm"
PRESLIDING_X_MEASURED = PRESLIDING_GROUP + "/x_measured_mm"
#: mean of the closed-loop replay ensemble at the estimate (logged controller on the logged r,
#: encoder, DAC, process noise at the estimated level)
PRESLIDING_X_SIMULATED = PRESLIDING_GROUP + "/x_simulated_mm"
PRESLIDING_U_MEASURED = PRESLIDING_GROUP + "/u_measured_V"
PRESLIDING_U_SIMULATED = PRESLIDING_GROUP + "/u_simulated_V"
PRESLIDING_BURST_START = PRESLIDING_GROUP + "/burst_start_index"  # first sample of each burst
PRESLIDING_BURST_LENGTH = PRESLIDING_GROUP + "/burst_length"  # samples of its whole cycles
PRESLIDING_BURST_AMPLITUDE = PRESLIDING_GROUP + "/burst_amplitude_mm"  # of r - x0
#: the hysteresis loop: friction proxy u - a/K - offset (V; friction plus the ripple force, constant
#: at the hold point) against the deflection x - x0 (mm). Measured: u and a from the zero-phase
#: low-passed (30 Hz) encoder reading; model: the noise-free, ideal-rig replay at the estimate, a
#: the mean acceleration over each held sample, x the true position.
PRESLIDING_FRICTION_MEASURED = PRESLIDING_GROUP + "/friction_measured_V"
PRESLIDING_FRICTION_MODEL = PRESLIDING_GROUP + "/friction_model_V"
PRESLIDING_DEFLECTION_MODEL = PRESLIDING_GROUP + "/deflection_model_mm"
PRESLIDING_DATASETS = (PRESLIDING_T, PRESLIDING_R, PRESLIDING_X_MEASURED, PRESLIDING_X_SIMULATED,
                       PRESLIDING_U_MEASURED, PRESLIDING_U_SIMULATED, PRESLIDING_BURST_START,
                       PRESLIDING_BURST_LENGTH, PRESLIDING_BURST_AMPLITUDE, PRESLIDING_FRICTION_MEASURED,
                       PRESLIDING_FRICTION_MODEL, PRESLIDING_DEFLECTION_MODEL)

# --- fit.h5: interval replicates (identify/intervals) -------------------------------------
#: One dataset per parameter, {parameter} its qualified name ("friction.sigma0"): the value of
#: every bootstrap replicate (NaN where a replicate failed), for the distribution figure.
INTERVAL_REPLICATES = "intervals/replicates/{parameter}"

#: Every dataset fit.h5 may hold; `write_fit` refuses any other name.
FIT_DATASETS: tuple[str, ...] = (
    RIPPLE_RUN_X, RIPPLE_RUN_U, RIPPLE_RUN_MODEL, RIPPLE_RUN_RIPPLE_MEASURED, RIPPLE_RUN_RIPPLE_MODEL, RIPPLE_RUN_T,
    RIPPLE_RUN_U_RAW, RIPPLE_RUN_SPECTRUM_FREQUENCY, RIPPLE_RUN_SPECTRUM_AMPLITUDE, RIPPLE_NOMINAL_U,
    RIPPLE_AMPLITUDE, RIPPLE_AMPLITUDE_STD, RIPPLE_ORDERS, RIPPLE_AMPLITUDE_CURVE_U, RIPPLE_AMPLITUDE_CURVE,
    RIGID_T_REGRESSION, RIGID_A_MEASURED, RIGID_A_PREDICTED, RIGID_A_ERROR, RIGID_T, RIGID_V_MEASURED,
    RIGID_V_SIMULATED, RIGID_V_ERROR,
    STATIC_SPEED, STATIC_FRICTION, STATIC_RESIDUAL, STATIC_CURVE_SPEED, STATIC_CURVE_FRICTION, STATIC_PSO_HISTORY,
    DYNAMIC_T, DYNAMIC_U, DYNAMIC_X_MEASURED, DYNAMIC_X_SIMULATED, DYNAMIC_V_SIMULATED, DYNAMIC_PSO_HISTORY,
    DYNAMIC_RUN_T, DYNAMIC_RUN_U, DYNAMIC_RUN_X_MEASURED, DYNAMIC_RUN_X_SIMULATED,
    *PRESLIDING_DATASETS, INTERVAL_REPLICATES,
)

_FIT_PATTERN = re.compile("|".join(
    re.escape(n).replace(re.escape("{index}"), r"\d+").replace(re.escape("{parameter}"), r"[a-z]+\.[A-Za-z0-9_]+")
    for n in FIT_DATASETS))


def ripple_run(name: str, index: int) -> str:
    """The fit.h5 path of a per-run ripple dataset, e.g. ``ripple_run(RIPPLE_RUN_X, 2)`` -> ``ripple/2/x_mm``."""
    return name.format(index=int(index))


def presliding_run(name: str, index: int) -> str:
    """The fit.h5 path of a presliding dataset (or `PRESLIDING_GROUP`) of the ``index``-th presliding run."""
    return name.format(index=int(index))


def dynamic_run(name: str, index: int) -> str:
    """The fit.h5 path of a ``DYNAMIC_RUN_*`` dataset of the ``index``-th (>= 1) dynamic run."""
    return name.format(index=int(index))


def interval_replicates(section: str, name: str) -> str:
    """The fit.h5 path of the replicates of parameter ``section.name``, e.g. ``intervals/replicates/friction.sigma0``."""
    return INTERVAL_REPLICATES.format(parameter=f"{section}.{name}")


def is_fit_dataset(path: str) -> bool:
    """True when ``path`` is one of `FIT_DATASETS` (per-run names with any index)."""
    return _FIT_PATTERN.fullmatch(path) is not None


# --- validate.h5: one group per run ------------------------------------------------------
VALIDATE_T = "t_s"
VALIDATE_X_MEASURED = "x_measured_mm"
VALIDATE_X_REPLAYED = "x_replayed_mm"
VALIDATE_U_MEASURED = "u_measured_V"
VALIDATE_U_REPLAYED = "u_replayed_V"
VALIDATE_R = "r_mm"  # closed-loop runs
VALIDATE_E_MEASURED = "e_measured_mm"  # tracking error r - x, closed-loop runs
VALIDATE_E_REPLAYED = "e_replayed_mm"
VALIDATE_U_COMP_MEASURED = "u_comp_measured_V"  # when the run logged its feedforward
VALIDATE_U_COMP_REPLAYED = "u_comp_replayed_V"  # closed loop
VALIDATE_U_FEEDBACK_MEASURED = "u_feedback_measured_V"  # u - u_comp, when both are known
VALIDATE_U_FEEDBACK_REPLAYED = "u_feedback_replayed_V"
VALIDATE_X_IDEAL = "x_ideal_mm"  # step runs under P control
# the residual test of a replayed run (validate.residuals; dimensionless correlations)
VALIDATE_RESID_LAGS = "resid_lags"  # samples, -M..M
VALIDATE_RESID_XCORR = "resid_xcorr"  # residual against the exogenous signal, per lag
VALIDATE_RESID_XCORR_BOUND = "resid_xcorr_bound"  # per lag
VALIDATE_RESID_ACORR_LAGS = "resid_acorr_lags"  # samples, 0..L (the autocorrelation's own lags)
VALIDATE_RESID_ACORR = "resid_acorr"  # the whitened residual's autocorrelation, per lag of resid_acorr_lags
VALIDATE_RESID_ACORR_BOUND = "resid_acorr_bound"  # per lag
# the measured frequency response of an frf run (validate.frf), x/u in mm/V
VALIDATE_FRF_F = "frf_f_hz"
VALIDATE_FRF_MEASURED_RE = "frf_measured_re"
VALIDATE_FRF_MEASURED_IM = "frf_measured_im"
VALIDATE_FRF_MODEL_RE = "frf_model_re"
VALIDATE_FRF_MODEL_IM = "frf_model_im"
VALIDATE_FRF_COHERENCE = "frf_coherence"
VALIDATE_FRF_MAGNITUDE_STD_REL = "frf_magnitude_std_rel"  # relative standard error of |G|
VALIDATE_FRF_PHASE_STD = "frf_phase_std_rad"

#: The adequacy datasets of a run group: the residual test's, the frequency response's.
VALIDATE_RESIDUAL_DATASETS: tuple[str, ...] = (
    VALIDATE_RESID_LAGS, VALIDATE_RESID_XCORR, VALIDATE_RESID_XCORR_BOUND, VALIDATE_RESID_ACORR_LAGS,
    VALIDATE_RESID_ACORR, VALIDATE_RESID_ACORR_BOUND)
VALIDATE_FRF_DATASETS: tuple[str, ...] = (
    VALIDATE_FRF_F, VALIDATE_FRF_MEASURED_RE, VALIDATE_FRF_MEASURED_IM, VALIDATE_FRF_MODEL_RE, VALIDATE_FRF_MODEL_IM,
    VALIDATE_FRF_COHERENCE, VALIDATE_FRF_MAGNITUDE_STD_REL, VALIDATE_FRF_PHASE_STD)

#: validate.json's ``adequacy.verdict`` values (validate.adequacy.assess).
VERDICT_ADEQUATE = "adequate"
VERDICT_INADEQUATE = "inadequate"
VERDICT_UNDETERMINED = "undetermined"
VERDICTS = (VERDICT_ADEQUATE, VERDICT_INADEQUATE, VERDICT_UNDETERMINED)

#: Every dataset a validate.h5 run group may hold.
VALIDATE_DATASETS: tuple[str, ...] = (
    VALIDATE_T, VALIDATE_X_MEASURED, VALIDATE_X_REPLAYED, VALIDATE_U_MEASURED, VALIDATE_U_REPLAYED, VALIDATE_R,
    VALIDATE_E_MEASURED, VALIDATE_E_REPLAYED, VALIDATE_U_COMP_MEASURED, VALIDATE_U_COMP_REPLAYED,
    VALIDATE_U_FEEDBACK_MEASURED, VALIDATE_U_FEEDBACK_REPLAYED, VALIDATE_X_IDEAL,
) + VALIDATE_RESIDUAL_DATASETS + VALIDATE_FRF_DATASETS


def validate_group(index: int, file: str) -> str:
    """validate.h5 group of a run: its position and file name, anything but [A-Za-z0-9._-] as '_'."""
    return f"{int(index):03d}_{re.sub(r'[^A-Za-z0-9._-]', '_', file)}"


# --- contour lab (mill-ident contour, dissertation ch. 3) ---------------------------------
#: contour.json.
CONTOUR_SCHEMA = "mill-ident/contour/1"
#: contour.h5, root attribute ``schema``.
CONTOUR_SIGNALS_SCHEMA = "mill-ident/contour-signals/1"
CONTOUR_FILE = "contour.json"
CONTOUR_SIGNALS_FILE = "contour.h5"
#: Folder of the contour figures (PNG) beside contour.json.
CONTOUR_FIGURES_DIR = "contour-figures"
#: contour.h5: one group per case (`contour_group`), with these datasets; (n, 2) columns X, Y.
CONTOUR_T = "t_s"
CONTOUR_REFERENCE = "reference_mm"
CONTOUR_X = "x_mm"  # true position
CONTOUR_X_MEASURED = "x_measured_mm"  # encoder
CONTOUR_U = "u_V"
CONTOUR_U_FF = "u_ff_V"
CONTOUR_S = "s_mm_s"  # DSMCC sliding variable (tangent, normal)
CONTOUR_ERROR = "contour_error_um"  # exact, signed
CONTOUR_DATASETS: tuple[str, ...] = (CONTOUR_T, CONTOUR_REFERENCE, CONTOUR_X, CONTOUR_X_MEASURED, CONTOUR_U,
                                     CONTOUR_U_FF, CONTOUR_S, CONTOUR_ERROR)
#: contour.h5 of the R^3 suite (dissertation ch. 4; `contour.r3_suite`), (n, 3) columns X, Y, Z:
#: the rotation theta_k of eq. 101 (rad), the frame cost of eq. 96 per sample (-), the outer loop's
#: error in the frame (e_t, e_n or eps_n, e_b or eps_b) in mm (eq. 103 / 108).
CONTOUR_THETA = "theta_rad"
CONTOUR_FRAME_COST = "frame_cost"
CONTOUR_ESTIMATE = "estimate_mm"
CONTOUR_R3_DATASETS: tuple[str, ...] = (CONTOUR_THETA, CONTOUR_FRAME_COST, CONTOUR_ESTIMATE)


def contour_group(case_id: str) -> str:
    """contour.h5 group of a case: ``cases/<id>``, anything but [A-Za-z0-9._-] in the id as '_'."""
    return f"cases/{re.sub(r'[^A-Za-z0-9._-]', '_', case_id)}"
