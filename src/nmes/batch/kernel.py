"""The compiled batch kernel: B subjects of the knee closed loop, subject axis innermost.

One call advances every subject over the control ticks [k0, k1) of a trial. Each tick,
for a block of subjects at a time (blocks run in parallel threads), in the order of
:func:`nmes.sim.loop.simulate`:

    sense (encoder: noise, quantisation, filtered backward-difference velocity)
    -> controller: RISE (3-17), (3-18) | NN+RISE (3-54)...(3-58) | PD + compensator
       (5-37), (5-42)
    -> abort on a non-finite command -> pulse-rate hold + clamp (nmes.stimulation)
    -> per-subject input delay line (the electromechanical delay, ch. 5.5)
    -> RK4 over the substeps with the input and disturbance torque held
    -> streaming metrics (sums of squares, maxima) and decimated traces.

Layout is structure-of-arrays: every per-subject quantity is a row of a C-contiguous
``(n, B)`` array, so the innermost loops run over contiguous subjects and LLVM
vectorises them (the four RK4 stages run in one loop over subjects with the stage
states in registers; :func:`entry` gives LLVM the alias-check budget that loop needs;
a single subject has its own scalar build). The plant right-hand side is the single source of
:mod:`nmes.plants.knee_kernel`, compiled here with the branch-free transcendental
functions of :mod:`nmes.batch.vmath` bound in place of numpy's (what lets those loops
vectorise). The reference trajectory, the pulse schedule and the steady-state /
extension / flexion masks are computed once per tick for all subjects by the caller.
Nothing is allocated inside the tick loop.
"""

from __future__ import annotations

import types

import numpy as np

from nmes.batch import vmath
from nmes.plants import knee_kernel

# Controller kinds.
RISE, NN_RISE, PD_COMP = 0, 1, 2
# Sensor kinds.
IDEAL, ENCODER = 0, 1
# Abort codes (status).
OK, ABORT_COMMAND, ABORT_STATE = 0, 1, 2
# Rows of the per-subject metric accumulator ``acc`` (N_ACC, B).
(A_N, A_E2, A_N_SS, A_E2_SS, A_MAXE_SS, A_U2, A_MAXU_SS, A_MAXABS_U, A_UA2, A_N_EXT,
 A_E2_EXT, A_N_FLX, A_E2_FLX) = range(13)  # fmt: skip
N_ACC = 13
# Rows of the per-subject loop state ``ls`` (N_LS, B).
S_QPREV, S_DQF, S_QM, S_DQM, S_HELD, S_UA, S_UCMD = range(7)
N_LS = 7
# Rows of the RISE state (also the feedback of NN+RISE).
R_NU, R_E20 = 0, 1
# Rows of the trace output (N_TRACE, n_dec, B).
TR_Q, TR_DQ, TR_QM, TR_UCMD, TR_UA = range(5)
N_TRACE = 5
DEG = 180.0 / np.pi
BLOCK = 64  # subjects per block: a block's state and scratch stay in the L1/L2 caches
NMAX = BLOCK  # most subjects a tick block handles (1 in the single-subject build)


def prange(n):  # replaced by numba.prange when compiled
    return range(n)


# --------------------------------------------------------------------------- sources


def clamp_hold(u, lower, upper):
    """:meth:`nmes.stimulation.Stimulation.clamp` for one value: NaN -> 0, clip."""
    h = u if u == u else 0.0
    h = lower if h < lower else h
    return upper if h > upper else h


def sgn(x):
    """numpy.sign for one value (0 at 0, NaN for NaN)."""
    return 1.0 if x > 0.0 else (-1.0 if x < 0.0 else x * 0.0)


def sigmoid(z):
    """:func:`nmes.controllers.nn.sigmoid` for one value (both branches use exp(-|z|))."""
    az = z if z >= 0.0 else -z
    e = np.exp(-az)
    return 1.0 / (1.0 + e) if z >= 0.0 else e / (1.0 + e)


