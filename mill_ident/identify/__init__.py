"""Identification, dissertation sections 2.3-2.5: one module per stage and the pipeline over them.

- `ripple` (with `ripple_grid`, `ripple_spectrum`, `ripple_lsq`): force ripple, eq. 16-17;
- `rigid`: motor constant K, viscous and Coulomb friction, offset, eq. 21-28;
- `static`: the static friction map, eq. 32, 37; `dynamic`: sigma0, sigma1, a3_dyn, eq. 33, 38;
- `pso`: the particle swarm of eq. 34-36; `result`: the one result shape of every stage;
- `pipeline`: `fit` (``mill_ident.fit``) and `FitConfig`, ripple -> rigid -> static -> dynamic.

docs/stages.md maps each stage to its equations and tests.
"""
