"""The one closed-loop tick, written once and compiled per combination of components.

Each control tick k (t_k = k dt), for a block of subjects at a time:

    disturbance tau_d(t_k) -> sense (from tick 1 on; tick 0 is sensed before the
    controller's init) -> controller law -> abort on a non-finite command -> input limit
    (abort or saturate) -> stimulation pulse-rate hold and clamp -> physical input delay
    line (the electromechanical delay, ch. 5.5) -> trace -> RK4 over the substeps with
    the applied input and tau_d held (zero-order hold), the state history of a
    state-delayed plant (ch. 6) advanced on the integration grid -> abort on a
    non-finite state -> streaming metrics of sample k.

The command at t_k reaches the muscle at the first pulse at or after t_k (when there is
a stimulation), then ``delay`` samples later through the delay line, and is held over
[t_k, t_k+1). Everything per subject is a row of a C-contiguous ``(rows, B)`` array, so
the innermost loops run over contiguous subjects and LLVM vectorises them.

The component laws are globals of this source, bound when a combination is compiled
(:mod:`nmes.engine.build`):

    plant_rhs(t, x0, x1, x2, x3, u0, u1, w, d0, d1, d2, d3, p) -> (x0', x1', x2', x3')
        one subject; states past the plant's own are 0; d* the state at t - tau;
        p the subject's packed parameters (a tuple, see ``param_tuple``).
    sense_law(b0, n, dt, X, DDQ, noise, has_noise, SP, SS, Y, nq)
    ctrl_law(b0, n, t, dt, Y, ref, G, S, U, scr)

Metric definitions (the dissertation's, ch. 3 Tables 3-2...3-7) are :func:`accumulate`
and :func:`nmes.engine.build.finalize`; a trial's traces are measured by the same two
(:func:`accumulate_trace`, called by :func:`nmes.analysis.metrics.compute_metrics`).
"""

from __future__ import annotations

import numpy as np

from nmes.units import DEG_PER_RAD

# Abort codes (status).
OK, ABORT_COMMAND, ABORT_STATE, ABORT_LIMIT = 0, 1, 2, 3
REASONS = {ABORT_COMMAND: "controller output not finite", ABORT_STATE: "plant state not finite",
           ABORT_LIMIT: "input limit reached"}
# Input limit modes.
LIMIT_NONE, LIMIT_ABORT, LIMIT_SATURATE = 0, 1, 2
# Rows of the per-joint metric accumulator (joint j uses rows j * N_ACC + A_*).
(A_N, A_E2, A_N_SS, A_E2_SS, A_MAXE_SS, A_U2, A_MAXU_SS, A_MAXABS_U, A_UA2, A_N_EXT,
 A_E2_EXT, A_N_FLX, A_E2_FLX) = range(13)  # fmt: skip
N_ACC = 13
MAX_ROWS = (A_MAXE_SS, A_MAXU_SS, A_MAXABS_U)  # start at -inf
BLOCK = 64  # subjects per block: a block's state and scratch stay in the L1/L2 caches
NMAX = BLOCK  # most subjects a block handles (1 in the single-subject build)
# The plant's joints, inputs and states: constants of each build (bound with the plant's
# law), so that the loops over them unroll and a block's loops over its subjects around
# them are innermost, where LLVM vectorises them.
NQ = NU = NX = 1
UNIT = 16  # blocks hold whole units of subjects: 4 AVX2 vectors, LLVM's unrolled step


# rk4_subject is bound per build
__inline__ = ("accumulate", "_state_at", "_to_trace", "_known_start")


def prange(n):  # numba.prange in the parallel build
    return range(n)


def param_tuple(P, b):  # replaced by a generated, unrolled version when compiled
    return tuple(P[:, b])


def lone_params(P, b):
    """The single-subject build's ``param_tuple``: there P is the subject's tuple already
    (loop-invariant scalars, see :class:`nmes.engine.build.Session`)."""
    return P


def make_param_tuple(n: int):
    """``param_tuple`` unrolled for ``n`` rows (numba cannot build a tuple in a loop)."""
    src = "def param_tuple(P, b):\n    return (" + ", ".join(
        f"P[{i}, b]" for i in range(n)) + ",)\n"
    ns: dict = {}
    exec(src, ns)
    return ns["param_tuple"]