def derivative(t, q, dq, xa, ph, u, w, p, calcium, fatigue):
    """(q', q'', x', phi') of one subject: :func:`nmes.plants.knee_kernel._rhs` with
    scalar states (x, phi are 0 when the ch. 4 states are off) and ``p`` a tuple.

    Every model term is knee_kernel's: :func:`~nmes.plants.knee_kernel.acceleration`,
    :func:`~nmes.plants.knee_kernel.recruitment` and the calcium (4-5) and fatigue (4-7)
    rates :func:`~nmes.plants.knee_kernel.calcium_rate`,
    :func:`~nmes.plants.knee_kernel.fatigue_rate` (a unit test keeps this equal to _rhs).
    """
    if calcium:
        act = xa * ph if fatigue else xa
        dx = knee_kernel.calcium_rate(xa, u, p)  # (4-5)
        dph = knee_kernel.fatigue_rate(xa, ph, p) if fatigue else 0.0  # (4-7)
    else:
        act = knee_kernel.recruitment(u, p)
        dx = 0.0
        dph = 0.0
    return dq, knee_kernel.acceleration(t, q, dq, act, w, p), dx, dph


def param_tuple(P, b):  # replaced by a generated, unrolled version when compiled
    return tuple(P[:, b])


def _make_param_tuple(n):
    src = "def param_tuple(P, b):\n    return (" + ", ".join(
        f"P[{i}, b]" for i in range(n)) + ",)\n"
    ns: dict = {}
    exec(src, ns)
    return ns["param_tuple"]


