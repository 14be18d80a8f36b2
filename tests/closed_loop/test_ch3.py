"""Ch. 3 band: NN+RISE beats RISE with the same feedback gains at a similar RMS voltage."""

from nmes.analysis.metrics import result_metrics
from nmes.experiments.registry import build, get_scenario


def _metrics(name):
    return result_metrics(build(get_scenario(name)).simulate(), settle_s=4.0)[0]


def test_nn_rise_lower_rms_error_than_rise_at_similar_voltage():
    rise = _metrics("rise-dual-period")
    nnr = _metrics("nn-rise-dual-period")
    # same feedback gains (the NN+RISE scenario copies them)
    a, b = (
        get_scenario("rise-dual-period").controller,
        get_scenario("nn-rise-dual-period").controller,
    )
    assert (a.ks, a.beta, a.alpha1, a.alpha2) == (b.ks, b.beta, b.alpha1, b.alpha2)
    assert nnr["rms_error_deg"] < rise["rms_error_deg"]
    assert abs(nnr["rms_input"] - rise["rms_input"]) <= 0.05 * rise["rms_input"]