def plant_rhs(t, x0, x1, x2, x3, u0, u1, w, d0, d1, d2, d3, p):  # bound per build
    raise NotImplementedError


def sense_law(b0, n, dt, X, DDQ, noise, has_noise, SP, SS, Y, nq):  # bound per build
    raise NotImplementedError


def ctrl_law(b0, n, t, dt, Y, ref, G, S, U, scr):  # bound per build
    raise NotImplementedError


def accumulate(acc, r0, b, al, e, u, ua, ss, ext, flx):
    """Add sample (e deg, u command, ua applied) of subject b to rows r0 + A_* of acc."""
    a = 1.0 if al else 0.0
    e2 = e * e if al else 0.0
    acc[r0 + A_N, b] += a
    acc[r0 + A_E2, b] += e2
    acc[r0 + A_U2, b] += u * u if al else 0.0
    acc[r0 + A_UA2, b] += ua * ua if al else 0.0
    au = u if u >= 0.0 else -u
    m = acc[r0 + A_MAXABS_U, b]
    acc[r0 + A_MAXABS_U, b] = au if (al and au > m) else m
    if ss:
        ae = e if e >= 0.0 else -e
        acc[r0 + A_N_SS, b] += a
        acc[r0 + A_E2_SS, b] += e2
        m = acc[r0 + A_MAXE_SS, b]
        acc[r0 + A_MAXE_SS, b] = ae if (al and ae > m) else m
        m = acc[r0 + A_MAXU_SS, b]
        acc[r0 + A_MAXU_SS, b] = u if (al and u > m) else m
        if ext:
            acc[r0 + A_N_EXT, b] += a
            acc[r0 + A_E2_EXT, b] += e2
        if flx:
            acc[r0 + A_N_FLX, b] += a
            acc[r0 + A_E2_FLX, b] += e2


def accumulate_trace(acc, alive, e, u, ua, ss, ext, flx):
    """:func:`accumulate` over one subject's traces (into row 0 of ``acc``): the metrics
    of a trial from its samples (:func:`nmes.analysis.metrics.compute_metrics`).
    ``alive`` flags the samples that count, as the tick's does (a flag read per sample,
    not a constant: the compiled sums then round as the tick's do)."""
    for k in range(e.shape[0]):
        accumulate(acc, 0, 0, alive[k], e[k], u[k], ua[k], ss[k], ext[k], flx[k])
    return 0


def _to_trace(tr, k, r, b, A, rows):
    """Rows 0 .. rows-1 of ``A`` for subject b into trace sample k from row r; returns the
    next free row."""
    for c in range(rows):
        tr[k, r + c, b] = A[c, b]
    return r + rows


def _state_at(hist, H, g, T, c, b, x0c):
    """State row c of subject b at integration grid index g - T (x0 before t = 0)."""
    j = g - T
    return x0c if j < 0 else hist[j % H, c, b]


def rk4_subject(s0, h, q, v, xa, ph, ua, ub, w, pb, delayed, da, dm, de, known, fa):
    """One classical RK4 step of the plant law for one subject, input and disturbance
    held. ``delayed``: the law sees the state at t - tau given at the step's start (da),
    midpoint (dm) and end (de); otherwise x_delayed is each stage's own state.
    ``known``: ``fa`` is the law at the step's start already (the same arguments)."""
    hh = 0.5 * h
    s1 = s0 + hh
    k = da if delayed else (q, v, xa, ph)
    a = fa if known else plant_rhs(s0, q, v, xa, ph, ua, ub, w, k[0], k[1], k[2], k[3], pb)
    q1, v1, x1, p1 = q + hh * a[0], v + hh * a[1], xa + hh * a[2], ph + hh * a[3]
    k = dm if delayed else (q1, v1, x1, p1)
    c = plant_rhs(s1, q1, v1, x1, p1, ua, ub, w, k[0], k[1], k[2], k[3], pb)
    q2, v2, x2, p2 = q + hh * c[0], v + hh * c[1], xa + hh * c[2], ph + hh * c[3]
    k = dm if delayed else (q2, v2, x2, p2)
    d = plant_rhs(s1, q2, v2, x2, p2, ua, ub, w, k[0], k[1], k[2], k[3], pb)
    q3, v3, x3, p3 = q + h * d[0], v + h * d[1], xa + h * d[2], ph + h * d[3]
    k = de if delayed else (q3, v3, x3, p3)
    e = plant_rhs(s0 + h, q3, v3, x3, p3, ua, ub, w, k[0], k[1], k[2], k[3], pb)
    h6 = h / 6.0
    return (q + h6 * (a[0] + 2.0 * (c[0] + d[0]) + e[0]),
            v + h6 * (a[1] + 2.0 * (c[1] + d[1]) + e[1]),
            xa + h6 * (a[2] + 2.0 * (c[2] + d[2]) + e[2]),
            ph + h6 * (a[3] + 2.0 * (c[3] + d[3]) + e[3]))


