"""Contour lab: paths, feed scheduling, contour error and contour control (dissertation ch. 1.1-1.3, 3 and 4).

Every module of the package, one line each:

* `path` -- quintic splines through knots, chord-length parameterised (eq. 1-3); the analytic `Circle`.
* `feed` -- jerk-limited constant-feed scheduling along the arc length; the sampled `Reference` (ch. 1.1).
* `shapes` -- built-in paths (circle of eq. 85, guitar, dog-bone; knots in ``data/``) and CSV knot files.
* `error` -- exact contour error (eq. 9); tangent (eq. 5-6, 63), circular (eq. 7), osculating-circle estimates.
* `_contour_kernels` -- private numba kernel of the exact contour error (eq. 9; numpy twin in `error`).
* `metrics` -- the performance indices of 3.4.1 (|eps|max, |mean eps|, eps std) from the exact error.
* `axes` -- the two axes of the lab: a params.json or the chapter 3 twin, and the 4 kg payload (3.4).
* `pid` -- the decoupled PID of 3.4, one per axis, no feedforward.
* `dsmcc` -- discrete sliding mode contour control (eq. 43-83): settings and task-frame angles.
* `simulate` -- two-axis contouring run on the full model of each axis under PID or DSMCC (3.4).
* `_contour_sim_kernels` -- private numba loop of `simulate` (eq. 43-83 on the plant of `model.blocks`).
* `_contour_blocks` -- private blocks of both contour kernels: the plant step and the numba cache stamp.
* `cases` -- a planar run's name and checks; the dissertation suite's runs (Tables 5-6, figures 38-40).
* `pool` -- the CPUs available, the thread pool over runs, a group's noise stream.
* `suite` -- simulating many planar cases on a thread pool, each with its exact contour error.
* `checks` -- the targets of both suites, measured (issues 12 and 13).
* `tables` -- both suites' runs as plain-text tables beside the dissertation's numbers.
* `figures` -- figures like 32-40, pure functions of arrays.
* `outputs` -- contour.json, contour.h5 and the figures of a run (schema ``mill-ident/contour/1``).
* `r3` -- contours in R^3 (ch. 4): the 3-D dog-bone, x,y,z paths, the estimates (eq. 103, |PQ| of ch. 4.3).
* `frames` -- moving frames in R^3: the trihedron (eq. 86) and the optimised frame (eq. 97-101).
* `r3_control` -- R^3 controllers (ch. 4.4-4.5): task-frame state feedback and its ISMC inner loop.
* `r3_simulate` -- three-axis contouring on the full model (ch. 4), with its numba loop and the Z axis preset.
* `r3_cases` -- the R^3 suite's runs (ch. 4.6): frames x controllers x estimates.
* `r3_runs` -- simulating R^3 cases on a thread pool, each with its exact 3-D contour error.
* `r3_figures` -- figures like 45-51, pure functions of arrays.
* `r3_outputs` -- contour.json, contour.h5 and the figure files of R^3 runs.
* `r3_suite` -- the R^3 suite end to end: run, check, write.

docs/contour.md describes them with the equation numbers.
"""
