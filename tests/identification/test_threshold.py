"""The motor-threshold protocol: the playback's stop at the first movement, the threshold
estimate over the population's range, the protocols' placement, ``nmes threshold``."""

import numpy as np
import pytest

from nmes.controllers.base import Measurement
from nmes.controllers.playback import Playback
from nmes.errors import ConfigError
from nmes.identification import recovery as R
from nmes.identification.protocols import (
    STOP_ABOVE_THRESHOLD_V,
    THRESHOLD_PROTOCOL,
    placement,
    shift_for,
    simulate_recording,
    threshold_from,
)


def _y(q):
    q = np.asarray(q, float).reshape(-1, 1)
    return Measurement(q, np.zeros_like(q), np.zeros_like(q))


def test_hand_worked_stop_at_the_first_movement():
    # stop_rise 0.1 rad; subject 0 rests at 0.2 rad, subject 1 at 0.5 rad. At t = 2 ms
    # subject 0 reads 0.31 (risen 0.11 >= 0.1): 0 from then on, also when it falls back;
    # subject 1 reads 0.59 (risen 0.09): it plays on.
    c = Playback(values=np.array([5.0, 7.0, 9.0, 11.0]), dt=0.001, stop_rise=0.1)
    ref = np.zeros((5, 1))
    s = c.init(2, 0.0, _y([0.2, 0.5]), ref)
    got = []
    for t, q in ((0.0, [0.2, 0.5]), (0.001, [0.25, 0.55]), (0.002, [0.31, 0.59]),
                 (0.003, [0.2, 0.5])):
        u, s = c.step(s, t, 0.001, _y(q), ref)
        got.append(u[:, 0].tolist())
    assert got == [[5.0, 5.0], [7.0, 7.0], [0.0, 9.0], [0.0, 11.0]]
    with pytest.raises(ValueError, match="stop_rise"):
        Playback(values=np.ones(3), dt=0.001, stop_rise=0.0)


@pytest.mark.parametrize("subject", [4, 12, 37, 49])  # V_min 11.4, 28.8, 36.6, 45.0 V
def test_threshold_found_across_the_population(subject):
    """The ramp stops 1.4-2.3 V above V_min (nine subjects, 11-45 V): the estimate is
    within 1 V of the truth, and the stimulation ends at the stop."""
    from nmes.experiments.registry import get_scenario

    vals, delay = R.truth(subject, 2024, get_scenario(THRESHOLD_PROTOCOL).plant)
    rec = simulate_recording(THRESHOLD_PROTOCOL, plant=vals, delay_s=delay, seed=subject)
    est = threshold_from(rec)
    assert abs(est - vals["V_min"]) < 1.0, (est, vals["V_min"])
    on = np.nonzero(rec.amplitude > 10.0)[0]
    assert np.all(rec.amplitude[on[-1] + 1:] == 10.0)  # the floor (nothing recruited)
    # stopped at the first movement: at most 2.5 deg above rest at any time
    assert np.rad2deg(rec.q.max() - np.median(rec.q[:1000])) < 2.5 + 0.2


def test_no_movement_is_refused_not_guessed():
    rec = simulate_recording(THRESHOLD_PROTOCOL, plant={"V_min": 70.0, "V_max": 255.0})
    with pytest.raises(ConfigError, match="without a 2 deg movement"):
        threshold_from(rec)
    flat = simulate_recording("id-pendulum-drop", overrides=("controller.values=[0, 0, 0, 0, "
                                                             "0, 0, 0, 0, 0]",))
    with pytest.raises(ConfigError, match="no stimulation above the floor"):
        threshold_from(flat)


def test_placement():
    assert placement(12.0) == () and placement(15.9) == ()  # never down, not within 1 V
    assert shift_for(31.4) == pytest.approx(16.4)
    assert placement(31.4) == ("controller.shift_v=16.400", "stimulation.upper=51.400")


def test_placed_protocol_is_the_written_one_shifted():
    from nmes.experiments.registry import build, get_scenario

    a = build(get_scenario("id-ramp-steps", ["sim.duration_s=30"])).simulate().u_cmd[0, :, 0]
    b = build(get_scenario("id-ramp-steps", ["sim.duration_s=30", *placement(31.0)])
              ).simulate().u_cmd[0, :, 0]
    on = a >= 10.0  # at or above the stimulator's floor: moved up; below it: as written
    assert on.sum() > 10_000 and (~on).sum() > 10_000
    np.testing.assert_allclose(b[on], a[on] + 16.0, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(b[~on], a[~on])


def test_cli(tmp_path, capsys):
    from nmes.cli import main
    from nmes.experiments.registry import get_scenario
    from nmes.identification.recordings import write_csv

    vals, delay = R.truth(37, 2024, get_scenario(THRESHOLD_PROTOCOL).plant)
    rec = simulate_recording(THRESHOLD_PROTOCOL, plant=vals, delay_s=delay, seed=1)
    write_csv(rec, tmp_path / "thr.csv")
    assert main(["threshold", str(tmp_path / "thr.csv")]) == 0
    out = capsys.readouterr().out
    est = threshold_from(rec)
    assert f"threshold {est:.1f} V" in out
    assert f"--set controller.shift_v={est - 15.0:.3f}" in out
    assert f"less {STOP_ABOVE_THRESHOLD_V:g} V" in out
    assert main(["threshold", str(tmp_path / "missing.csv")]) == 2
    assert "recording not found" in capsys.readouterr().err