def rk4_one(t, h, n, x, ua, ub, w, p):
    """``n`` RK4 steps of one subject (state ``x`` (4,), packed parameters ``p``), input
    and disturbance held: the integrator of :func:`rk4_subject` for a caller that owns
    time, such as the emulated subject of the hardware loop."""
    z = (0.0, 0.0, 0.0, 0.0)
    y = (x[0], x[1], x[2], x[3])
    for j in range(n):
        y = rk4_subject(t + j * h, h, y[0], y[1], y[2], y[3], ua, ub, w, p, False, z, z, z,
                        False, z)
    return y


def _known_start(pre, jj, ua, ub):
    """Whether the law at the step's start is ``pre``'s (the law the tick evaluated for
    q'': the first substep, and the input it was evaluated with)."""
    return pre[0] and jj == 0 and ua == pre[5] and ub == pre[6]


def rk4_plain(b0, n, t, h, nsub, g0, T_hist, X, P, UA, m, WK, hist, X0, pre):
    """RK4 over the substeps for subjects [b0, b0 + n), input and disturbance held.

    Per substep one loop over the block's subjects runs the four stages in scalars (the
    stage states never touch memory) and writes the new state once; indices are unsigned
    and the state rows are 1-D views, so the loop's addresses are affine in the subject
    and LLVM vectorises it. No state delay: x_delayed is the stage state itself.
    ``pre`` (single-subject build): the law at the tick's start, see :func:`_tick_block`.
    """
    X0r = X[0]
    X1r = X[1]
    X2r = X[2]
    X3r = X[3]
    U0 = UA[0]
    U1 = UA[m - 1]
    z = (0.0, 0.0, 0.0, 0.0)
    fa = (pre[1], pre[2], pre[3], pre[4])
    for jj in range(nsub):
        s0 = t + jj * h
        for ii in range(n):
            b = np.uint64(b0 + ii)
            x = rk4_subject(s0, h, X0r[b], X1r[b], X2r[b], X3r[b], U0[b], U1[b], WK[b],
                            param_tuple(P, b), False, z, z, z,
                            _known_start(pre, jj, U0[b], U1[b]), fa)
            X0r[b] = x[0]
            X1r[b] = x[1]
            X2r[b] = x[2]
            X3r[b] = x[3]


