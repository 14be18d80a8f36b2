"""The plant interface used by the sampled-data simulator.

A plant holds only parameters (frozen dataclasses whose fields may be floats or
``(B,)`` arrays, so one object can describe a whole cohort) and exposes a pure,
batched derivative. States are ``(B, n_x)``; the first ``n_q`` columns are the joint
angles and the next ``n_q`` the joint velocities.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class Plant(Protocol):
    """Continuous-time plant driven by a (delayed, held) input.

    Attributes:
        n_q: number of joints; state columns [0, n_q) are angles (rad), [n_q, 2 n_q)
            velocities (rad/s), the rest internal states (activation, fatigue, ...).
        n_u: number of inputs.
        state_names: one name (with unit) per state column.
        input_unit: unit of the input ("V", "us", "N m").
        state_delay_s: constant state delay used by ``derivative`` (0 for none); the
            simulator holds the initial state as the state before t = 0.
        engine_rhs: the plant law ``f(t, x0..x3, u0, u1, w, d0..d3, p) -> (x0'..x3')``
            over scalars (or arrays, elementwise) and the packed parameter rows ``p`` of
            :meth:`packed`; ``d0..d3`` is the state at t - state_delay_s. The engine
            compiles it into its tick (docs/extending.md).

    The simulator owns time: a plant never integrates itself. Optional capabilities are
    declared by :class:`RestingPlant` and :class:`RigidBodyPlant`.
    """

    n_q: int
    n_u: int
    state_names: tuple[str, ...]
    input_unit: str
    state_delay_s: float
    engine_rhs: object

    def packed(self, batch: int) -> np.ndarray:
        """The parameters as rows ``(n_params, B)`` for :attr:`engine_rhs`."""
        ...

    def initial_state(self, batch: int) -> np.ndarray:
        """A ``(B, n_x)`` initial state (the plant at rest unless configured otherwise)."""
        ...

    def derivative(
        self, t: float, x: np.ndarray, u: np.ndarray, w: np.ndarray, x_delayed: np.ndarray
    ) -> np.ndarray:
        """State derivative ``(B, n_x)``.

        u: applied input ``(B, n_u)`` (after stimulation hold and physical delay).
        w: additive disturbance torque ``(B, n_q)`` (tau_d of (2-1), N m).
        x_delayed: the state at ``t - state_delay_s`` (equal to ``x`` when there is none).
        """
        ...


@runtime_checkable
class RestingPlant(Protocol):
    """A plant with a passive rest posture (the knee): references may start there."""

    def rest_angle(self, batch: int = 1) -> np.ndarray:
        """The angle (rad, ``(B,)``) where the unforced limb rests."""
        ...


@runtime_checkable
class RigidBodyPlant(Protocol):
    """A plant with a configuration-dependent inertia M(q) (the robot of (5-1)): a
    delay compensator may take its M^-1 as the known model."""

    def inertia(self, q: np.ndarray) -> np.ndarray:
        """M(q), ``(B, n_q, n_q)``."""
        ...

    def inverse_inertia(self, q: np.ndarray) -> np.ndarray:
        """M(q)^-1, ``(B, n_q, n_q)``."""
        ...


def check_plant(plant: Plant, *, batch: int = 3) -> bool:
    """Conformance check: shapes, finiteness, purity, batch independence."""
    x = plant.initial_state(batch)
    assert x.ndim == 2 and x.shape[0] == batch, f"initial_state shape {x.shape}"
    assert len(plant.state_names) == x.shape[1], "state_names must name every state column"
    assert x.shape[1] >= 2 * plant.n_q
    rng = np.random.default_rng(1)
    u = np.abs(rng.normal(20.0, 5.0, (batch, plant.n_u)))
    w = rng.normal(0.0, 0.1, (batch, plant.n_q))
    x_copy, u_copy = x.copy(), u.copy()
    dx = plant.derivative(0.1, x, u, w, x)
    assert dx.shape == x.shape, f"derivative shape {dx.shape} != {x.shape}"
    assert np.all(np.isfinite(dx)), "derivative not finite at the initial state"
    assert np.array_equal(x, x_copy) and np.array_equal(u, u_copy), "derivative mutated inputs"
    assert np.array_equal(dx, plant.derivative(0.1, x, u, w, x)), "derivative is not pure"
    assert np.allclose(dx[:, : plant.n_q], x[:, plant.n_q : 2 * plant.n_q]), (
        "the first n_q derivatives must be the velocities"
    )
    return True