def _tick_block(k, b0, n, t, cfg, arr, scr, tick):
    """One control tick for subjects [b0, b0 + n); see the module docstring.

    Arguments are grouped (numba inlines calls of at most 30 arguments): ``cfg`` the
    scalar settings, ``arr`` the per-subject arrays, ``scr`` the block's scratch,
    ``tick`` this tick's shared inputs.
    """
    n = min(n, NMAX)  # NMAX = 1 in the single-subject build: LLVM then keeps loops scalar
    (dt, h, nsub, calcium, fatigue, nx, has_stim, lower, upper, sensor, res, a_vel, noise_rad,
     n_dist, ctrl, N2, gamma1, gamma2, W_B, U_B, d_a, pd_B, has_noise) = cfg
    (X, P, ls, acc, end, alive, status, dbuf, dsamp, dist_a, dist_w, dist_p, wk, ev, gains,
     cs, nn_U, nn_W, pd_hist, tr_out) = arr
    EM, sc = scr
    ref, pulse, ss, ext, flx, noise_row, widx, pd_idx, tr_on, tr_m = tick
    qd = ref[0]
    dqd = ref[1]
    # ---- sense (the measurement at k = 0 was taken at initialisation)
    if k > 0:
        if sensor == ENCODER:
            for i in range(n):
                b = b0 + i
                qn = X[0, b] + noise_rad * noise_row[b] if has_noise else X[0, b]
                qm = np.rint(qn / res) * res
                dqf = ls[S_DQF, b] + a_vel * ((qm - ls[S_QPREV, b]) / dt - ls[S_DQF, b])
                ls[S_QPREV, b] = qm
                ls[S_DQF, b] = dqf
                ls[S_QM, b] = qm
                ls[S_DQM, b] = dqf
        else:
            for i in range(n):
                b = b0 + i
                ls[S_QM, b] = X[0, b]
                ls[S_DQM, b] = X[1, b]
    # ---- controller
    if ctrl == RISE or ctrl == NN_RISE:
        for i in range(n):
            b = b0 + i
            e1 = qd - ls[S_QM, b]  # (3-1)
            e2 = (dqd - ls[S_DQM, b]) + gains[2, b] * e1  # (3-2)
            k1 = gains[0, b] + 1.0
            ls[S_UCMD, b] = k1 * (e2 - cs[R_E20, b]) + cs[R_NU, b]  # (3-17)
            cs[R_NU, b] = cs[R_NU, b] + dt * (k1 * gains[3, b] * e2 + gains[1, b] * sgn(e2))
            ev[b] = e2
    if ctrl == NN_RISE:
        _nn_block(b0, n, ref, dt, ls, ev, nn_U, nn_W, sc, N2, gamma1, gamma2, W_B, U_B)
    if ctrl == PD_COMP:
        for i in range(n):
            EM[i] = 0.0
        for j in range(d_a):  # the finite integral of past commands, dt sum u (5-37)
            for i in range(n):
                EM[i] += pd_hist[j, b0 + i]
        for i in range(n):
            b = b0 + i
            e1 = qd - ls[S_QM, b]
            e2 = (dqd - ls[S_DQM, b]) + gains[1, b] * e1 - (dt * EM[i]) * pd_B  # (5-37)
            ls[S_UCMD, b] = gains[0, b] * e2  # (5-42)
        if d_a > 0:
            for i in range(n):
                pd_hist[pd_idx, b0 + i] = ls[S_UCMD, b0 + i]
    # ---- abort on a non-finite command, pulse-rate hold + clamp, delay line
    L = dbuf.shape[0]
    for i in range(n):
        b = b0 + i
        u = ls[S_UCMD, b]
        al = alive[b]
        bad = al and not (u - u == 0.0)
        al = al and not bad
        alive[b] = al
        status[b] = ABORT_COMMAND if bad else status[b]
        end[b] = k if bad else end[b]
        u = u if al else 0.0
        ls[S_UCMD, b] = u
        hv = clamp_hold(u, lower, upper) if has_stim else u
        hv = hv if al else 0.0
        held = hv if pulse else ls[S_HELD, b]
        ls[S_HELD, b] = held
        dbuf[widx, b] = held
        j = widx - dsamp[b]
        j = j + L if j < 0 else j
        ls[S_UA, b] = dbuf[j, b]
    # ---- disturbance torque tau_d(t_k), held over the sample; error of sample k
    for i in range(n):
        b = b0 + i
        wk[b] = 0.0
        EM[i] = (qd - X[0, b]) * DEG
    for c in range(n_dist):
        for i in range(n):
            b = b0 + i
            wk[b] += dist_a[c, b] * np.sin(dist_w[c, b] * t + dist_p[c, b])
    if tr_on:
        for i in range(n):
            b = b0 + i
            tr_out[TR_Q, tr_m, b] = X[0, b]
            tr_out[TR_DQ, tr_m, b] = X[1, b]
            tr_out[TR_QM, tr_m, b] = ls[S_QM, b]
            tr_out[TR_UCMD, tr_m, b] = ls[S_UCMD, b]
            tr_out[TR_UA, tr_m, b] = ls[S_UA, b]
    # ---- RK4 over the substeps, input and disturbance held (as knee_kernel._advance).
    # Per substep, one loop over the block's subjects runs the four stages in scalars
    # (the stage states never touch memory) and writes the new state once. Indices are
    # unsigned (no negative-index wraparound) and the state rows are 1-D views, so the
    # loop's addresses are affine in the subject and LLVM vectorises it.
    hh = 0.5 * h
    h6 = h / 6.0
    X0 = X[0]
    X1 = X[1]
    X2 = X[2]
    X3 = X[3]
    UA = ls[S_UA]
    for j in range(nsub):
        s0 = t + j * h
        s1 = s0 + hh
        s2 = s0 + h
        for ii in range(n):
            b = np.uint64(b0 + ii)
            pb = param_tuple(P, b)
            ua = UA[b]
            w = wk[b]
            q = X0[b]
            dq = X1[b]
            xa = X2[b]
            ph = X3[b]
            a0, a1, a2, a3 = derivative(s0, q, dq, xa, ph, ua, w, pb, calcium, fatigue)
            c0, c1, c2, c3 = derivative(s1, q + hh * a0, dq + hh * a1, xa + hh * a2,
                                        ph + hh * a3, ua, w, pb, calcium, fatigue)
            d0, d1, d2, d3 = derivative(s1, q + hh * c0, dq + hh * c1, xa + hh * c2,
                                        ph + hh * c3, ua, w, pb, calcium, fatigue)
            e0, e1, e2, e3 = derivative(s2, q + h * d0, dq + h * d1, xa + h * d2,
                                        ph + h * d3, ua, w, pb, calcium, fatigue)
            X0[b] = q + h6 * (a0 + 2.0 * (c0 + d0) + e0)
            X1[b] = dq + h6 * (a1 + 2.0 * (c1 + d1) + e1)
            X2[b] = xa + h6 * (a2 + 2.0 * (c2 + d2) + e2)
            X3[b] = ph + h6 * (a3 + 2.0 * (c3 + d3) + e3)
    # ---- blown-up states, then the metrics of sample k
    x2 = nx > 2
    x3 = nx > 3
    for i in range(n):
        b = b0 + i
        fin = (X[0, b] - X[0, b] == 0.0) and (X[1, b] - X[1, b] == 0.0)
        if x2:
            fin = fin and (X[2, b] - X[2, b] == 0.0)
        if x3:
            fin = fin and (X[3, b] - X[3, b] == 0.0)
        al = alive[b]
        bad = al and not fin
        al = al and not bad
        alive[b] = al
        status[b] = ABORT_STATE if bad else status[b]
        end[b] = k if bad else end[b]
        a = 1.0 if al else 0.0
        e = EM[i]
        e2 = e * e if al else 0.0
        u = ls[S_UCMD, b]
        ua = ls[S_UA, b]
        acc[A_N, b] += a
        acc[A_E2, b] += e2
        acc[A_U2, b] += u * u if al else 0.0
        acc[A_UA2, b] += ua * ua if al else 0.0
        au = u if u >= 0.0 else -u
        m = acc[A_MAXABS_U, b]
        acc[A_MAXABS_U, b] = au if (al and au > m) else m
        if ss:
            ae = e if e >= 0.0 else -e
            acc[A_N_SS, b] += a
            acc[A_E2_SS, b] += e2
            m = acc[A_MAXE_SS, b]
            acc[A_MAXE_SS, b] = ae if (al and ae > m) else m
            m = acc[A_MAXU_SS, b]
            acc[A_MAXU_SS, b] = u if (al and u > m) else m
            if ext:
                acc[A_N_EXT, b] += a
                acc[A_E2_EXT, b] += e2
            if flx:
                acc[A_N_FLX, b] += a
                acc[A_E2_FLX, b] += e2
    for c in range(4):
        for i in range(n):
            b = b0 + i
            v = X[c, b]
            X[c, b] = v if v - v == 0.0 else 0.0