def rk4_delayed(b0, n, t, h, nsub, g0, T_hist, X, P, UA, m, WK, hist, X0, pre):
    """:func:`rk4_plain` for a plant with the state delay tau = T_hist h (ch. 6).

    x(s - tau) comes from the history ring on the integration grid (the initial state
    before t = 0); the midpoint stages use the mean of the two grid states around it
    (linear interpolation). The new states are appended to the ring.
    """
    H = hist.shape[0]
    fa = (pre[1], pre[2], pre[3], pre[4])
    for jj in range(nsub):
        s0 = t + jj * h
        g = g0 + jj
        for ii in range(n):
            b = b0 + ii
            da = (_state_at(hist, H, g, T_hist, 0, b, X0[0, b]),
                  _state_at(hist, H, g, T_hist, 1, b, X0[1, b]),
                  _state_at(hist, H, g, T_hist, 2, b, X0[2, b]),
                  _state_at(hist, H, g, T_hist, 3, b, X0[3, b]))
            de = (_state_at(hist, H, g + 1, T_hist, 0, b, X0[0, b]),
                  _state_at(hist, H, g + 1, T_hist, 1, b, X0[1, b]),
                  _state_at(hist, H, g + 1, T_hist, 2, b, X0[2, b]),
                  _state_at(hist, H, g + 1, T_hist, 3, b, X0[3, b]))
            if g - T_hist < 0:  # the midpoint lies before t = 0 as well
                dm = da
            else:
                dm = (0.5 * da[0] + 0.5 * de[0], 0.5 * da[1] + 0.5 * de[1],
                      0.5 * da[2] + 0.5 * de[2], 0.5 * da[3] + 0.5 * de[3])
            x = rk4_subject(s0, h, X[0, b], X[1, b], X[2, b], X[3, b], UA[0, b],
                            UA[m - 1, b], WK[b], param_tuple(P, b), True, da, dm, de,
                            _known_start(pre, jj, UA[0, b], UA[m - 1, b]), fa)
            for c in range(4):
                X[c, b] = x[c]
        for ii in range(n):
            b = b0 + ii
            for c in range(4):
                hist[(g + 1) % H, c, b] = X[c, b]


def rk4_block(b0, n, t, h, nsub, g0, T_hist, X, P, UA, m, WK, hist, X0, pre):  # per build
    raise NotImplementedError


