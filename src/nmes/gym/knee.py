"""Knee tracking as a Gymnasium environment: the agent sets the stimulation amplitude.

The trial is the scenario's (default ``rise-dual-period``: the default subject, the
dual-period reference, 30 Hz pulses, the 70 ms electromechanical delay, the encoder),
run in the compiled engine (:class:`nmes.engine.build.Session`) with the
:class:`~nmes.controllers.constant.Constant` law, whose gain row is the command: each
step writes the action into it and advances ``frame_skip`` control ticks. There is no
second simulator: the ticks are those of ``nmes run`` and of the cohorts (sense ->
command -> stimulation limits and pulse hold -> delay line -> plant).

- **action** ``(1,)`` float32: the stimulation amplitude (V), within the scenario's
  stimulation limits ``[lower, upper]`` (10-90 V by default); values outside are clipped
  as the stimulator clamps them (:meth:`nmes.stimulation.Stimulation.clamp`).
- **observation** ``(4,)`` float32: the measured knee angle (rad) and velocity (rad/s),
  the sensor's latest sample (the last tick run, ``info["t_obs_s"]``), and the reference
  q_d (rad) and q_d' (rad/s) at the same tick; bounds +-pi rad, +-100 rad/s.
- **reward** per step (:class:`TrackingReward`): ``-(e1 / 1 rad)^2 - effort_weight *
  (u / upper)^2`` with e1 = q_d - q (3-1) of the true angle at the end of the step (rad)
  and u the amplitude commanded (V); the effort term charges stimulation (fatigue,
  discomfort), 0.01 by default.
- **episode**: the scenario's duration (``sim.duration_s`` ticks, 30 s), then
  ``truncated``; ``terminated`` when the engine ends the trial early (a non-finite state,
  a limit), and that step's reward takes the error as pi rad, the worst there is, so
  that ending a trial early never pays.
- **options** (constructor): ``population=True`` draws one virtual leg per episode from
  the population model (:mod:`nmes.population.subjects`, the electromechanical delay
  included), ``fatigue=True`` switches on the activation and fatigue dynamics (4-5),
  (4-7), ``overrides`` are ``--set`` strings for the scenario.

The vector environment runs ``num_envs`` legs as one batch of the same engine, in
lockstep: every sub-environment starts and ends its episode together (episodes have the
scenario's fixed length); a leg whose trial the engine ends early reports
``terminated`` once and then reward 0 until the common end. After the last step of an
episode the next :meth:`step` resets every leg (Gymnasium's next-step autoreset).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv

from nmes.errors import ConfigError

DEFAULT_SCENARIO = "rise-dual-period"


@dataclass(frozen=True, slots=True, kw_only=True)
class TrackingReward:
    """r = -(e1 / 1 rad)^2 - effort_weight (u / u_max)^2 per step (dimensionless)."""

    effort_weight: float = 0.01  # weight of the normalised stimulation effort

    def __call__(self, e1_rad: np.ndarray, u: np.ndarray, u_max: float) -> np.ndarray:
        return -(e1_rad * e1_rad) - self.effort_weight * (u / u_max) ** 2


class _Engine:
    """The scenario's trial for ``batch`` legs, held open in a Session."""

    def __init__(self, scenario: str, overrides: tuple[str, ...], *, batch: int,
                 frame_skip: int, population: bool, fatigue: bool, threads: bool):
        from nmes.experiments.registry import get_scenario

        over = list(overrides)
        if fatigue:
            over += ["plant.calcium=true", "plant.fatigue=true"]
        self.sc = sc = get_scenario(scenario, over)
        if sc.plant.kind != "knee":
            raise ConfigError("scenario", f"the environment drives the knee; {scenario!r} has "
                                          f"plant.kind = {sc.plant.kind!r}")
        if sc.stimulation is None or sc.stimulation.variable != "amplitude":
            raise ConfigError("stimulation.variable", "the action is the amplitude: the "
                                                      "scenario must modulate amplitude")
        if frame_skip < 1:
            raise ConfigError("frame_skip", f"must be >= 1 tick (got {frame_skip})")
        self.batch, self.frame_skip = batch, frame_skip
        self.population, self.threads = population, threads
        self.lower, self.upper = float(sc.stimulation.lower), float(sc.stimulation.upper)
        self.dt = float(sc.sim.dt_s)
        self.T = int(round(sc.sim.duration_s / self.dt))
        self.steps = -(-self.T // frame_skip)  # the last step may be shorter
        self.session = None

    def action_box(self) -> spaces.Box:
        """One leg's action: the amplitude (V) within the stimulator's clamp."""
        return spaces.Box(np.float32(self.lower), np.float32(self.upper), (1,), np.float32)

    def start(self, seed: int) -> None:
        """A new trial: legs drawn from ``seed`` (population), sensor noise from it."""
        from nmes.batch import from_built
        from nmes.engine.build import Session
        from nmes.experiments.components import knee_from_config
        from nmes.experiments.registry import build
        from nmes.population.subjects import generate

        sc, B = self.sc, self.batch
        from nmes.controllers.constant import Constant

        ctrl = Constant(value=self.lower, dt=self.dt, n_out=1, unit="V")
        delay = None
        plant = None
        if self.population:
            nominal = knee_from_config(sc.plant)
            cohort = generate(-(-B // 2), seed=seed, nominal_knee=nominal.params,
                              nominal_muscle=nominal.muscle,
                              nominal_delay_s=float(sc.sim.input_delay_s))
            over = {k: np.asarray(v)[:B] for k, v in cohort.overrides().items()}
            plant = knee_from_config(sc.plant, over)
            delay = cohort.delay_s[:B]
        built = build(sc, batch=B, seed=seed, plant=plant)
        built = dataclasses.replace(built, controller=ctrl)
        trial = from_built(built, input_delay_s=delay)
        self.session = Session(trial, threads=self.threads)
        t = np.arange(self.T + 1) * self.dt
        self.refs = np.asarray(built.reference.sample_many(t), dtype=float)[:, :2, 0]  # (T+1, 2)
        self.u = np.full(B, self.lower)

    @property
    def k(self) -> int:
        return self.session.k

    def observe(self) -> np.ndarray:
        """(B, 4): measured q, q' of the last sensed tick, q_d, q_d' at that tick."""
        s = self.session
        kk = max(s.k - 1, 0)
        obs = np.empty((self.batch, 4), dtype=np.float32)
        obs[:, 0] = s.Y[0]
        obs[:, 1] = s.Y[1]
        obs[:, 2:] = self.refs[kk]
        return obs

    def advance(self, u: np.ndarray) -> np.ndarray:
        """Command ``u`` (V, (B,)) for the next frame; returns e1 (rad) at its end."""
        s = self.session
        self.u = np.clip(u, self.lower, self.upper)
        s.G[0] = self.u
        s.advance(min(s.k + self.frame_skip, self.T))
        return self.refs[s.k, 0] - s.X[0]

    def ended_early(self) -> np.ndarray:
        return ~self.session.alive


# q, q_d in rad (a knee moves within [-0.5, 1.48] rad between the machine's stops);
# q', q_d' in rad/s (a knee reaches ~20 rad/s): bounds with a wide margin
_HIGH = np.array([np.pi, 100.0, np.pi, 100.0], dtype=np.float32)
OBSERVATION = spaces.Box(-_HIGH, _HIGH, (4,), np.float32)


def _check_action(a, n: int) -> np.ndarray:
    """The action as ``n`` amplitudes (V): one per environment, finite."""
    a = np.asarray(a, dtype=float)
    if a.size != n:
        raise ValueError(f"action: expected {n} stimulation amplitude(s) (V), one per "
                         f"environment; got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError("action: the stimulation amplitude must be finite (V)")
    return a.reshape(n)


class KneeTrackingEnv(gymnasium.Env):
    """One leg on the leg-extension machine; the action is the stimulation amplitude (V).

    See the module docstring for the spaces, the reward and the options."""

    metadata = {"render_modes": []}

    def __init__(self, scenario: str = DEFAULT_SCENARIO, *, overrides: tuple[str, ...] = (),
                 frame_skip: int = 1, population: bool = False, fatigue: bool = False,
                 reward: TrackingReward | None = None, render_mode: str | None = None):
        if render_mode is not None:
            raise ValueError("render_mode: no rendering (the trace is in info)")
        self._eng = _Engine(scenario, tuple(overrides), batch=1, frame_skip=frame_skip,
                            population=population, fatigue=fatigue, threads=False)
        self.reward_fn = reward or TrackingReward()
        self.action_space = self._eng.action_box()
        self.observation_space = OBSERVATION
        self.dt = self._eng.dt * frame_skip  # s per step
        self.max_episode_steps = self._eng.steps

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._eng.start(int(self.np_random.integers(2**31 - 1)))
        return self._eng.observe()[0], self._info()

    def _info(self) -> dict:
        e = self._eng
        return {"t_s": e.k * e.dt, "t_obs_s": max(e.k - 1, 0) * e.dt,
                "q_rad": float(e.session.X[0, 0]),
                "q_des_rad": float(e.refs[e.k, 0]), "amplitude_v": float(e.u[0])}

    def step(self, action):
        e = self._eng
        if e.session is None:
            raise RuntimeError("call reset() before step()")
        if e.k >= e.T or e.ended_early()[0]:
            raise RuntimeError("the episode has ended: call reset()")
        u = _check_action(action, 1)
        e1 = e.advance(u)
        terminated = bool(e.ended_early()[0])
        r = float(self.reward_fn(e1, e.u, e.upper)[0]) if not terminated else \
            float(self.reward_fn(np.array([np.pi]), e.u, e.upper)[0])
        truncated = e.k >= e.T and not terminated
        info = self._info()
        info["error_rad"] = float(e1[0])
        return e.observe()[0], r, terminated, truncated, info


class KneeTrackingVectorEnv(VectorEnv):
    """``num_envs`` legs in one batch of the compiled engine (lockstep episodes)."""

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 1, scenario: str = DEFAULT_SCENARIO, *,
                 overrides: tuple[str, ...] = (), frame_skip: int = 1,
                 population: bool = False, fatigue: bool = False,
                 reward: TrackingReward | None = None, threads: bool = False,
                 render_mode: str | None = None):
        # threads=False: one step is a few ticks, and the parallel kernel's start-up per
        # call cost more than it saved on 2 cores (benchmarks/gym.py measures both)
        if num_envs < 1:
            raise ConfigError("num_envs", f"must be >= 1 (got {num_envs})")
        if render_mode is not None:
            raise ValueError("render_mode: no rendering")
        self.num_envs = num_envs
        self._eng = _Engine(scenario, tuple(overrides), batch=num_envs, frame_skip=frame_skip,
                            population=population, fatigue=fatigue, threads=threads)
        self.reward_fn = reward or TrackingReward()
        e = self._eng
        self.single_action_space = e.action_box()
        self.single_observation_space = OBSERVATION
        self.action_space = gymnasium.vector.utils.batch_space(self.single_action_space,
                                                               num_envs)
        self.observation_space = gymnasium.vector.utils.batch_space(
            self.single_observation_space, num_envs)
        self.dt = e.dt * e.frame_skip
        self._done = np.zeros(num_envs, dtype=bool)
        self._needs_reset = False

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._eng.start(int(self.np_random.integers(2**31 - 1)))
        self._done[:] = False
        self._needs_reset = False
        return self._eng.observe(), {}

    def step(self, actions):
        e = self._eng
        n = self.num_envs
        if e.session is None:
            raise RuntimeError("call reset() before step()")
        if self._needs_reset:  # next-step autoreset: the actions of this call are ignored
            obs, info = self.reset()
            return (obs, np.zeros(n), np.zeros(n, dtype=bool), np.zeros(n, dtype=bool), info)
        u = _check_action(actions, n)
        e1 = e.advance(u)
        ended = e.ended_early()
        r = self.reward_fn(e1, e.u, e.upper)
        newly = ended & ~self._done
        r = np.where(newly, self.reward_fn(np.full(n, np.pi), e.u, e.upper), r)
        r = np.where(self._done, 0.0, r)  # legs ended earlier wait for the common end
        terminated = newly
        self._done |= ended
        truncated = np.zeros(n, dtype=bool)
        if e.k >= e.T:
            truncated = ~self._done
            self._needs_reset = True
        elif self._done.all():
            self._needs_reset = True
        return e.observe(), r, terminated, truncated, {}
