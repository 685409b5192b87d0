"""A run under its controller and feedforward on a rig with effects the model lacks (issue 22). Private.

The twin's unmodelled effects (`mill_ident.twin.effects.UnmodelledEffects` defines them) on the
scheme of `_closed_loop_kernels._closed_loop`, whose helpers it inlines:

- drive delay n (samples): the drive applies the command sent n samples earlier, u[k - n]
  over sample k; before the run it held the first command, u[0] (a rig's drive powers up
  on the first command it is sent). u_out logs the command sent, u[k].
- structural mode: the scale reads x + q, q'' + 2 zeta w q' + w^2 q = -p x''. q is
  integrated exactly (ZOH) over every sub-step of the plant with the sub-step's mean
  acceleration (v_new - v) / h held: (q, q')_new = Ad (q, q') + Bd (v_new - v) / h, Ad, Bd
  the exact discretisation at h (`effects_loop.mode_matrices`). The encoder, the
  controller, the feedforward and x_meas_out all see the scale's reading.
- dry friction along the stroke: a0, a1 (and a0_neg, a1_neg) scaled by
  1 + c sin(kc (x_k - xc)), kc = 2 pi / wavelength, at the sample's true position x_k and
  held over the sample (the integrator's constants rebuilt once per sample).

A drift is a disturbance: the caller adds it to dist. With delay 0, Bd = 0 and c = 0 this
kernel does the operations of `_closed_loop` in the same order (the same bits).
`effects_loop.closed_loop_with_effects` is the public wrapper, `reference_effects` the twin.
"""

from __future__ import annotations

import math

from ._closed_loop_kernels import _controller_update
from ._jit import JIT, JIT_INLINE, drop_stale_cache, njit
from ._plant_kernels import _prepare, _ripple_affine, _substep

# helpers of these files are inlined here: numba's cache must follow them (`_jit.drop_stale_cache`)
drop_stale_cache(__file__, ("_plant_kernels.py", "_closed_loop_kernels.py", "_jit.py"))


@njit(**JIT_INLINE)
def _scaled_dry_friction(c, factor):
    """The `_plant_kernels._constants` tuple c with a0, a1, a0_neg, a1_neg (V) times ``factor``."""
    K, a0, a1, inv_v0, a2, a3, sigma0, inv_sigma0, sigma1, inv_vb, h, a0n, a1n, inv_v0n, a2n, delta = c
    return (K, a0 * factor, a1 * factor, inv_v0, a2, a3, sigma0, inv_sigma0, sigma1, inv_vb, h,
            a0n * factor, a1n * factor, inv_v0n, a2n, delta)


@njit(**JIT_INLINE)
def _sample_with_mode(x, v, vp, z, q, qd, u, dist, offset, substeps, c, w, orders, ha, hb, cq, sq, ad, bd, inv_h):
    """`_plant_kernels._sample` (held command u V, disturbance dist V) with the mode (q mm, q' mm/s)
    advanced exactly over each sub-step on its mean acceleration (mm/s^2)."""
    fr0, fr1 = _ripple_affine(x, u, w, orders, ha, hb, cq, sq)
    drive = u - offset - dist - fr0
    xk = x
    for _ in range(substeps):
        v_start = v
        x, v, vp, z = _substep(x, v, vp, z, drive, fr1, xk, c)
        acc = (v - v_start) * inv_h
        q_new = ad[0, 0] * q + ad[0, 1] * qd + bd[0] * acc
        qd = ad[1, 0] * q + ad[1, 1] * qd + bd[1] * acc
        q = q_new
    return x, v, vp, z, q, qd


@njit(**JIT)
def _closed_loop_effects(dt, substeps, plant, orders, ha, hb, hq, x0, v0, z0,
                         ctrl, kp, ki, kd, kv, r, u_open, comp_on, ff_mode, u_ff_given,
                         comp, corders, cha, chb, chq,
                         encoder_res, meas_noise, dac_lsb, u_sat, dist,
                         delay, ad, bd, coulomb, coulomb_k, coulomb_center,
                         x_meas_out, u_out, u_ff_out, x_out, v_out, x_scale_out, u_applied_out):
    """`_closed_loop` (same arguments and outputs first) on a rig with the module docstring's effects.

    delay: samples (>= 0); ad (2, 2), bd (2,): the mode's discretisation at h = dt / substeps
    (bd = 0: no mode); coulomb: relative amplitude c, coulomb_k = 2 pi / wavelength (rad/mm),
    coulomb_center (mm). x_scale_out: x + q (mm, before noise and encoder); u_applied_out: the
    command the drive held over each sample (V). Returns (x, v, z) after the last sample.
    """
    n = r.size
    c, w, offset, cq, sq = _prepare(plant, hq, dt, substeps)
    inv_h = substeps / dt
    x, v, vp, z = x0, v0, v0, z0
    q = 0.0
    qd = 0.0
    integ = 0.0
    e_prev = 0.0
    xm_prev = 0.0
    for k in range(n):
        x_scale = x + q
        xm, e, u_ff, u, integ = _controller_update(k, x_scale, xm_prev, e_prev, integ, dt, ctrl, kp, ki, kd, kv, r,
                                                   u_open, comp_on, ff_mode, u_ff_given, comp, corders, cha, chb,
                                                   chq, encoder_res, meas_noise, dac_lsb, u_sat)
        x_meas_out[k] = xm
        u_out[k] = u
        u_ff_out[k] = u_ff
        x_out[k] = x
        v_out[k] = v
        x_scale_out[k] = x_scale
        u_applied = u_out[k - delay] if k >= delay else u_out[0]
        u_applied_out[k] = u_applied
        ck = c
        if coulomb != 0.0:
            ck = _scaled_dry_friction(c, 1.0 + coulomb * math.sin(coulomb_k * (x - coulomb_center)))
        x, v, vp, z, q, qd = _sample_with_mode(x, v, vp, z, q, qd, u_applied, dist[k], offset, substeps, ck, w,
                                               orders, ha, hb, cq, sq, ad, bd, inv_h)
        e_prev = e
        xm_prev = xm
    return x, v, z
