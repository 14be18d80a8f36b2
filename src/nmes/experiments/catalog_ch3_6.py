"""Scenario components of chapters 3.4 to 6: NN+RISE, NN backstepping, predictor PD/PID,
the two-link robot, the state-delayed plant and RISE + DCAL.

Imported by :mod:`nmes.experiments.registry` when present. Gains in SI units; angles in
degrees only where a field name says so.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import Field, create_model

from nmes.controllers.baseline import PD, PID
from nmes.controllers.nn_backstepping import NNBackstepping
from nmes.controllers.nn_rise import NNRise
from nmes.controllers.predictor import PDCompensated, PIDCompensated, check_B
from nmes.controllers.rise_dcal import RiseDcal
from nmes.experiments.registry import Strict, dataclass_fields, register_component
from nmes.plants.base import RigidBodyPlant
from nmes.plants.delayed import Example643, SinX1, StateDelayedPlant, X1SqCosX2
from nmes.plants.two_link import TwoLinkParams, TwoLinkPlant

Gain = float | list[float]


def _arr(x):
    return np.asarray(x, dtype=float)


# ------------------------------------------------------------------------------ plants


class TwoLinkConfig(create_model("_TwoLinkBase", __base__=Strict, **dataclass_fields(
        TwoLinkParams, {
            # upper bounds far beyond any arm (ch. 5.4's: 3.473 / 0.196 / 0.242 kg m^2),
            # so that M(q) and its inverse stay inside the float range
            "p1": {"gt": 0, "le": 1e4, "description": "kg m^2 [seed]"},
            "p2": {"gt": 0, "le": 1e4, "description": "kg m^2 [seed]"},
            "p3": {"ge": 0, "le": 1e4, "description": "kg m^2 [seed]"},
            "fd1": {"ge": 0, "le": 1e4, "description": "N m s [code]"},
            "fd2": {"ge": 0, "le": 1e4, "description": "N m s [code]"},
            "fs1": {"ge": 0, "le": 1e4, "description": "N m [code]"},
            "fs2": {"ge": 0, "le": 1e4, "description": "N m [code]"},
        }))):
    """Two-link direct-drive robot of ch. 5.4 (5-1); input delay is sim.input_delay_s.
    Defaults are :class:`~nmes.plants.two_link.TwoLinkParams`'."""

    kind: Literal["two_link"] = "two_link"


def _two_link(cfg: TwoLinkConfig, ctx):
    vals = cfg.model_dump()
    vals.pop("kind")
    return TwoLinkPlant(params=TwoLinkParams(**vals))


class StateDelayedConfig(Strict):
    """The state-delayed example (6-43) with its unknown delay tau (s)."""

    kind: Literal["state_delayed"] = "state_delayed"
    tau_s: float = Field(ge=0, le=100, description="state delay, s [seed: 3 and 10]")
    x0: list[float] = Field(default=[0.0, 0.0], min_length=2, max_length=2)


register_component("plant", "two_link", TwoLinkConfig, _two_link)
register_component(
    "plant",
    "state_delayed",
    StateDelayedConfig,
    lambda cfg, ctx: StateDelayedPlant(dynamics=Example643(), tau_s=cfg.tau_s, x0=tuple(cfg.x0)),
)

# ------------------------------------------------------------------------- controllers


def _common(ctx):
    return dict(dt=ctx.dt, n_out=ctx.plant.n_u, unit=ctx.plant.input_unit)


class PDConfig(Strict):
    """Traditional PD u = kp e1 + kd e1' + bias."""

    kind: Literal["pd"] = "pd"
    kp: Gain
    kd: Gain
    bias: float = 0.0


class PIDConfig(Strict):
    kind: Literal["pid"] = "pid"
    kp: Gain
    ki: Gain
    kd: Gain
    bias: float = 0.0


class PDCompConfig(Strict):
    """PD + delay compensation (5-37), (5-42). B: scalar, matrix, or omitted to use the
    plant's M^-1 at q = 0 times ``B_scale`` (the robot's "known inverse inertia").

    ``bias`` is a constant command u_0 added to (5-42) (the knee's resting voltage); the
    predictor integrates u - u_0. With a [stimulation] section the predictor integrates
    the command clamped to its lower/upper limits, i.e. the input the muscle receives.
    """

    kind: Literal["pd_comp"] = "pd_comp"
    k_b: Gain
    alpha: Gain
    delay_s: float = Field(ge=0, le=5.0, description="the delay the predictor assumes, s")
    B: float | list[list[float]] | None = None
    B_scale: float = Field(default=1.0, gt=0)
    bias: float = Field(default=0.0, description="constant command u_0 added to (5-42)")
    discretisation: Literal["explicit", "implicit"] = "explicit"


class PIDCompConfig(Strict):
    """PID + delay compensation with the plant's known M^-1(q), (5-5), (5-6), (5-8)."""

    kind: Literal["pid_comp"] = "pid_comp"
    k_a: Gain
    alpha1: Gain
    alpha2: Gain
    delay_s: float = Field(ge=0, le=5.0)
    discretisation: Literal["explicit", "implicit"] = "explicit"


