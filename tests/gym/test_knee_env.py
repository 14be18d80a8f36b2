"""nmes/KneeTracking-v0: Gymnasium's checker, a RISE-driven episode against a random one,
the vector environment against the single one, population draws, fatigue, autoreset."""

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")

import nmes.gym  # noqa: E402
from nmes.analysis.metrics import result_metrics  # noqa: E402
from nmes.errors import ConfigError  # noqa: E402
from nmes.experiments.registry import build, get_scenario  # noqa: E402
from nmes.gym.knee import KneeTrackingEnv, KneeTrackingVectorEnv  # noqa: E402
from nmes.measurement import Measurement  # noqa: E402
from nmes.units import DEG_PER_RAD  # noqa: E402

SHORT = ("sim.duration_s=6",)


def _meas(obs):
    return Measurement(np.array([[obs[0]]], float), np.array([[obs[1]]], float),
                       np.full((1, 1), np.nan))


def rise_episode(env, seed=3):
    """The scenario's RISE controller as the policy: its step on each observation."""
    b = build(get_scenario("rise-dual-period", list(SHORT)), seed=0)
    ctrl, ref = b.controller, b.reference
    obs, info = env.reset(seed=seed)
    t = info["t_obs_s"]
    state = ctrl.init(1, t, _meas(obs), ref.sample_many(np.array([t]))[0])
    total, errs = 0.0, []
    while True:
        t = info["t_obs_s"]
        u, state = ctrl.step(state, t, env.unwrapped.dt, _meas(obs),
                             ref.sample_many(np.array([t]))[0])
        obs, r, term, trunc, info = env.step(u[0].astype(np.float32))
        total += r
        errs.append(info["error_rad"])
        if term or trunc:
            return total, np.array(errs), trunc


def random_episode(env, seed=3):
    env.reset(seed=seed)
    env.action_space.seed(seed)
    total = 0.0
    while True:
        _, r, term, trunc, _ = env.step(env.action_space.sample())
        total += r
        if term or trunc:
            return total


def test_registered_and_passes_check_env():
    from gymnasium.utils.env_checker import check_env

    env = gym.make("nmes/KneeTracking-v0", overrides=("sim.duration_s=0.5",))
    check_env(env.unwrapped, skip_render_check=True)
    assert env.unwrapped.action_space.low[0] == 10.0  # the scenario's stimulation limits
    assert env.unwrapped.action_space.high[0] == 90.0


def test_rise_episode_beats_random_and_matches_the_engines_own_rise_run():
    env = gym.make("nmes/KneeTracking-v0", overrides=SHORT)
    rise, errs, truncated = rise_episode(env)
    assert truncated and errs.size == 6000  # the scenario's 6 s at 1 kHz, then truncated
    rnd = random_episode(env)
    assert rise > rnd
    assert rise > 0.05 * rnd  # by far: measured -31 against -2686
    # The same RISE law run inside the engine (nmes run): the env's policy sees the
    # measurement one tick later, so the band is 2 % (measured 3.778 vs 3.781 deg).
    b = build(get_scenario("rise-dual-period", list(SHORT)), seed=0)
    ref_rms = result_metrics(b.simulate(), settle_s=b.settle_s)[0]["rms_error_deg"]
    env_rms = float(np.sqrt(np.mean(errs**2))) * DEG_PER_RAD
    assert env_rms == pytest.approx(ref_rms, rel=0.02)


def test_reward_is_the_documented_formula():
    env = KneeTrackingEnv(overrides=SHORT, reward=nmes.gym.TrackingReward(effort_weight=0.5))
    env.reset(seed=0)
    _, r, _, _, info = env.step(np.array([45.0], np.float32))
    assert r == pytest.approx(-info["error_rad"] ** 2 - 0.5 * (45.0 / 90.0) ** 2, rel=1e-12)
    _, r, _, _, info = env.step(np.array([500.0], np.float32))  # clipped as the stimulator does
    assert info["amplitude_v"] == 90.0
    assert r == pytest.approx(-info["error_rad"] ** 2 - 0.5, rel=1e-12)
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([np.nan], np.float32))
    # (numpy's "cannot reshape array of size 2 into shape (1,)" before)
    with pytest.raises(ValueError, match=r"expected 1 stimulation amplitude\(s\) \(V\), one per "
                                         r"environment; got shape \(2,\)"):
        env.step(np.array([45.0, 45.0], np.float32))


def test_a_vector_env_names_an_action_of_the_wrong_size():
    venv = KneeTrackingVectorEnv(2, overrides=SHORT)
    venv.reset(seed=0)
    venv.step(np.array([[30.0], [40.0]]))  # (n, 1) and (n,) both fit
    venv.step(np.array([30.0, 40.0]))
    with pytest.raises(ValueError, match=r"expected 2 stimulation amplitude\(s\).*got shape "
                                         r"\(3,\)"):
        venv.step(np.array([30.0, 40.0, 50.0]))


