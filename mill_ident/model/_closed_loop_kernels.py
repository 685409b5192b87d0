"""A run under its controller and feedforward, as a rig executes it (campaign-format.md). Private.

`_feedforward` is the model compensation (ripple eq. 16-17, static friction eq. 37, offset);
`_closed_loop` one controller update per sample on the scheme of `_plant_kernels`. The rig's
parts (`_encoder`, `_feedback`, `_drive_command`) are inline helpers that
`_ensemble_kernels` shares, so its runs are these runs bit for bit.
`simulate.simulate_closed_loop` is the public wrapper, `reference.closed_loop` the twin.
"""

from __future__ import annotations

import math

from ._jit import JIT, JIT_INLINE, drop_stale_cache, njit
from ._plant_kernels import _prepare, _sample, _saturate

# helpers of these files are inlined here: numba's cache must follow them (`_jit.drop_stale_cache`)
drop_stale_cache(__file__, ("_plant_kernels.py", "_jit.py"))


@njit(**JIT_INLINE)
def _encoder(x, resolution):
    """The encoder's reading of x (mm): rounded to whole counts of ``resolution`` (0: exact)."""
    if resolution > 0.0:
        return math.floor(x / resolution + 0.5) * resolution
    return x


@njit(**JIT_INLINE)
def _feedback(ctrl, kp, ki, kd, kv, e, e_prev, integ, v_est, dt):
    """(u_fb V, integral mm s) of controller ``ctrl`` on the error e (mm; e_prev one sample earlier).

    ctrl: 0 none, 1 p, 2 pi, 3 pd, 4 pid, 5 pv (campaign-format.md); v_est (mm/s) the encoder's
    backward difference; the integral is updated (pi, pid) before it is used.
    """
    u_fb = 0.0
    if ctrl == 1:
        u_fb = kp * e
    elif ctrl == 2:
        integ += e * dt
        u_fb = kp * e + ki * integ
    elif ctrl == 3:
        u_fb = kp * e + kd * (e - e_prev) / dt
    elif ctrl == 4:
        integ += e * dt
        u_fb = kp * e + ki * integ + kd * (e - e_prev) / dt
    elif ctrl == 5:
        u_fb = kv * (kp * e - v_est)
    return u_fb, integ


@njit(**JIT_INLINE)
def _drive_command(u, dac_lsb, u_sat):
    """The command the drive applies (V): u on the DAC's grid of ``dac_lsb`` (0: exact), saturated at +-u_sat."""
    if dac_lsb > 0.0:
        u = math.floor(u / dac_lsb + 0.5) * dac_lsb
    return _saturate(u, u_sat)


@njit(**JIT)
def _feedforward(x, v_est, u_fb, comp, corders, cha, chb, chq):
    """Model feedforward (V): ripple + static friction + offset, solved for the ripple's
    dependence on the total command u = u_fb + u_ff (the amplitude is linear in u).

    comp = [P, a0, a1, v0, a2, a3, vb, offset, a0_neg, a1_neg, v0_neg, a2_neg, delta]
    (`model.simulate.compensator_arrays`): the identified static map in any of its forms, a NaN
    negative-direction term taking the positive one's (model.md's map: all NaN, delta 2).
    """
    period = comp[0]
    w = 2.0 * math.pi * x / period
    sa = 0.0
    sb = 0.0
    for i in range(corders.size):
        sn = math.sin(corders[i] * w + chq[i])
        sa += cha[i] * sn
        sb += chb[i] * sn
    a0 = comp[1]
    a1 = comp[2]
    v0 = comp[3]
    a2 = comp[4]
    if v_est < 0.0:
        if not math.isnan(comp[8]):
            a0 = comp[8]
        if not math.isnan(comp[9]):
            a1 = comp[9]
        if not math.isnan(comp[10]):
            v0 = comp[10]
        if not math.isnan(comp[11]):
            a2 = comp[11]
    q = v_est / v0
    if comp[12] == 2.0:
        qq = q * q
    else:
        qq = abs(q) ** comp[12]
    g = a0 + a1 * math.exp(-qq)
    if v_est > 0.0:
        f = g
    elif v_est < 0.0:
        f = -g
    else:
        f = 0.0
    s = -v_est / comp[6]
    if s < 0.0:
        s = 0.0
    elif s > 1.0:
        s = 1.0
    f += a2 * v_est - comp[5] * s
    denom = 1.0 - sa
    if denom < 0.2:
        denom = 0.2
    u_total = (u_fb + f + comp[7] + sb) / denom
    return u_total - u_fb