def _pd_comp(cfg: PDCompConfig, ctx):
    if cfg.B is None:
        if not isinstance(ctx.plant, RigidBodyPlant):
            raise ValueError("controller.B: this plant has no known inverse inertia; give B")
        B = ctx.plant.inverse_inertia(np.zeros((1, ctx.plant.n_q)))[0] * cfg.B_scale
    else:
        check_B(cfg.B, ctx.plant.n_u)  # (a ragged list would fail in numpy's words)
        B = _arr(cfg.B) * cfg.B_scale
    stim = getattr(ctx.scenario, "stimulation", None)
    limits = {} if stim is None else dict(u_min=stim.lower, u_max=stim.upper)
    return PDCompensated(
        k_b=_arr(cfg.k_b),
        alpha=_arr(cfg.alpha),
        B=B,
        delay_s=cfg.delay_s,
        bias=cfg.bias,
        discretisation=cfg.discretisation,
        **limits,
        **_common(ctx),
    )


def _pid_comp(cfg: PIDCompConfig, ctx):
    from nmes.plants.two_link import TwoLinkPlant

    if not isinstance(ctx.plant, TwoLinkPlant):
        raise ValueError("controller.kind: pid_comp needs a plant with a known inertia matrix "
                         "(the two-link robot)")
    return PIDCompensated(
        k_a=_arr(cfg.k_a),
        alpha1=_arr(cfg.alpha1),
        alpha2=_arr(cfg.alpha2),
        delay_s=cfg.delay_s,
        inertia=ctx.plant.params,
        discretisation=cfg.discretisation,
        **_common(ctx),
    )


register_component(
    "controller",
    "pd",
    PDConfig,
    lambda cfg, ctx: PD(kp=_arr(cfg.kp), kd=_arr(cfg.kd), bias=cfg.bias, **_common(ctx)),
)
register_component(
    "controller",
    "pid",
    PIDConfig,
    lambda cfg, ctx: PID(
        kp=_arr(cfg.kp), ki=_arr(cfg.ki), kd=_arr(cfg.kd), bias=cfg.bias, **_common(ctx)
    ),
)
register_component("controller", "pd_comp", PDCompConfig, _pd_comp)
register_component("controller", "pid_comp", PIDCompConfig, _pid_comp)


class NNRiseConfig(create_model("_NNRiseBase", __base__=Strict, **dataclass_fields(NNRise, {
        "ks": {"gt": 0}, "beta": {"ge": 0}, "alpha1": {"gt": 0}, "alpha2": {"gt": 0},
        "gamma1": {"ge": 0}, "gamma2": {"ge": 0}, "n_hidden": {"ge": 1, "le": 1000},
        "W_B": {"gt": 0}, "U_B": {"gt": 0}, "init_scale": {"ge": 0, "le": 1e6},
        "init_seed": {"ge": 0},
        }))):
    """NN + RISE (3-54)...(3-58); defaults are :class:`~nmes.controllers.nn_rise.NNRise`'."""

    kind: Literal["nn_rise"] = "nn_rise"


register_component(
    "controller",
    "nn_rise",
    NNRiseConfig,
    lambda cfg, ctx: NNRise(
        **{k: v for k, v in cfg.model_dump().items() if k != "kind"}, dt=ctx.dt
    ),
)


class NNBackConfig(create_model("_NNBackBase", __base__=Strict, **dataclass_fields(
        NNBackstepping, {
            "alpha": {"gt": 0, "description": "1/s"},
            "ks": {"gt": 0, "description": "activation per rad/s"},
            "k": {"gt": 0, "description": "1/s"},
            "gamma1": {"ge": 0}, "gamma2": {"ge": 0}, "n_hidden": {"ge": 1, "le": 1000},
            "W_B": {"gt": 0}, "U_B": {"gt": 0},
            "w_hat": {"gt": 0, "description": "rad/s, best guess of w"},
            "T_f_hat": {"gt": 0, "description": "s"}, "T_r_hat": {"gt": 0, "description": "s"},
            "phi_min": {"gt": 0, "le": 1}, "V_min": {"ge": 0}, "V_max": {"gt": 0},
        }))):
    """NN backstepping fatigue controller (4-28)...(4-41); needs q'' from the sensor.
    Defaults are :class:`~nmes.controllers.nn_backstepping.NNBackstepping`'."""

    kind: Literal["nn_backstepping"] = "nn_backstepping"


def _stim_unit(ctx) -> str:
    stim = getattr(ctx.scenario, "stimulation", None)
    return "us" if stim is not None and stim.variable == "pulse_width" else "V"


register_component(
    "controller",
    "nn_backstepping",
    NNBackConfig,
    lambda cfg, ctx: NNBackstepping(
        **{k: v for k, v in cfg.model_dump().items() if k != "kind"},
        dt=ctx.dt,
        unit=_stim_unit(ctx),
    ),
)


class RiseDcalConfig(Strict):
    """RISE + DCAL (6-13)...(6-15) with the regressors of (6-43); no delay parameter."""

    kind: Literal["rise_dcal"] = "rise_dcal"
    ks: float = Field(gt=0)
    beta: float = Field(ge=0)
    alpha1: float = Field(gt=0)
    alpha2: float = Field(gt=0)
    gamma1: float = Field(gt=0)
    gamma2: list[float] = Field(min_length=2, max_length=2)


register_component(
    "controller",
    "rise_dcal",
    RiseDcalConfig,
    lambda cfg, ctx: RiseDcal(
        ks=cfg.ks,
        beta=cfg.beta,
        alphas=(cfg.alpha1, cfg.alpha2),
        gamma1=cfg.gamma1,
        gamma2=_arr(cfg.gamma2),
        regressor1=SinX1(),
        regressor2=X1SqCosX2(),
        dt=ctx.dt,
    ),
)
