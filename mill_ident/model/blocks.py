"""The plant's and the rig's numba building blocks, for kernels outside `model` (the contour lab).

Only `model` imports its private kernel modules (tests/test_codebase.py); a numba kernel
elsewhere that simulates the plant calls these instead of re-deriving it. They are the very
functions of `_plant_kernels` and `_closed_loop_kernels` (inlined at numba-IR level):

- `prepare(plant, hq, dt, substeps)`: per-run constants of the integrator.
- `sample(x, v, vp, z, u, dist, offset, substeps, c, w, orders, ha, hb, cq, sq)`: one held
  sample of the plant (model.md eq. 14-17, 29, 38).
- `encoder(x, resolution)`, `drive_command(u, dac_lsb, u_sat)`: the rig's encoder and DAC + saturation.
- `feedforward(x, v, u_fb, comp, orders, a, b, phase)`: the identified ripple and friction feedforward.

`KERNEL_FILES`: the source files these come from; a kernel that numba caches should
invalidate its cache when they change (numba checks only the caching kernel's own file).
"""

from __future__ import annotations

from pathlib import Path

from . import _closed_loop_kernels, _jit, _plant_kernels
from ._closed_loop_kernels import _drive_command as drive_command
from ._closed_loop_kernels import _encoder as encoder
from ._closed_loop_kernels import _feedforward as feedforward
from ._plant_kernels import _prepare as prepare
from ._plant_kernels import _sample as sample

#: Source files of the blocks (and of the numba flags), for cache invalidation.
KERNEL_FILES = tuple(Path(m.__file__) for m in (_plant_kernels, _closed_loop_kernels, _jit))

__all__ = ["prepare", "sample", "encoder", "drive_command", "feedforward", "KERNEL_FILES"]
