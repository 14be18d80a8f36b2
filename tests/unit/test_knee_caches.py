"""The knee plant's caches (packed parameters, rest angle) stay bounded and never hand
out an entry another plant or caller can change."""

import dataclasses

import numpy as np

from nmes.plants import knee
from nmes.plants.knee import KneeParams, KneePlant


def test_rest_angle_cache_is_bounded_and_keyed_by_plant():
    plants = [KneePlant(params=KneeParams(k1=1.0 + 0.01 * i)) for i in range(500)]
    angles = [p.rest_angle(1)[0] for p in plants]
    assert len(knee._REST) <= knee._CACHE_MAX
    # each plant its own angle (a stiffer passive spring rests nearer k3)
    assert len(set(angles)) == len(angles)
    # a hit returns the same value as the bisection itself
    p = plants[-1]
    np.testing.assert_array_equal(p.rest_angle(1), p._rest_angle(1))


def test_rest_angle_is_a_copy():
    p = KneePlant()
    a = p.rest_angle(3)
    a[:] = 99.0
    assert np.all(p.rest_angle(3) < 2.0)


def test_packed_cache_is_bounded():
    base = KneePlant()
    for i in range(100):
        plant = dataclasses.replace(base, params=KneeParams(m=4.0 + 0.001 * i))
        knee._packed_cached(plant, 2)
    assert len(knee._PACKED) <= knee._CACHE_MAX


def test_packed_is_a_copy_of_the_plants_own_packing():
    """``packed`` serves the cache (packing costs about 0.25 ms a simulate()): its values
    are the packing of this plant, and writing into what it returns changes nothing."""
    from nmes.plants import knee_kernel as kk

    p, q = KneePlant(), KneePlant(params=KneeParams(m=5.0))
    a = p.packed(2)
    np.testing.assert_array_equal(a, kk.pack(p.params, p.muscle, 2))
    np.testing.assert_array_equal(q.packed(2), kk.pack(q.params, q.muscle, 2))
    a[:] = 99.0
    np.testing.assert_array_equal(p.packed(2), kk.pack(p.params, p.muscle, 2))