@njit(**JIT_INLINE)
def _controller_update(k, x_read, xm_prev, e_prev, integ, dt, ctrl, kp, ki, kd, kv, r, u_open, comp_on, ff_mode,
                       u_ff_given, comp, corders, cha, chb, chq, encoder_res, meas_noise, dac_lsb, u_sat):
    """The rig's controller at sample k, as `_closed_loop` runs it: the encoder reads ``x_read`` (mm,
    plus meas_noise[k]), the feedback on e = r - x_meas (the previous sample's reading and error
    ``xm_prev``, ``e_prev``; at k = 0 the first ones), u_open, the feedforward, the DAC and the drive.
    Returns (x_meas mm, e mm, u_ff V, u V sent, integral mm s)."""
    xm = _encoder(x_read + meas_noise[k], encoder_res)
    if k == 0:
        xm_prev = xm
    e = r[k] - xm
    if k == 0:
        e_prev = e
    v_est = (xm - xm_prev) / dt
    u_fb, integ = _feedback(ctrl, kp, ki, kd, kv, e, e_prev, integ, v_est, dt)
    u_fb += u_open[k]
    u_ff = 0.0
    if comp_on[k]:
        if ff_mode == 1:
            u_ff = u_ff_given[k]
        elif ff_mode == 2:
            u_ff = _feedforward(xm, v_est, u_fb, comp, corders, cha, chb, chq)
    return xm, e, u_ff, _drive_command(u_fb + u_ff, dac_lsb, u_sat), integ


@njit(**JIT)
def _closed_loop(dt, substeps, plant, orders, ha, hb, hq, x0, v0, z0,
                 ctrl, kp, ki, kd, kv, r, u_open, comp_on, ff_mode, u_ff_given,
                 comp, corders, cha, chb, chq,
                 encoder_res, meas_noise, dac_lsb, u_sat, dist,
                 x_meas_out, u_out, u_ff_out, x_out, v_out):
    """A run as a rig executes it, one controller update per sample (ZOH).

    ctrl: 0 none, 1 p, 2 pi, 3 pd, 4 pid, 5 pv (campaign-format.md). u = u_open + u_fb + u_ff.
    ff_mode: 0 none, 1 the given u_ff_given where comp_on, 2 the model `comp` where comp_on.
    encoder_res mm (0: none), meas_noise mm per sample added before quantisation,
    dac_lsb V (0: none), u_sat V, dist V per sample (process disturbance).
    """
    n = r.size
    c, w, offset, cq, sq = _prepare(plant, hq, dt, substeps)
    x, v, vp, z = x0, v0, v0, z0
    integ = 0.0
    e_prev = 0.0
    xm_prev = 0.0
    for k in range(n):
        xm, e, u_ff, u, integ = _controller_update(k, x, xm_prev, e_prev, integ, dt, ctrl, kp, ki, kd, kv, r, u_open,
                                                   comp_on, ff_mode, u_ff_given, comp, corders, cha, chb, chq,
                                                   encoder_res, meas_noise, dac_lsb, u_sat)
        x_meas_out[k] = xm
        u_out[k] = u
        u_ff_out[k] = u_ff
        x_out[k] = x
        v_out[k] = v
        x, v, vp, z = _sample(x, v, vp, z, u, dist[k], offset, substeps, c, w, orders, ha, hb, cq, sq)
        e_prev = e
        xm_prev = xm
    return x, v, z
