import numpy as np
import pytest

from nmes.signals.references import CycleSequence, SmoothSteps, SumOfSines, periods_to_omegas

DEG = np.pi / 180


def _check_derivatives(ref, ts):
    """Each analytic derivative matches a central difference of the one below it."""
    h = 1e-5
    for t in ts:
        lo, mid, hi = ref.sample(t - h), ref.sample(t), ref.sample(t + h)
        for k in range(4):
            fd = (hi[k] - lo[k]) / (2 * h)
            scale = max(1.0, abs(mid[k + 1][0]))
            assert fd[0] == pytest.approx(mid[k + 1][0], abs=2e-4 * scale), (t, k)


def test_dual_period_derivatives_and_smooth_start():
    ref = SumOfSines(offset=30 * DEG, amplitudes=(12.5 * DEG, 12.5 * DEG),
                     omegas=periods_to_omegas((4, 6)), start=4 * DEG, window_c=1 / 8)
    _check_derivatives(ref, [0.3, 1.1, 2.7, 5.0, 13.3])
    s0 = ref.sample(0.0)
    assert s0[0, 0] == pytest.approx(4 * DEG)
    assert s0[1, 0] == pytest.approx(0.0) and s0[2, 0] == pytest.approx(0.0)
    # After the window has opened, the reference is the plain sum of sines.
    t = 20.0
    plain = 30 + 12.5 * np.sin(2 * np.pi * t / 4) + 12.5 * np.sin(2 * np.pi * t / 6)
    assert ref.sample(t)[0, 0] / DEG == pytest.approx(plain, abs=1e-6)


def test_robot_reference_formula():
    ref = SumOfSines(offset=0.0, amplitudes=(20 * DEG,), omegas=(1.5,), window_c=0.01, n=2)
    for t in (0.5, 3.0, 9.0):
        expected = 20 * np.sin(1.5 * t) * (1 - np.exp(-0.01 * t**3)) * DEG
        s = ref.sample(t)
        assert s.shape == (5, 2)
        assert s[0] == pytest.approx([expected, expected])
    _check_derivatives(ref, [0.7, 2.2, 6.0])


def test_smooth_steps_are_c4_and_reach_their_levels():
    ref = SmoothSteps(start=5 * DEG, steps=(30 * DEG, -15 * DEG), times=(1.0, 6.0), rise_s=1.5)
    _check_derivatives(ref, [1.2, 1.75, 2.4, 6.3, 7.1])
    assert ref.sample(0.5)[0, 0] == pytest.approx(5 * DEG)
    assert ref.sample(4.0)[0, 0] == pytest.approx(35 * DEG)
    assert ref.sample(9.0)[0, 0] == pytest.approx(20 * DEG)
    assert np.all(ref.sample(4.0)[1:] == 0)


def test_sample_many_matches_sample():
    ref = SumOfSines(offset=0.3, amplitudes=(0.1, 0.2), omegas=(1.0, 2.0), window_c=0.5)
    ts = np.linspace(0, 5, 11)
    many = ref.sample_many(ts)
    for i, t in enumerate(ts):
        np.testing.assert_allclose(many[i], ref.sample(t))