def _nn_block(b0, n, ref, dt, ls, ev, U, W, sc, N2, gamma1, gamma2, W_B, U_B):
    """NN feedforward and weight updates of NN+RISE, (3-54), (3-55), (3-57), for a block.

    ``ls[S_UCMD]`` holds the RISE feedback mu (3-56) on entry and V = f^ + mu (3-54) on
    return; ``ev`` holds e2. U is ``(4 N2, B)`` (row i N2 + j is U[i, j]), W is
    ``(N2 + 1, B)``; ``sc`` is scratch ``(3 N2 + 7, BLOCK)``. The updates use the
    weights at t_k (forward Euler) and the projection of
    :func:`nmes.controllers.nn.projected_step` (3-46), (3-47).
    """
    x1 = ref[0]  # x_d = [1, q_d, q_d', q_d''] (3-55)
    x2 = ref[1]
    x3 = ref[2]
    d1 = ref[1]  # its derivative [0, q_d', q_d'', q_d''']
    d2 = ref[2]
    d3 = ref[3]
    SWE = 0
    R = 2 * N2
    F = 3 * N2
    NW, IW, NU, IU, NW2, NU2 = F + 1, F + 2, F + 3, F + 4, F + 5, F + 6
    for i in range(n):
        w0 = W[0, b0 + i]
        sc[F, i] = w0
        sc[NW, i] = w0 * w0
        sc[IW, i] = 0.0
        sc[NU, i] = 0.0
        sc[IU, i] = 0.0
    for j in range(N2):
        for i in range(n):
            b = b0 + i
            e2 = ev[b]
            u0 = U[j, b]
            u1 = U[N2 + j, b]
            u2 = U[2 * N2 + j, b]
            u3 = U[3 * N2 + j, b]
            z = ((u0 + u1 * x1) + u2 * x2) + u3 * x3  # U^T x_d
            s = sigmoid(z)
            ds = s * (1.0 - s)  # sigma'
            utx = (u1 * d1 + u2 * d2) + u3 * d3  # U^T x_d'
            wj = W[j + 1, b]
            sc[F, i] += wj * s  # f^ = W^T sigma (3-55)
            rw = (gamma1 * (ds * utx)) * e2  # Gamma1 sigma' U^T x_d' e2 (3-57)
            sc[R + j, i] = rw
            sc[NW, i] += wj * wj
            sc[IW, i] += wj * rw
            swe = (ds * wj) * e2  # sigma'^T W e2
            sc[SWE + j, i] = swe
            sc[NU, i] += ((u0 * u0 + u1 * u1) + u2 * u2) + u3 * u3
            sc[IU, i] += (u1 * ((gamma2 * d1) * swe) + u2 * ((gamma2 * d2) * swe)) + u3 * (
                (gamma2 * d3) * swe)
    for i in range(n):
        b = b0 + i
        n2 = sc[NW, i]
        inner = sc[IW, i]
        cw = inner / (n2 if n2 > 0.0 else 1.0) if (n2 >= W_B and inner > 0.0) else 0.0
        n2 = sc[NU, i]
        inner = sc[IU, i]
        cu = inner / (n2 if n2 > 0.0 else 1.0) if (n2 >= U_B and inner > 0.0) else 0.0
        sc[NW, i] = cw
        sc[NU, i] = cu
        w0 = W[0, b] + dt * (0.0 - cw * W[0, b])
        W[0, b] = w0
        sc[NW2, i] = w0 * w0
        sc[NU2, i] = 0.0
        ls[S_UCMD, b] = sc[F, i] + ls[S_UCMD, b]  # V = f^ + mu (3-54)
    for j in range(N2):
        for i in range(n):
            b = b0 + i
            cw = sc[NW, i]
            cu = sc[NU, i]
            wj = W[j + 1, b]
            wn = wj + dt * (sc[R + j, i] - cw * wj)
            W[j + 1, b] = wn
            sc[NW2, i] += wn * wn
            swe = sc[SWE + j, i]
            u0 = U[j, b]
            u1 = U[N2 + j, b]
            u2 = U[2 * N2 + j, b]
            u3 = U[3 * N2 + j, b]
            v0 = u0 + dt * (0.0 - cu * u0)
            v1 = u1 + dt * ((gamma2 * d1) * swe - cu * u1)
            v2 = u2 + dt * ((gamma2 * d2) * swe - cu * u2)
            v3 = u3 + dt * ((gamma2 * d3) * swe - cu * u3)
            U[j, b] = v0
            U[N2 + j, b] = v1
            U[2 * N2 + j, b] = v2
            U[3 * N2 + j, b] = v3
            sc[NU2, i] += ((v0 * v0 + v1 * v1) + v2 * v2) + v3 * v3
    for i in range(n):
        n2 = sc[NW2, i]
        sc[NW2, i] = np.sqrt(W_B / (n2 if n2 > 0.0 else 1.0)) if n2 > W_B else 1.0
        n2 = sc[NU2, i]
        sc[NU2, i] = np.sqrt(U_B / (n2 if n2 > 0.0 else 1.0)) if n2 > U_B else 1.0
    for j in range(N2 + 1):
        for i in range(n):
            W[j, b0 + i] = W[j, b0 + i] * sc[NW2, i]
    for j in range(4 * N2):
        for i in range(n):
            U[j, b0 + i] = U[j, b0 + i] * sc[NU2, i]


