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

from nmes.plants import muscle as mus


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

    def derivative(self, t, x, u, w, x_delayed):
        q, dq = x[:, 0], x[:, 1]
        tau = mus.torque_per_unit_activation(self.muscle, q, dq) * mus.recruitment(
            self.muscle, u[:, 0])
        load = -self.load_moment_nm * np.cos(np.clip(q, 0.0, np.pi / 2))
        pen = np.minimum(q, 0.0) + np.maximum(q - self.stop_extension, 0.0)
        stop = -self.stop_stiffness * pen - self.stop_damping * dq * (pen != 0.0)
        hx = np.maximum(q - self.hyperextension_angle, 0.0)
        hyper = -self.hyperextension_stiffness * hx - self.hyperextension_damping * dq * (hx > 0)
        ddq = (tau + load - self.B * dq + stop + hyper + w[:, 0]) / self.J
        return np.stack([dq, ddq], axis=1)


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