def test_cycle_sequence_runs_each_period_in_turn_over_the_full_range():
    from nmes.signals.references import CycleSequence

    ref = CycleSequence(offset=30 * DEG, amplitude=25 * DEG, periods=(6.0, 4.0, 2.0),
                        blend_s=0.5, start=4 * DEG, window_c=1 / 8)
    _check_derivatives(ref, [0.4, 5.8, 6.0, 6.2, 9.9, 10.05, 11.9, 12.2, 19.0])
    t = np.arange(0.0, 36.0, 0.001)
    y = ref.sample_many(t)[:, :, 0]
    q = y[:, 0] / DEG
    assert q[0] == pytest.approx(4.0)
    late = t > 8.0
    assert q[late].max() == pytest.approx(55.0, abs=1e-6)
    assert q[late].min() == pytest.approx(5.0, abs=1e-3)
    # One cycle of each period per 12 s: the tops (q_d' changes sign from + to -) fall
    # at the middle of each cycle, 3 s, 2 s and 1 s after its start.
    dq = y[:, 1]
    tops = t[1:][(dq[:-1] > 0) & (dq[1:] <= 0)]
    np.testing.assert_allclose(tops[(tops > 12) & (tops < 24)], [15.0, 20.0, 23.0], atol=0.02)
    # The phase advances 2 pi per cycle: 6 pi per 12 s supercycle.
    ph = ref._phase(np.array([13.0, 25.0]))[0]
    assert ph[1] - ph[0] == pytest.approx(6 * np.pi, rel=1e-12)
    # The blends keep the acceleration within that of the fastest cycle.
    assert np.abs(y[late, 2]).max() <= 25 * DEG * np.pi**2 * 1.01


def test_cycle_sequence_refuses_bad_blend():
    from nmes.signals.references import CycleSequence

    with pytest.raises(ValueError, match="blend_s"):
        CycleSequence(offset=0.5, amplitude=0.4, periods=(2.0, 4.0), blend_s=3.0)
    with pytest.raises(ValueError, match="periods"):
        CycleSequence(offset=0.5, amplitude=0.4, periods=(2.0, -1.0))


@pytest.mark.parametrize("cls_kw", [
    (SumOfSines, dict(offset=0.5, amplitudes=(0.2, 0.1), omegas=(1.5, 1.0), start=0.3)),
    (CycleSequence, dict(offset=0.5, amplitude=0.2, periods=(2.0, 4.0, 6.0), start=0.3)),
])
def test_window_once_closed_gives_the_unwindowed_samples_to_the_bit(cls_kw):
    """Past c t^3 = 745.2 exp(-c t^3) is 0: w = 1, its derivatives are 0, and the
    product rule returns the reference without its window, to the bit."""
    cls, kw = cls_kw
    t = np.arange(0, 30000) * 1e-3
    late = t**3 / 8.0 > 745.2
    assert late.any() and not late.all()
    windowed = cls(window_c=1.0 / 8.0, **kw).sample_many(t)
    plain = cls(window_c=0.0, **kw).sample_many(t)
    assert windowed[late].tobytes() == plain[late].tobytes()
    assert not np.array_equal(windowed[~late], plain[~late])


def test_many_samples_equal_each_sample_alone_across_the_window_edge():
    """Each sample of sample_many is the one sample() gives alone, to the bit, whether
    the compiled loop takes it in a vector or alone, in any order, on both sides of the
    window's edge (c t^3 = 745: t = 18.13 s)."""
    ref = SumOfSines(offset=30 * DEG, amplitudes=(12.5 * DEG, 12.5 * DEG),
                     omegas=periods_to_omegas((4, 6)), start=4 * DEG, window_c=1 / 8, n=2)
    t = np.concatenate([np.linspace(-0.5, 18.0, 300), np.linspace(18.1, 18.3, 401),
                        np.linspace(18.4, 30.0, 50)])
    alone = np.stack([ref.sample(x) for x in t])
    np.testing.assert_array_equal(ref.sample_many(t), alone)
    shuffled = np.random.default_rng(0).permutation(t.size)
    np.testing.assert_array_equal(ref.sample_many(t[shuffled]), alone[shuffled])
    assert ref.sample_many(t).shape == (t.size, 5, 2)


def _oracle_window(t, c, f):
    """The window's derivatives by the recurrence g^(n+1) = sum_j C(n, j) p^(j+1) g^(n-j)
    and the product rule summed as written, in numpy (independent of window_law)."""
    from math import comb

    tt = np.maximum(t, 0.0)
    dp = [-3 * c * tt**2, -6 * c * tt, -6 * c + 0 * tt, 0 * tt]
    g = [np.exp(-c * tt**3)]
    for n in range(4):
        g.append(sum(comb(n, j) * dp[j] * g[n - j] for j in range(n + 1)))
    w = [1.0 - g[0]] + [-gk for gk in g[1:]]
    return np.stack([sum(comb(k, j) * w[j] * f[k - j] for j in range(k + 1))
                     for k in range(5)])


