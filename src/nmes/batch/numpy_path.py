"""The batch engine without numba: the same loop, vectorised over subjects with numpy.

It steps the reference objects themselves (sensor, controller, stimulation, plant
derivative with :func:`nmes.sim.integrators.rk4_step`), adding what cohorts need over
:func:`nmes.sim.loop.simulate`: a per-subject input delay, noise drawn block by block,
streaming metrics and decimated traces. It is the fallback when numba is not installed
and the reference the compiled kernel is tested against.
"""

from __future__ import annotations

import numpy as np

from nmes.batch import kernel as K
from nmes.batch.engine import (
    BatchResult,
    _block_times,
    _init,
    _Noise,
    finalize,
    status_strings,
)
from nmes.sim.integrators import rk4_step


def run_numpy(spec, *, time_block: int, trace_every: int, trace_sink) -> BatchResult:
    B, T, dt = spec.batch, spec.T, spec.dt
    plant, ctrl, sensor, stim = spec.plant, spec.controller, spec.sensor, spec.stimulation
    x, s_state = _init(spec)
    noise = _Noise(spec.noise_seeds) if spec.needs_noise else None
    dsamp = np.asarray(spec.delay_samples, dtype=np.int64)
    L = int(dsamp.max()) + 1
    dbuf = np.zeros((L, B))
    widx = 0
    held = np.zeros(B)
    alive = np.ones(B, dtype=bool)
    status = np.zeros(B, dtype=np.int8)
    end = np.full(B, T, dtype=np.int64)
    acc = np.zeros((K.N_ACC, B))
    for r in (K.A_MAXE_SS, K.A_MAXU_SS, K.A_MAXABS_U):
        acc[r] = -np.inf
    zeros_w = np.zeros((B, 1))
    dist = spec.disturbance
    h, nsub = spec.integration_step_s, spec.nsub
    nan_dd = np.full((B, 1), np.nan)
    cols = np.arange(B)
    y = c_state = None
    k0 = 0
    while k0 < T:
        k1 = min(k0 + time_block, T)
        t_blk, refs, pulses, ss, ext, flx = _block_times(spec, k0, k1)
        full_refs = spec.reference.sample_many(t_blk)  # (n, 5, 1)
        nz = noise.block(k1 - k0) if noise is not None else None
        n_dec = (k1 - k0 + trace_every - 1) // trace_every if trace_every else 0
        tr = np.empty((K.N_TRACE, n_dec, B))
        for r in range(k1 - k0):
            k = k0 + r
            t = k * dt
            nk = None if nz is None else nz[r][:, None]
            if k == 0:
                y, s_state = sensor.read(s_state, x[:, :1], x[:, 1:2], nan_dd, nk, dt)
                c_state = ctrl.init(B, 0.0, y, full_refs[0])
            else:
                y, s_state = sensor.read(s_state, x[:, :1], x[:, 1:2], nan_dd, nk, dt)
            u_cmd, c_state = ctrl.step(c_state, t, dt, y, full_refs[r])
            u = np.asarray(u_cmd, dtype=float)[:, 0]
            bad = ~np.isfinite(u) & alive
            if bad.any():
                status[bad] = K.ABORT_COMMAND
                end[bad] = k
                alive &= ~bad
            u = np.where(alive, u, 0.0)
            if pulses[r]:
                held = stim.clamp(u) if stim is not None else u
                held = np.where(alive, held, 0.0)
            dbuf[widx] = held
            ua = dbuf[(widx - dsamp) % L, cols]
            widx = (widx + 1) % L
            e = (refs[r, 0] - x[:, 0]) * K.DEG
            if n_dec and r % trace_every == 0:
                m = r // trace_every
                tr[K.TR_Q, m], tr[K.TR_DQ, m] = x[:, 0], x[:, 1]
                tr[K.TR_QM, m], tr[K.TR_UCMD, m], tr[K.TR_UA, m] = y.q[:, 0], u, ua
            wk = zeros_w if dist is None else dist.torque(t, B)
            uak = ua[:, None]

            def f(s, xs, uak=uak, wk=wk):
                return plant.derivative(s, xs, uak, wk, xs)

            for j in range(nsub):
                x = rk4_step(f, t + j * h, x, h)
            fin = np.all(np.isfinite(x), axis=1)
            blown = ~fin & alive
            if blown.any():
                status[blown] = K.ABORT_STATE
                end[blown] = k
                alive &= ~blown
            if not fin.all():
                x = np.where(np.isfinite(x), x, 0.0)
            a = alive
            e2 = e * e
            acc[K.A_N] += a
            acc[K.A_E2] += np.where(a, e2, 0.0)
            acc[K.A_U2] += np.where(a, u * u, 0.0)
            acc[K.A_UA2] += np.where(a, ua * ua, 0.0)
            acc[K.A_MAXABS_U] = np.where(a, np.maximum(acc[K.A_MAXABS_U], np.abs(u)),
                                         acc[K.A_MAXABS_U])
            if ss[r]:
                acc[K.A_N_SS] += a
                acc[K.A_E2_SS] += np.where(a, e2, 0.0)
                acc[K.A_MAXE_SS] = np.where(a, np.maximum(acc[K.A_MAXE_SS], np.abs(e)),
                                            acc[K.A_MAXE_SS])
                acc[K.A_MAXU_SS] = np.where(a, np.maximum(acc[K.A_MAXU_SS], u),
                                            acc[K.A_MAXU_SS])
                if ext[r]:
                    acc[K.A_N_EXT] += a
                    acc[K.A_E2_EXT] += np.where(a, e2, 0.0)
                if flx[r]:
                    acc[K.A_N_FLX] += a
                    acc[K.A_E2_FLX] += np.where(a, e2, 0.0)
        if n_dec and trace_sink is not None:
            sel = np.arange(0, k1 - k0, trace_every)
            trace_sink(k0 + sel, t_blk[sel], refs[sel, 0], tr)
        k0 = k1
    return BatchResult(
        metrics=finalize(acc, spec.settle_s),
        status=status_strings(status, end, dt),
        end_index=end,
        x_final=x,
        backend="numpy",
    )