def _tick_block(k, b0, n, t, cfg, arr, tick):
    """One control tick for subjects [b0, b0 + n); see the module docstring.

    Arguments are grouped (numba inlines calls of at most 30 arguments): ``cfg`` the
    scalar settings, ``arr`` the per-subject arrays then the time-indexed inputs,
    ``tick`` this tick's row ``r`` of those (``nrow`` of the noise) and its scalars.
    """
    n = min(n, NMAX)  # NMAX = 1 in the single-subject build: LLVM keeps loops scalar
    (dt, h, nsub, has_stim, lower, upper, limit_mode, T_hist, needs_acc, has_noise,
     sense_only, g0) = cfg
    nq, m, nx = NQ, NU, NX
    (X, P, G, S, SS, SP, Y, UC, UH, UA, DDQ, WK, dbuf, dsamp, limit, dist_a, dist_w, dist_p,
     acc, end, alive, status, hist, X0, E, scr, tr_out, refs, pulses, ss_mask, ext_mask,
     flx_mask, noises) = arr
    r, nrow, widx, tr_on, tr_m = tick
    # This tick's rows, taken here: this function is compiled without reference counting
    # (jit.plain), so the views cost no atomic increments (made in run_ticks, or arrays
    # put in a tuple there, each took an NRT incref and decref per tick, a locked
    # instruction each).
    ref = refs[r]
    pulse = pulses[r]
    ss = ss_mask[r]
    ext = ext_mask[r]
    flx = flx_mask[r]
    noise = noises[nrow]
    L = dbuf.shape[0]
    H = hist.shape[0]
    # In the loops over a block's subjects the subject index is unsigned (numba then adds
    # no negative-index select to the address) and rows are 1-D views where a loop writes
    # a row it also reads another of: the addresses are affine in the subject, and LLVM
    # vectorises a batch's loops ("cannot identify array bounds" and "unsafe dependent
    # memory operations" otherwise).
    # ---- disturbance torque tau_d(t_k), held over the sample
    # Without a disturbance the row keeps the zeros it starts with: rewriting them became a
    # call of memset every tick.
    if dist_a.shape[0] > 0:
        for i in range(n):
            WK[np.uint64(b0 + i)] = 0.0
        for c in range(dist_a.shape[0]):
            for i in range(n):
                b = np.uint64(b0 + i)
                WK[b] += dist_a[c, b] * np.sin(dist_w[c, b] * t + dist_p[c, b])
    # ---- true acceleration, for controllers that need q'' (ch. 4). A lone subject keeps
    # the whole law evaluated here: the RK4 step's first stage has the same arguments
    # when the applied input has not changed since (it changes at the stimulation's
    # pulses only), and then takes it instead of evaluating the law again.
    # (k < 0 is False: a literal False, or a global, is typed Literal[bool](False) first,
    # and the RK4 block was compiled twice, once for each type of pre, about 0.5 s of
    # every kernel's first compile)
    pre = (k < 0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    if needs_acc:
        for i in range(n):
            b = np.uint64(b0 + i)
            pb = param_tuple(P, b)
            dl = (_state_at(hist, H, g0, T_hist, 0, b, X0[0, b]),
                  _state_at(hist, H, g0, T_hist, 1, b, X0[1, b]),
                  _state_at(hist, H, g0, T_hist, 2, b, X0[2, b]),
                  _state_at(hist, H, g0, T_hist, 3, b, X0[3, b])) if T_hist > 0 else (
                X[0, b], X[1, b], X[2, b], X[3, b])
            f = plant_rhs(t, X[0, b], X[1, b], X[2, b], X[3, b], UA[0, b], UA[m - 1, b], WK[b],
                          dl[0], dl[1], dl[2], dl[3], pb)
            for j in range(nq):
                DDQ[j, b] = f[nq + j]
            if NMAX == 1:
                pre = (True, f[0], f[1], f[2], f[3], UA[0, b], UA[m - 1, b])
    # ---- sense (tick 0 is sensed by a sense-only call before the controller's init)
    if k > 0 or sense_only:
        sense_law(b0, n, dt, X, DDQ, noise, has_noise, SP, SS, Y, nq)
    if sense_only:
        return
    # ---- controller
    ctrl_law(b0, n, t, dt, Y, ref, G, S, UC, scr)
    # ---- abort on a non-finite command, input limit, hold + clamp, delay line (its read, a
    # gather by each subject's delay, in a loop of its own after the row it reads is written)
    for i in range(n):
        b = np.uint64(b0 + i)
        al = alive[b]
        fin = True
        over = False
        for c in range(m):
            u = UC[c, b]
            fin = fin and (u - u == 0.0)
            au = u if u >= 0.0 else -u
            over = over or (au >= limit[c])
        bad = al and not fin
        al = al and not bad
        status[b] = ABORT_COMMAND if bad else status[b]
        end[b] = k if bad else end[b]
        stop = al and over and limit_mode == LIMIT_ABORT
        al = al and not stop
        status[b] = ABORT_LIMIT if stop else status[b]
        end[b] = k if stop else end[b]
        alive[b] = al
    for c in range(m):
        uc = UC[c]
        uh = UH[c]
        dw = dbuf[widx, c]
        lim = limit[c]
        for i in range(n):
            b = np.uint64(b0 + i)
            al = alive[b]
            u = uc[b]
            if limit_mode != LIMIT_NONE:
                u = -lim if u < -lim else (lim if u > lim else u)
            u = u if al else 0.0
            uc[b] = u
            if has_stim:
                hv = u if u == u else 0.0
                hv = lower if hv < lower else hv
                hv = upper if hv > upper else hv
                hv = hv if al else 0.0
            else:
                hv = u
            held = hv if pulse else uh[b]
            uh[b] = held
            dw[b] = held
        ua = UA[c]
        for i in range(n):
            b = np.uint64(b0 + i)
            j = widx - dsamp[b]
            j = j + L if j < 0 else j
            ua[b] = dbuf[np.uint64(j), c, b]
    # ---- errors of sample k (deg) and the trace, before the state moves on
    for j in range(nq):
        qd = ref[j]
        for i in range(n):
            E[j, i] = (qd - X[j, np.uint64(b0 + i)]) * DEG_PER_RAD
    if tr_on:
        for i in range(n):
            b = np.uint64(b0 + i)
            r = _to_trace(tr_out, tr_m, 0, b, X, nx)
            r = _to_trace(tr_out, tr_m, r, b, Y, nq)
            r = _to_trace(tr_out, tr_m, r, b, UC, m)
            _to_trace(tr_out, tr_m, r, b, UA, m)
    # ---- RK4 over the substeps, input and disturbance held (the state at t - tau from
    # the history on the integration grid for a state-delayed plant)
    rk4_block(b0, n, t, h, nsub, g0, T_hist, X, P, UA, m, WK, hist, X0, pre)
    # ---- blown-up states, then the metrics of sample k
    for i in range(n):
        b = np.uint64(b0 + i)
        fin = True
        for c in range(nx):
            fin = fin and (X[c, b] - X[c, b] == 0.0)
        al = alive[b]
        bad = al and not fin
        alive[b] = al and not bad
        status[b] = ABORT_STATE if bad else status[b]
        end[b] = k if bad else end[b]
    for j in range(nq):
        c = j if j < m else m - 1
        ext_j = ext[j]
        flx_j = flx[j]
        for i in range(n):
            b = np.uint64(b0 + i)
            accumulate(acc, j * N_ACC, b, alive[b], E[j, i], UC[c, b], UA[c, b], ss, ext_j,
                       flx_j)
    for c in range(4):
        for i in range(n):
            b = np.uint64(b0 + i)
            v = X[c, b]
            X[c, b] = v if v - v == 0.0 else 0.0


def run_ticks(k0, k1, t0_index, cfg, arr, refs, pulses, ss_mask, ext_mask, flx_mask, noise,
              widx0, tr_every, scr_rows):
    """Advance all subjects over the ticks [k0, k1) (or sense tick k0 only).

    Time-indexed inputs (refs (n, n_ref), pulses, ss_mask (n,), ext/flx masks (n, nq),
    noise (n, nq, B)) start at tick ``t0_index``; every ``tr_every``-th tick (k0 a
    multiple of it) is traced into ``tr_out[(k - k0) // tr_every]``. ``widx0`` is the
    delay ring's position at k0; the caller advances it by k1 - k0.
    """
    X = arr[0]
    B = X.shape[1]
    nsub = cfg[2]
    sense_only = cfg[10]
    L = arr[12].shape[0]
    # Blocks of at most BLOCK subjects, as many as a multiple of the threads (cfg[11]),
    # of whole UNITs spread evenly: the prange hands each thread an equal run of blocks,
    # so the threads' shares differ by at most a unit. (Full blocks and a short last one
    # split 544 columns 320 / 224 on 2 threads; blocks of whole quads only, not units,
    # left LLVM's remainder loops running: 2,000 subjects 66.7 -> 71.4 ns per leg-tick.)
    # With the padding of nmes.engine.build.padded_batch, measured on 2 cores, knee +
    # RISE, alternating: 1,024 legs 80.2-82.4 -> 73.6-74.0 ns, 2,048 81.5-82.2 ->
    # 71.0-73.2 ns, 1,000 and 2,000 unchanged within the noise.
    nthr = cfg[11]
    nblocks = (B + BLOCK - 1) // BLOCK
    nblocks = ((nblocks + nthr - 1) // nthr) * nthr
    nunit = (B + UNIT - 1) // UNIT
    nblocks = min(nblocks, nunit)
    E0 = arr[24]
    for blk in prange(nblocks):
        b0 = UNIT * ((blk * nunit) // nblocks)
        n = min(UNIT * (((blk + 1) * nunit) // nblocks), B) - b0
        # per-block scratch (the errors of the tick and the controller's scratch)
        E = np.empty((E0.shape[0], BLOCK))
        scr = np.empty((scr_rows, NMAX))  # one column in the single-subject build
        a = arr[:24] + (E, scr, arr[26], refs, pulses, ss_mask, ext_mask, flx_mask, noise)
        widx = widx0
        kend = k0 + 1 if sense_only else k1
        # traced ticks counted, not found by a modulo (an integer division every tick)
        tr_c = 0  # ticks since the last traced one
        tr_m = -1  # the trace row of the last traced tick
        for k in range(k0, kend):
            r = k - t0_index
            tr_on = tr_every > 0 and tr_c == 0 and not sense_only
            tr_m = tr_m + 1 if tr_on else tr_m
            tr_c = tr_c + 1
            tr_c = 0 if tr_c == tr_every else tr_c
            nrow = r if noise.shape[0] > 1 else 0
            c = cfg[:11] + (k * nsub,)
            tick = (r, nrow, widx, tr_on, tr_m)
            _tick_block(k, b0, n, k * cfg[0], c, a, tick)
            widx = widx + 1
            widx = 0 if widx == L else widx
    return 0