def run_ticks(
    k0, k1, t0_index, dt, h, nsub, refs, pulses, ss_mask, ext_mask, flx_mask, noise, has_noise,
    X, P, calcium, fatigue, ls, acc, end, alive, status, dbuf, widx0, dsamp, has_stim, lower,
    upper, sensor, res, a_vel, noise_rad, dist_a, dist_w, dist_p, ctrl, gains, cs, nn_U, nn_W,
    N2, gamma1, gamma2, W_B, U_B, pd_hist, pd_idx0, d_a, pd_B, tr_every, tr_out,
):
    """Advance all subjects over the ticks [k0, k1).

    Time-indexed inputs (refs (n, 5), pulses, masks, noise (n, B)) start at tick
    ``t0_index``; every ``tr_every``-th tick (k0 a multiple of it) is traced into
    ``tr_out[:, (k - k0) // tr_every, :]``. ``widx0`` and ``pd_idx0`` are the ring
    positions at k0; the caller advances them by k1 - k0.
    """
    B = X.shape[1]
    nx = X.shape[0]
    n_dist = dist_a.shape[0]
    nblocks = (B + BLOCK - 1) // BLOCK
    L = dbuf.shape[0]
    cfg = (dt, h, nsub, calcium, fatigue, nx, has_stim, lower, upper, sensor, res, a_vel,
           noise_rad, n_dist, ctrl, N2, gamma1, gamma2, W_B, U_B, d_a, pd_B, has_noise)
    arr = (X, P, ls, acc, end, alive, status, dbuf, dsamp, dist_a, dist_w, dist_p, cs[2], cs[3],
           gains, cs, nn_U, nn_W, pd_hist, tr_out)
    for blk in prange(nblocks):
        b0 = blk * BLOCK
        n = min(BLOCK, B - b0)
        EM = np.empty(BLOCK)
        sc = np.empty((3 * N2 + 7, BLOCK))
        scr = (EM, sc)
        widx = widx0
        pd_idx = pd_idx0
        for k in range(k0, k1):
            r = k - t0_index
            tr_on = tr_every > 0 and (k - k0) % tr_every == 0
            tr_m = (k - k0) // tr_every if tr_on else 0
            nrow = r if has_noise else 0
            tick = (refs[r], pulses[r], ss_mask[r], ext_mask[r], flx_mask[r], noise[nrow],
                    widx, pd_idx, tr_on, tr_m)
            _tick_block(k, b0, n, k * dt, cfg, arr, scr, tick)
            widx = widx + 1
            widx = 0 if widx == L else widx
            if d_a > 0:
                pd_idx = pd_idx + 1
                pd_idx = 0 if pd_idx == d_a else pd_idx
    return 0


