"""Knee joint on a leg-extension machine (ch. 2, eqs (2-1)...(2-8)).

Sign convention. Read literally, (2-1) gives J q'' = tau - M_e - M_g - M_v - tau_d, and
with M_g = -m g l sin q (2-2) gravity would push the shank *away* from hanging and the
B3 term of (2-4) would inject energy. The moment definitions (2-2)...(2-4) are the
moments acting on the shank, so the physical form is simulated:

    J q'' = tau + M_e(q) + M_g(q) + M_v(q') + M_stop(q, q') + tau_d,

gravity restoring, viscosity dissipative (see docs/parameters.md). The controllers never
use the model, so the choice only flips the sign of the passive terms inside W of (3-5).
tau_d is the additive disturbance torque ``w`` supplied by the simulator.

State columns: q (rad), q' (rad/s), then x (activation, 1) when calcium dynamics are on,
then phi (fatigue, 1) when fatigue is on. The input is the stimulation variable seen by
the muscle (V for amplitude modulation) after the pulse-rate hold and the physical
electromechanical delay, both owned by the simulator.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass, field

import numpy as np

from nmes.plants import knee_kernel as kk
from nmes.plants import muscle as mus
from nmes.plants.knee_kernel import G

# Packed parameters and rest angles of the plants most recently used (the hardware
# emulator calls derivative() 4000 times a second; every simulate() starts from the
# rest angle, a 60-step bisection): bounded caches, least recent out. A plant is
# immutable, so its entry stays valid while it lives (the entry holds it: its id is
# not reused meanwhile).
_PACKED: OrderedDict = OrderedDict()
_REST: OrderedDict = OrderedDict()
_CACHE_MAX = 8


def _cached(store: OrderedDict, plant, batch: int, compute) -> np.ndarray:
    key = (id(plant), batch)
    hit = store.get(key)
    if hit is not None and hit[0] is plant:
        store.move_to_end(key)
        return hit[1]
    val = compute(batch)
    store[key] = (plant, val)
    while len(store) > _CACHE_MAX:
        store.popitem(last=False)
    return val


def _packed_cached(plant, batch: int) -> np.ndarray:
    return _cached(_PACKED, plant, batch,
                   lambda b: kk.pack(plant.params, plant.muscle, b))


@dataclass(frozen=True, slots=True, kw_only=True)
class KneeParams:
    """Shank-foot segment, leg-extension machine and passive joint moments.

    Status in brackets: seed (dissertation), code (public implementations of the cited
    models), recalled (a cited paper's value, unverified), guess (engineering choice).
    """

    m: float | np.ndarray = 4.3  # kg, shank + foot mass [code; alt. 4.37 recalled]
    l: float | np.ndarray = 0.28  # m, knee to centre of mass [code; alt. 0.238 recalled]
    I_com: float | np.ndarray = 0.05  # kg m^2, inertia about the centre of mass [code]
    load_mass: float | np.ndarray = 4.5  # kg, weight on the machine's bar (10 lb) [seed]
    load_radius: float | np.ndarray = 0.35  # m, bar distance from the knee [guess 0.30-0.40]
    # Load change of Fig. 3-6 / Table 3-6 (a further 4.5 kg added between 23 and 24 s).
    load_change_kg: float | np.ndarray = 0.0  # kg [seed when used]
    load_change_time_s: float = float("inf")  # s, start of the change
    load_change_ramp_s: float = 1.0  # s, the load is lowered on over this time [guess]
    # Elastic moment (2-3), M_e = -k1 exp(-k2 q)(q - k3) [recalled + guess mapping].
    k1: float | np.ndarray = 1.7  # N m/rad
    k2: float | np.ndarray = 2.0  # 1/rad
    k3: float | np.ndarray = 1.35  # rad
    # Viscous moment (2-4), M_v = B1 tanh(-B2 q') - B3 q'.
    B1: float | np.ndarray = 0.3  # N m [guess, 0.2-0.5]
    B2: float | np.ndarray = 20.0  # s/rad [guess, 10-50]
    B3: float | np.ndarray = 0.4  # N m s/rad [guess between 0.27 recalled and 0.6 code]
    # Mechanical stops: against hyperextension (seed, angle a guess) and the seat.
    stop_extension: float | np.ndarray = 1.48  # rad (85 deg) [guess 80-90 deg]
    stop_flexion: float | np.ndarray = -0.5  # rad [guess]
    stop_stiffness: float | np.ndarray = 800.0  # N m/rad [guess]
    stop_damping: float | np.ndarray = 5.0  # N m s/rad, only while in contact [guess]

    def inertia(self, t: float = 0.0):
        """J of (2-2): I_com + m l^2 + (load) r^2, kg m^2."""
        return self.I_com + self.m * self.l**2 + self.load(t) * self.load_radius**2

    def load(self, t: float):
        """Mass on the bar at time t (kg), including a scheduled load change."""
        if t <= self.load_change_time_s:
            return self.load_mass
        s = min((t - self.load_change_time_s) / self.load_change_ramp_s, 1.0)
        s = s * s * (3.0 - 2.0 * s)  # smoothstep keeps tau_d's derivatives bounded
        return self.load_mass + self.load_change_kg * s

    def gravity_coefficient(self, t: float = 0.0):
        """m g l + m_L g r (N m): M_g = -(this) sin q, (2-2) plus the machine's load."""
        return (self.m * self.l + self.load(t) * self.load_radius) * G


# The passive terms the engine compiles (nmes.plants.knee_kernel), with numpy.


def elastic_moment(p: KneeParams, q):
    """M_e(q) = -k1 exp(-k2 q)(q - k3), (2-3)."""
    return kk.elastic_moment(q, kk.row(knee_params=p))


def elastic_potential(p: KneeParams, q):
    """P_e with dP_e/dq = -M_e: k1 exp(-k2 q)(-(q - k3)/k2 - 1/k2^2)."""
    return p.k1 * np.exp(-p.k2 * q) * (-(q - p.k3) / p.k2 - 1.0 / p.k2**2)


def viscous_moment(p: KneeParams, dq):
    """M_v(q') = B1 tanh(-B2 q') - B3 q', (2-4)."""
    return kk.viscous_moment(dq, kk.row(knee_params=p))


def stop_moment(p: KneeParams, q, dq):
    """Stiff one-sided springs (with contact damping) at the two mechanical stops."""
    return kk.stop_moment(q, dq, kk.row(knee_params=p))


@dataclass(frozen=True, slots=True, kw_only=True)
class KneePlant:
    """The knee-joint model of ch. 2, optionally with ch. 4's activation and fatigue.

    With ``calcium=False`` the muscle is static, F = eta(q, q') V (2-7), eta built from
    (4-3), (4-4), (4-6). With ``calcium=True`` the activation x follows (4-5); with
    ``fatigue=True`` (which needs calcium) phi follows (4-7) and F = F_m eta1 eta2 phi x
    (4-2).
    """

    params: KneeParams = field(default_factory=KneeParams)
    muscle: mus.MuscleParams = field(default_factory=mus.MuscleParams)
    calcium: bool = False
    fatigue: bool = False
    input_unit: str = "V"
    n_q: int = 1
    n_u: int = 1
    state_delay_s: float = 0.0

    def __post_init__(self):
        if self.fatigue and not self.calcium:
            raise ValueError("plant.fatigue: needs plant.calcium = true (phi is driven by x)")

    @property
    def state_names(self) -> tuple[str, ...]:
        names = ["q_rad", "dq_rad_s"]
        if self.calcium:
            names.append("activation")
        if self.fatigue:
            names.append("fatigue")
        return tuple(names)

    def passive_moment(self, t: float, q, dq):
        """M_e + M_g + M_v + M_stop (N m), the passive terms of (2-1)."""
        p = self.params
        return (
            elastic_moment(p, q)
            - p.gravity_coefficient(t) * np.sin(q)
            + viscous_moment(p, dq)
            + stop_moment(p, q, dq)
        )

    def muscle_torque(self, x: np.ndarray, u: np.ndarray):
        """Active knee torque tau = zeta F_T, (2-5)...(2-7) or (4-1), (4-2) (N m)."""
        q, dq = x[:, 0], x[:, 1]
        full = mus.torque_per_unit_activation(self.muscle, q, dq)
        if not self.calcium:
            return full * mus.recruitment(self.muscle, u[:, 0])
        act = x[:, 2]
        if self.fatigue:
            act = act * x[:, 3]
        return full * act

    def packed(self, batch: int) -> np.ndarray:
        """Parameters packed for :mod:`nmes.plants.knee_kernel`, ``(N_PARAMS, B)``: a copy
        of this plant's cached packing (packing takes about 0.25 ms, every simulate())."""
        return _packed_cached(self, batch).copy()

    @property
    def engine_rhs(self):
        """The right-hand side law the engine compiles (:mod:`nmes.plants.knee_kernel`)."""
        if self.fatigue:
            return kk.rhs_fatigue
        return kk.rhs_calcium if self.calcium else kk.rhs_static

    def derivative(self, t, x, u, w, x_delayed):
        """State derivative of the physical form of (2-1), plus (4-5), (4-7) if enabled:
        :attr:`engine_rhs` evaluated over the batch with numpy (the same source)."""
        B, nx = x.shape
        z = np.zeros(B)
        cols = [x[:, c] if c < nx else z for c in range(4)]
        f = self.engine_rhs(t, *cols, u[:, 0], u[:, 0], w[:, 0], *cols, _packed_cached(self, B))
        return np.stack([np.broadcast_to(f[c], (B,)) for c in range(nx)], axis=1)

    def rest_angle(self, batch: int = 1) -> np.ndarray:
        """Angle (rad, shape (B,)) where the unforced leg rests: M_e + M_g = 0.

        Found by bisection on [stop_flexion, stop_extension]; M_e + M_g decreases
        through zero there for every physically meaningful parameter set.
        """
        return _cached(_REST, self, batch, self._rest_angle).copy()

    def _rest_angle(self, batch: int) -> np.ndarray:
        p = self.params
        lo = np.full(batch, -0.5) + 0.0 * np.asarray(p.m)
        hi = np.full(batch, 1.4) + 0.0 * np.asarray(p.m)
        row, gc = kk.row(knee_params=p), p.gravity_coefficient(0.0)  # packed once
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            f = kk.elastic_moment(mid, row) - gc * np.sin(mid)
            lo = np.where(f > 0, mid, lo)
            hi = np.where(f > 0, hi, mid)
        return 0.5 * (lo + hi)

    def initial_state(self, batch: int) -> np.ndarray:
        """The leg at rest: q at the rest angle, q' = 0, x = 0, phi = 1 (unfatigued)."""
        x = np.zeros((batch, len(self.state_names)))
        x[:, 0] = self.rest_angle(batch)
        if self.fatigue:
            x[:, 3] = 1.0
        return x

    def mechanical_energy(self, x: np.ndarray, t: float = 0.0) -> np.ndarray:
        """Kinetic + gravitational + elastic + stop potential energy (J), shape (B,).

        Conserved when B1 = B3 = 0, stop_damping = 0 and there is no input.
        """
        p = self.params
        q, dq = x[:, 0], x[:, 1]
        over = np.maximum(q - p.stop_extension, 0.0) + np.minimum(q - p.stop_flexion, 0.0)
        return (
            0.5 * p.inertia(t) * dq**2
            + p.gravity_coefficient(t) * (1.0 - np.cos(q))
            + elastic_potential(p, q)
            + 0.5 * p.stop_stiffness * over**2
        )