def test_window_law_is_the_product_rule_with_the_derivatives_of_the_window():
    """The compiled window (as sample_many runs it) against the recurrence and the
    product rule written out in numpy, and the window's own derivatives against their
    closed forms (f = 1: the product is w itself)."""
    from nmes.engine import jit
    from nmes.signals.references import window_into, window_law

    rng = np.random.default_rng(4)
    t = np.concatenate([np.arange(0.0, 20.0, 1e-3), rng.uniform(-1.0, 40.0, 2000)])
    for c in (1.0 / 8.0, 3.0):
        f = rng.normal(size=(5, t.size))
        y = f.copy()
        jit.compiled(window_into)(t, c, y)
        want = _oracle_window(t, c, f)
        scale = np.abs(f).max(axis=0) * np.maximum(1.0, (c * np.maximum(t, 0) ** 2) ** 4)
        assert np.all(np.abs(y - want) <= 1e-13 * (scale + 1.0))
    tt = np.linspace(0.0, 2.0, 201)
    one, zero = np.ones_like(tt), np.zeros_like(tt)
    w = np.stack(window_law(tt, 0.5, one, zero, zero, zero, zero))
    g = np.exp(-0.5 * tt**3)
    np.testing.assert_allclose(w[0], 1.0 - g, rtol=0, atol=1e-15)
    np.testing.assert_allclose(w[1], 1.5 * tt**2 * g, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(w[2], (3.0 * tt - 2.25 * tt**4) * g, rtol=1e-12, atol=1e-14)


def test_sums_of_sines_against_their_closed_form_derivatives():
    """The compiled sum of sines (the engine's sine and cosine) against numpy's."""
    ref = SumOfSines(offset=0.4, amplitudes=(0.2, 0.1, 0.05), omegas=(1.5, 1.0, 7.0),
                     phases=(0.3, -1.0, 2.0), start=0.1)
    t = np.linspace(-1.0, 200.0, 20001)
    got = ref.sample_many(t)[:, :, 0]
    want, tol = np.zeros((t.size, 5)), np.zeros((t.size, 5))
    want[:, 0] = 0.4
    for a, om, ph in zip(ref.amplitudes, ref.omegas, ref.phases):
        s, c = np.sin(om * t + ph), np.cos(om * t + ph)
        for k, v in enumerate((s, c, -s, -c, s)):
            want[:, k] += a * om**k * v
            # the argument om t + ph may round once (a fused multiply-add) or twice
            tol[:, k] += a * om**k * 4.5e-16 * (np.abs(om * t + ph) + 1.0)
    assert np.all(np.abs(got - want) <= tol)


@pytest.mark.parametrize("bad, match", [
    (np.ones((2, 3)), r"a number or a 1-D array \(got shape \(2, 3\)\)"),
    ([0.0, np.nan], r"finite and within \+-1e\+06 s \(got nan\)"),
    ([0.0, -np.inf], r"finite and within \+-1e\+06 s \(got -inf\)"),
    ([2e6], r"finite and within \+-1e\+06 s \(got 2e\+06\)"),
])
def test_sample_times_out_of_range_are_refused(bad, match):
    for ref in (SumOfSines(offset=0.5, amplitudes=(0.2,), omegas=(1.5,), window_c=0.1),
                CycleSequence(offset=0.5, amplitude=0.2, periods=(2.0, 4.0))):
        with pytest.raises(ValueError, match=match):
            ref.sample_many(bad)
    assert SumOfSines(offset=0.5, amplitudes=(0.2,), omegas=(1.5,)).sample_many(
        []).shape == (0, 5, 1)