def test_vector_env_equals_single_envs_run_one_at_a_time():
    B, n = 3, 300
    acts = np.linspace(15.0, 60.0, B)[:, None] + 10 * np.sin(np.arange(n) / 30.0)[None, :]
    venv = gym.make_vec("nmes/KneeTracking-v0", num_envs=B,
                        vectorization_mode="vector_entry_point", overrides=SHORT)
    vobs, _ = venv.reset(seed=0)
    vtraj = [vobs]
    vrew = []
    for k in range(n):
        o, r, _, _, _ = venv.step(acts[:, k:k + 1].astype(np.float32))
        vtraj.append(o)
        vrew.append(r)
    for i in range(B):
        env = KneeTrackingEnv(overrides=SHORT)
        o, _ = env.reset(seed=0)
        traj, rew = [o], []
        for k in range(n):
            o, r, _, _, _ = env.step(acts[i, k:k + 1].astype(np.float32))
            traj.append(o)
            rew.append(r)
        np.testing.assert_allclose(np.array(traj), np.array(vtraj)[:, i], rtol=0, atol=1e-6)
        np.testing.assert_allclose(rew, np.array(vrew)[:, i], rtol=1e-6)


def test_population_draws_a_leg_per_episode_reproducibly():
    def trace(seed):
        env = KneeTrackingEnv(overrides=SHORT, population=True)
        env.reset(seed=seed)
        return np.array([env.step(np.array([40.0], np.float32))[0] for _ in range(800)])

    a, b, c = trace(1), trace(1), trace(2)
    np.testing.assert_array_equal(a, b)
    assert np.abs(a[:, 0] - c[:, 0]).max() > 1e-3  # another leg moves otherwise
    nominal = KneeTrackingEnv(overrides=SHORT)
    nominal.reset(seed=1)
    d = np.array([nominal.step(np.array([40.0], np.float32))[0] for _ in range(800)])
    assert np.abs(a[:, 0] - d[:, 0]).max() > 1e-3


def test_fatigue_on_follows_the_fatigue_dynamics():
    """Sustained 60 V: phi of (4-7) decays as its closed form at constant activation
    x = sat(60 V) (4-6): phi(t) = phi_inf + (1 - phi_inf) exp(-b t), b = x / T_f +
    (1 - x) / T_r, from the moment the stimulation reaches the muscle (the 70 ms delay)."""
    env = KneeTrackingEnv(overrides=("sim.duration_s=16",), fatigue=True)
    env.reset(seed=0)
    eng = env.unwrapped._eng
    assert eng.session.X.shape[0] >= 4
    for _ in range(15000):
        env.step(np.array([60.0], np.float32))
    m = eng.sc.plant
    x = (60.0 - m.V_min) / (m.V_max - m.V_min)
    b = x / m.T_f + (1 - x) / m.T_r
    phi_inf = (m.phi_min * x / m.T_f + (1 - x) / m.T_r) / b
    t = 15.0 - eng.sc.sim.input_delay_s
    expected = phi_inf + (1 - phi_inf) * np.exp(-b * t)  # 0.918 (a fresh muscle is 1)
    assert eng.session.X[3, 0] == pytest.approx(expected, rel=2e-3)  # calcium lag 0.08 s


def test_vector_env_autoresets_all_legs_on_the_next_step():
    venv = KneeTrackingVectorEnv(2, overrides=("sim.duration_s=0.2",), frame_skip=4)
    obs0, _ = venv.reset(seed=4)
    a = np.full((2, 1), 30.0, np.float32)
    for k in range(50):  # 200 ticks of 1 ms, 4 per step
        obs, r, term, trunc, _ = venv.step(a)
        assert not term.any()
        assert trunc.all() == (k == 49)
    obs, r, term, trunc, _ = venv.step(a)  # the reset step: actions ignored, reward 0
    np.testing.assert_array_equal(r, 0.0)
    assert not term.any() and not trunc.any()
    assert venv._eng.k == 0
    obs, r, _, _, _ = venv.step(a)
    assert np.all(r < 0)


@pytest.mark.parametrize("kw, field", [
    ({"frame_skip": 0}, "frame_skip"),
    ({"scenario": "robot-pd-comp-100ms"}, "scenario"),
])
def test_bad_options_name_the_field(kw, field):
    with pytest.raises(ConfigError) as exc:
        KneeTrackingEnv(**kw)
    assert exc.value.field == field


def test_an_early_end_terminates_with_the_worst_error():
    env = KneeTrackingEnv(overrides=(*SHORT, "sim.input_limit=[50]"))
    env.reset(seed=0)
    _, r, term, trunc, _ = env.step(np.array([40.0], np.float32))
    assert not term and not trunc
    _, r, term, trunc, _ = env.step(np.array([80.0], np.float32))  # over the 50 V limit
    assert term and not trunc
    assert r == pytest.approx(-np.pi**2 - 0.01 * (80.0 / 90.0) ** 2, rel=1e-12)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.array([20.0], np.float32))
    venv = KneeTrackingVectorEnv(2, overrides=(*SHORT, "sim.input_limit=[50]"))
    venv.reset(seed=0)
    _, r, term, _, _ = venv.step(np.array([[80.0], [40.0]], np.float32))
    assert term.tolist() == [True, False]
    _, r, term, _, _ = venv.step(np.array([[40.0], [40.0]], np.float32))
    assert term.tolist() == [False, False] and r[0] == 0.0 and r[1] < 0
