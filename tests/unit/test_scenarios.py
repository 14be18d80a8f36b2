import pytest

from nmes.controllers.base import check_controller
from nmes.experiments.registry import build, get_scenario, list_scenarios
from nmes.plants.base import check_plant

NAMES = [r["name"] for r in list_scenarios()]


@pytest.mark.parametrize("name", NAMES)
def test_every_builtin_scenario_validates_builds_and_conforms(name):
    sc = get_scenario(name)
    assert sc.mirrors, "every scenario says what it mirrors"
    built = build(sc)
    assert check_plant(built.plant)
    assert check_controller(built.controller)
    assert built.reference.sample(0.0).shape == (5, built.plant.n_q)


def test_overrides_are_validated_like_the_file():
    sc = get_scenario("rise-dual-period", ["controller.ks=20", "sim.duration_s=5"])
    assert sc.controller.ks == 20.0 and sc.sim.duration_s == 5.0
    assert get_scenario("rise-dual-period").controller.ks == 6.0  # the file is untouched


def test_extends_inherits_the_base_and_replaces_sections_of_another_kind():
    sc = get_scenario("rise-steps-load")
    assert sc.controller.kind == "rise" and sc.reference.kind == "steps"
    assert sc.plant.load_change_kg == 4.5 and sc.sim.duration_s == 40.0


def test_config_error_survives_a_process_boundary():
    # Worker processes (reproduce --jobs, dask) send errors back pickled.
    import pickle

    from nmes.errors import ConfigError

    e = pickle.loads(pickle.dumps(ConfigError("reference.blend_s", "must be > 0")))
    assert isinstance(e, ConfigError)
    assert (e.field, str(e)) == ("reference.blend_s", "reference.blend_s: must be > 0")