# --------------------------------------------------------------------------- compilation

try:
    import numba as _nb
    from numba.extending import intrinsic as _intrinsic

    HAVE_NUMBA = True
except ImportError:  # pragma: no cover - exercised where numba is absent
    HAVE_NUMBA = False


def _compile():
    """Compile the sources above with vmath bound as ``np`` (exp, sin, arctan, tanh)."""
    from numba import types as nt

    @_intrinsic
    def bits_to_float(typingctx, i):
        sig = nt.float64(nt.int64)

        def codegen(context, builder, signature, args):
            return builder.bitcast(args[0], context.get_value_type(nt.float64))

        return sig, codegen

    @_intrinsic
    def llvm_sqrt(typingctx, x):
        sig = nt.float64(nt.float64)

        def codegen(context, builder, signature, args):
            fn = builder.module.declare_intrinsic("llvm.sqrt", [args[0].type])
            return builder.call(fn, args)

        return sig, codegen

    inline = _nb.njit(inline="always", error_model="numpy")

    def rebind(fn, g, jit=inline, name=None):
        code = fn.__code__ if name is None else fn.__code__.replace(co_name=name,
                                                                   co_qualname=name)
        return jit(types.FunctionType(code, g, code.co_name, fn.__defaults__))

    gv = dict(vars(vmath))
    gv["bits_to_float"] = bits_to_float
    vexp = rebind(vmath.exp, gv)
    gv["exp"] = vexp
    fake_np = types.ModuleType("nmes_batch_vnp")
    fake_np.exp = vexp
    fake_np.sin = rebind(vmath.sin, gv)
    fake_np.arctan = rebind(vmath.arctan, gv)
    fake_np.tanh = rebind(vmath.tanh, gv)
    fake_np.sqrt = inline(lambda x: llvm_sqrt(x))
    for name in ("minimum", "maximum", "rint", "pi", "empty", "floor", "int64", "uint64"):
        setattr(fake_np, name, getattr(np, name))

    gk = dict(vars(knee_kernel))
    gk["np"] = fake_np
    gk["load_and_inertia"] = rebind(knee_kernel.load_and_inertia, gk)
    gk["recruitment"] = rebind(knee_kernel.recruitment, gk)
    gk["acceleration"] = rebind(knee_kernel.acceleration, gk)
    gk["calcium_rate"] = rebind(knee_kernel.calcium_rate, gk)
    gk["fatigue_rate"] = rebind(knee_kernel.fatigue_rate, gk)
    kk_ns = types.ModuleType("nmes_batch_kk")
    for name in ("acceleration", "recruitment", "calcium_rate", "fatigue_rate"):
        setattr(kk_ns, name, gk[name])

    g = dict(globals())
    g["np"] = fake_np
    g["knee_kernel"] = kk_ns
    g["prange"] = _nb.prange
    g["param_tuple"] = inline(_make_param_tuple(knee_kernel.N_PARAMS))
    for name in ("clamp_hold", "sgn", "sigmoid", "derivative"):
        g[name] = rebind(globals()[name], g)
    # FMA contraction is the one liberty taken (results differ from numpy in the last
    # bits, well inside the tested 1e-9); a batch and its subjects alone stay identical.
    plain = _nb.njit(error_model="numpy", nogil=True, _nrt=False, fastmath={"contract"})
    g["_nn_block"] = rebind(_nn_block, g, plain)
    g["_tick_block"] = rebind(_tick_block, g, plain)
    par = _nb.njit(parallel=True, error_model="numpy", cache=True, nogil=True)
    ser = _nb.njit(error_model="numpy", cache=True, nogil=True)
    g_ser = dict(g)
    g_ser["prange"] = range
    # One subject (a single trial): the same source with NMAX = 1, so no loop is
    # vectorised and no run-time alias check is paid on every tick.
    g_one = dict(g_ser)
    g_one["NMAX"] = 1
    # Its own name: compiled functions are linked by name, and cached libraries loaded
    # in a later process must not resolve one build's _tick_block to the other's.
    g_one["_tick_block"] = rebind(_tick_block, g_one, plain, "_tick_block_one")
    # numba's cache keys on the function's name and file, not on the inlined sources of
    # other modules: name the entry points after a hash of all the sources they inline.
    tag = _source_tag()
    _COMPILED.update(g)
    return (rebind(run_ticks, g, par, f"run_ticks_par_{tag}"),
            rebind(run_ticks, g_ser, ser, f"run_ticks_ser_{tag}"),
            rebind(run_ticks, g_one, ser, f"run_ticks_one_{tag}"))


