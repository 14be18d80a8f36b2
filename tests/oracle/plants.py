"""Per-equation plant derivatives, independent of the engine's plant laws."""

from __future__ import annotations

import numpy as np

from oracle import knee_terms as mus
from oracle.knee_terms import elastic_moment, stop_moment, viscous_moment


class KneeOracle:
    """(2-1)...(2-8), (4-1)...(4-7) from the per-equation functions of oracle.knee_terms."""

    def __init__(self, plant):
        self.plant = plant
        for k in ("n_q", "n_u", "state_names", "input_unit", "state_delay_s"):
            setattr(self, k, getattr(plant, k))

    def initial_state(self, batch):
        return self.plant.initial_state(batch)

    def derivative(self, t, x, u, w, x_delayed):
        pl = self.plant
        p, mp = pl.params, pl.muscle
        q, dq = x[:, 0], x[:, 1]
        full = mus.torque_per_unit_activation(mp, q, dq)
        out = np.empty_like(x)
        out[:, 0] = dq
        if pl.calcium:
            act = x[:, 2] * (x[:, 3] if pl.fatigue else 1.0)
            out[:, 2] = mus.activation_rate(mp, x[:, 2], u[:, 0])
            if pl.fatigue:
                out[:, 3] = mus.fatigue_rate(mp, x[:, 3], x[:, 2])
        else:
            act = mus.recruitment(mp, u[:, 0])
        passive = (elastic_moment(p, q) - p.gravity_coefficient(t) * np.sin(q)
                   + viscous_moment(p, dq) + stop_moment(p, q, dq))
        out[:, 1] = (full * act + passive + w[:, 0]) / p.inertia(t)
        return out


def two_link_inertia(params, q):
    B = q.shape[0]

    def col(a):
        return np.broadcast_to(np.asarray(a, dtype=float), (B,))

    c2 = np.cos(q[:, 1])
    M = np.empty((B, 2, 2))
    M[:, 0, 0] = col(params.p1) + 2 * col(params.p3) * c2
    M[:, 0, 1] = M[:, 1, 0] = col(params.p2) + col(params.p3) * c2
    M[:, 1, 1] = col(params.p2)
    return M


class TwoLinkOracle:
    """(5-1): q'' = M^-1 (u + w - V_m q' - F), with LAPACK's solve."""

    def __init__(self, plant):
        self.plant = plant
        for k in ("n_q", "n_u", "state_names", "input_unit", "state_delay_s"):
            setattr(self, k, getattr(plant, k))

    def initial_state(self, batch):
        return self.plant.initial_state(batch)

    def derivative(self, t, x, u, w, x_delayed):
        p = self.plant.params
        B = x.shape[0]
        q, dq = x[:, :2], x[:, 2:4]
        s2 = np.broadcast_to(np.asarray(p.p3, float), (B,)) * np.sin(q[:, 1])
        cor = np.stack([-s2 * dq[:, 1] * dq[:, 0] - s2 * (dq[:, 0] + dq[:, 1]) * dq[:, 1],
                        s2 * dq[:, 0] ** 2], axis=1)
        fd = np.stack([np.broadcast_to(np.asarray(p.fd1, float), (B,)),
                       np.broadcast_to(np.asarray(p.fd2, float), (B,))], axis=1)
        fs = np.stack([np.broadcast_to(np.asarray(p.fs1, float), (B,)),
                       np.broadcast_to(np.asarray(p.fs2, float), (B,))], axis=1)
        rhs = u + w - cor - (fd * dq + fs * np.tanh(dq))
        out = np.empty_like(x)
        out[:, :2] = dq
        out[:, 2:] = np.linalg.solve(two_link_inertia(p, q), rhs[:, :, None])[:, :, 0]
        return out


class DelayedOracle:
    """(6-1) from the dynamics object's own functions f, delta1, g, delta2, d."""

    def __init__(self, plant):
        self.plant = plant
        for k in ("n_q", "n_u", "state_names", "input_unit", "state_delay_s"):
            setattr(self, k, getattr(plant, k))

    def initial_state(self, batch):
        return self.plant.initial_state(batch)

    def history(self, t, batch=1):
        """The state before t = 0: the initial state, held (as the engine holds it)."""
        return self.plant.initial_state(batch)

    def derivative(self, t, x, u, w, x_delayed):
        dyn = self.plant.dynamics
        m = dyn.m
        xd = np.broadcast_to(x_delayed, x.shape)
        top = dyn.f(x) + dyn.delta1(x) + dyn.g(x, xd) + dyn.delta2(xd) + dyn.d(t) + dyn.b * u + w
        return np.concatenate([x[:, m:], top], axis=1)
