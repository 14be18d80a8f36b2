"""A simplified plant for the sit-to-stand trial of Fig. 3-13 (a study-only model).

The knee extension angle theta runs from 0 (seated, knee flexed 90 deg) to pi/2
(standing). The stimulated quadriceps act through the ch. 4 muscle model with the
shank-angle mapping q = theta (flexion angle pi/2 - theta); the body-weight share they
carry gives a moment -M_load cos(theta), largest when seated and vanishing upright; the
seat holds theta >= 0; past the straight knee (theta = pi/2) the posterior capsule and
ligaments resist hyperextension with a stiff passive moment, and a hard stop limits it
(the LEM of ch. 3.4.4.1 has "a mechanical stop ... to prevent hyperextension"; standing,
the joint's own tissue does it). It is *not* a model of rising from a
chair (no hip, trunk or ankle, no foot-floor contact, no arm support): it only gives the
controller a load that falls as the knee extends, as in Fig. 3-13.

Parameters are guesses: the effective inertia of the rising body about the knee, and the
load share, calibrated so that the RMS voltage is near the 26.9 V of Fig. 3-13 for
the default muscle (the rest of the body weight taken by the arms and the other leg).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from nmes.plants import knee_kernel as kk
from nmes.plants import muscle as mus
from nmes.plants.knee import KneeParams
from nmes.plants.knee_kernel import muscle_torque, recruitment

__inline__ = ("muscle_torque", "recruitment")
# Packed rows: the knee kernel's (its muscle rows are read), then these.
FIELDS = ("J", "load_moment_nm", "B", "hyperextension_angle", "hyperextension_stiffness",
          "hyperextension_damping", "stop_extension", "stop_stiffness", "stop_damping")
(R_J, R_LOAD, R_B, R_HX, R_HXK, R_HXB, R_STOP, R_STOPK, R_STOPB) = range(
    kk.N_PARAMS, kk.N_PARAMS + len(FIELDS))


def rhs_sit_to_stand(t, q, dq, x2, x3, u, u1, w, d0, d1, d2, d3, p):
    """(q', q''): the muscle of ch. 4 (static recruitment (4-6)) against the body-weight
    moment, viscosity, the hyperextension moment and the stops (see the module text)."""
    tau = muscle_torque(q, dq, recruitment(u, p), p)
    load = -p[R_LOAD] * np.cos(np.minimum(np.maximum(q, 0.0), 0.5 * np.pi))
    pen = np.minimum(q, 0.0) + np.maximum(q - p[R_STOP], 0.0)
    stop = -p[R_STOPK] * pen - p[R_STOPB] * dq * (pen != 0.0)
    hx = np.maximum(q - p[R_HX], 0.0)
    hyper = -p[R_HXK] * hx - p[R_HXB] * dq * (hx > 0.0)
    ddq = (tau + load - p[R_B] * dq + stop + hyper + w) / p[R_J]
    return dq, ddq, 0.0 * x2, 0.0 * x3


@dataclass(frozen=True, slots=True, kw_only=True)
class SitToStandPlant:
    muscle: mus.MuscleParams = field(default_factory=mus.MuscleParams)
    J: float = 3.0  # kg m^2, effective inertia about the knee [guess]
    # N m, seated body-weight moment on the stimulated knee [guess, calibrated: the RMS
    # voltage of the trial is then near the 26.9 V of Fig. 3-13]
    load_moment_nm: float = 16.0
    B: float = 4.0  # N m s/rad, viscous [guess]
    # Passive moment resisting hyperextension past the straight knee: N m/rad, about
    # 1.7 N m/deg, and N m s/rad [guess].
    hyperextension_angle: float = 0.5 * np.pi  # rad (90 deg, straight knee)
    hyperextension_stiffness: float = 100.0
    hyperextension_damping: float = 5.0
    stop_extension: float = 1.65  # rad (95 deg) [guess]
    stop_stiffness: float = 2000.0  # N m/rad [guess]
    stop_damping: float = 40.0  # N m s/rad [guess]
    n_q: int = 1
    n_u: int = 1
    input_unit: str = "V"
    state_delay_s: float = 0.0
    state_names: tuple[str, ...] = ("q_rad", "dq_rad_s")

    def initial_state(self, batch: int) -> np.ndarray:
        return np.zeros((batch, 2))

    def rest_angle(self, batch: int = 1) -> np.ndarray:
        return np.zeros(batch)

    engine_rhs = staticmethod(rhs_sit_to_stand)

    def packed(self, batch: int) -> np.ndarray:
        own = np.array([[float(getattr(self, f))] * batch for f in FIELDS])
        return np.concatenate([kk.pack(KneeParams(), self.muscle, batch), own])

    def derivative(self, t, x, u, w, x_delayed):
        """:func:`rhs_sit_to_stand` over the batch with numpy (the same source)."""
        B = x.shape[0]
        z = np.zeros(B)
        f = rhs_sit_to_stand(t, x[:, 0], x[:, 1], z, z, u[:, 0], u[:, 0], w[:, 0], z, z, z, z,
                             self.packed(B))
        return np.stack([np.broadcast_to(f[0], (B,)), np.broadcast_to(f[1], (B,))], axis=1)


def sit_to_stand_trial(*, sections: dict, seed: int, every: int = 10,
                       pre_trial: bool = False) -> dict:
    """One sit-to-stand trial; ``pre_trial`` starts the controller from the muscle's
    pre-trial voltage (:class:`nmes.experiments.studies.trials.PreTrialVoltage`)."""
    import dataclasses

    from nmes.analysis.metrics import result_metrics
    from nmes.experiments.registry import build
    from nmes.experiments.studies.trials import PreTrialVoltage, pre_trial_voltage, scenario, series

    sc = scenario("rise-dual-period", sections)
    built = build(sc, batch=1, seed=seed, plant=SitToStandPlant())
    v0 = None
    if pre_trial:
        v0 = pre_trial_voltage(built.plant)
        built = dataclasses.replace(built, controller=PreTrialVoltage(inner=built.controller,
                                                                      v0=v0))
    res = built.simulate()
    return {"metrics": result_metrics(res, settle_s=built.settle_s), "status": res.status,
            "pre_trial_v": None if v0 is None else v0[:, 0].copy(), **series(res, every)}