def _source_tag() -> str:
    import hashlib
    import inspect

    h = hashlib.sha1()
    for mod in (vmath, knee_kernel):
        h.update(inspect.getsource(mod).encode())
    h.update(open(__file__, "rb").read())
    return h.hexdigest()[:10]


_LLVM_WIDE = [None]  # the alias-check budget last given to LLVM (None: LLVM's default)


def entry(batch: int, threads: bool):
    """The compiled entry point for ``batch`` subjects (numba compiles it on first call).

    The subject loop of the RK4 stages reads ~40 parameter rows and writes the state
    rows: LLVM needs more run-time alias checks to vectorise it than its default allows
    (the checks run once per loop, not per subject). That LLVM setting is process-wide
    and only matters while compiling; the single-subject build compiles with LLVM's
    default, which keeps its scalar code lean.
    """
    wide = batch > 1
    if _LLVM_WIDE[0] is not wide:  # setting it costs ~0.5 ms: only on a change
        import llvmlite.binding as llvm

        llvm.set_option("nmes", f"-vectorize-memory-check-threshold={1024 if wide else 128}")
        _LLVM_WIDE[0] = wide
    if not wide:
        return run_ticks_one
    return run_ticks_parallel if (threads and batch > BLOCK) else run_ticks_serial


_COMPILED: dict = {}  # the compiled helpers, for inspection (asm, LLVM IR)
run_ticks_parallel = run_ticks_serial = run_ticks_one = None
if HAVE_NUMBA:
    run_ticks_parallel, run_ticks_serial, run_ticks_one = _compile()
