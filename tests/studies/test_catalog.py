"""The studies' catalogue and the published tables are data files: every study in the
catalogue is registered by its chapter's code, and the tables read back as printed."""

import pytest

from nmes.experiments.studies import all_studies, catalog, register
from nmes.experiments.studies.base import published
from nmes.experiments.studies.ch5 import T51_PEAK, T51_RMS, T52, T53


def test_every_catalogued_study_is_registered_in_the_catalogue_order():
    studies = all_studies()
    assert [s.name for s in studies] == list(catalog())
    for s in studies:
        meta = catalog()[s.name]
        assert (s.chapter, s.mirrors, s.title, s.description) == (
            meta["chapter"], meta["mirrors"], meta["title"], meta["description"])
        assert s.title and s.mirrors and s.chapter in (3, 4, 5, 6)


def test_register_refuses_a_name_outside_the_catalogue_and_a_second_registration():
    all_studies()
    with pytest.raises(ValueError, match="not in catalog.toml"):
        register("table-9-9", list, dict)
    with pytest.raises(ValueError, match="registered twice"):
        register("table-3-1", list, dict)


def test_published_tables_read_back_as_printed():
    # Table 5-1 [seed]: 100 ms, PID + CPTR RMS 1.078 / 0.726 deg, peak 1.964 / 2.415;
    # 2 ms PID + CPTR peak link 2 printed as 0.18
    assert T51_RMS[100]["pid_comp"] == (1.078, 0.726)
    assert T51_PEAK[100]["pid_comp"] == (1.964, 2.415)
    assert T51_PEAK[2]["pid_comp"] == (0.179, 0.18)
    assert list(T51_RMS) == [1, 2, 5, 10, 50, 100, 200]
    assert all(list(v) == ["pid", "pid_comp", "pd", "pd_comp"] for v in T51_RMS.values())
    # Table 5-2 in its printed order; Table 5-3 with its -100 % row (Table 5-1's PID/PD)
    assert list(T52) == [0, 10, -10, -50, 50, 100, -75] and T52[-75] == (2.948, 1.331)
    assert list(T53)[:3] == [0, 10, -10] and len(T53) == 15
    assert T53[-100] == (3.182, 5.595, 3.137, 6.605)
    rows = published("table_5_2")
    assert all(isinstance(r["b_change_pct"], int) for r in rows)
    assert all(isinstance(r["rms_link1_deg"], float) for r in rows)
