"""The plant: parameter sets, friction formulas and simulation (docs/model.md, eq. 14-17, 29, 37, 38).

Public modules (import from these; nothing outside model/ touches the ``_*`` modules):

- `params`: `Params`, `MotorParams`, `RippleParams`, `FrictionParams` and params.json.
- `registry`: every parameter with its section, unit, meaning and equation.
- `friction`: the friction formulas on plain numbers and arrays (g(v), F_ss(v), z_ss(v)).
- `simulate`: `simulate_open_loop`, `simulate_closed_loop`, `LoopSettings`, `plant_arrays`.
- `swarm`: eq. 33 of a whole swarm (`open_loop_costs`) or of one set (`open_loop_sse`).
- `ensemble`: `closed_loop_ensemble` (particles x noise members of one closed-loop run, in
  parallel) and the process-noise level of a logged run (`process_noise_nll`,
  `estimate_process_noise`: an EKF over x, v, z and an offset).
- `replay`: `simulate_run`, a logged run simulated as it was done (one set of rules), with
  process and measurement noise when given.
- `reference`: slow plain-Python twins of the kernels, for the tests.

Private numba kernels (flags in `_jit`): `_plant_kernels` (layout, ripple, one sub-step),
`_open_loop_kernels`, `_swarm_kernels`, `_closed_loop_kernels`, `_ensemble_kernels`, `_ekf_kernels`.

Nothing is imported here, so that ``import mill_ident`` does not load numba.
"""
