"""The shared controller base: defaults, redeclared defaults, gain rows, forwarding."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from nmes.controllers.base import LawController, forwarded
from nmes.controllers.baseline import PD
from nmes.controllers.predictor import PDCompensated
from nmes.controllers.rise import Rise
from nmes.errors import ConfigError


def test_defaults_and_redeclared_defaults():
    r = Rise(ks=1.0, beta=2.0, alpha1=3.0, alpha2=4.0, dt=1e-3)
    assert (r.n_out, r.unit, r.needs_acceleration, r.scratch_rows) == (1, "V", False, 0)
    p = PD(kp=1.0, kd=2.0, dt=1e-3)
    assert p.unit == "N m" and p.n_out == 1
    c = PDCompensated(k_b=1.0, alpha=1.0, B=1.0, delay_s=0.01, dt=1e-3)
    assert (c.n_out, c.unit, c.discretisation, c.scratch_rows) == (2, "N m", "explicit", 7)
    assert c.assumed_delay_samples == 10
    with pytest.raises(TypeError):
        Rise(ks=1.0, beta=2.0, alpha1=3.0, alpha2=4.0)  # dt is required


def test_gain_rows_follow_gain_fields_per_channel_and_subject():
    p = PD(kp=np.array([1.0, 2.0]), kd=3.0, bias=np.array([[5.0], [6.0], [7.0]]), dt=1e-3,
           n_out=2)
    G = p.gains(3)
    assert G.shape == (6, 3)
    np.testing.assert_array_equal(G[0:2], [[1.0] * 3, [2.0] * 3])  # kp per channel
    np.testing.assert_array_equal(G[2:4], 3.0)  # kd
    np.testing.assert_array_equal(G[4:6], [[5.0, 6.0, 7.0]] * 2)  # bias per subject


def test_a_gain_of_the_wrong_shape_names_its_field():
    p = PD(kp=np.ones(4), kd=1.0, dt=1e-3)
    with pytest.raises(ConfigError, match=r"^controller\.kp: "):
        p.gains(3)


@dataclass(frozen=True, slots=True, kw_only=True)
class _Wrapper:
    inner: object
    unit = forwarded("inner", "unit")
    dt = forwarded("inner", "dt")


def test_forwarded_reads_the_inner_controller():
    w = _Wrapper(inner=PD(kp=1.0, kd=1.0, dt=2e-3))
    assert (w.unit, w.dt) == ("N m", 2e-3)
    assert issubclass(PD, LawController)
