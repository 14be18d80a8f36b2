"""Gymnasium environments on the nmes engine (``pip install 'nmes[gym]'``).

Importing this package registers ``nmes/KneeTracking-v0``::

    import gymnasium as gym
    import nmes.gym  # noqa: F401  (registers the ids)

    env = gym.make("nmes/KneeTracking-v0")                       # one leg
    envs = gym.make_vec("nmes/KneeTracking-v0", num_envs=1024,
                        vectorization_mode="vector_entry_point")   # 1024 legs, one batch

Both run the scenario's trial in the compiled engine (:class:`nmes.engine.build.Session`)
with an externally set stimulation amplitude; see :mod:`nmes.gym.knee` and docs/gym.md.
"""

from __future__ import annotations

import gymnasium

from nmes.gym.knee import KneeTrackingEnv, KneeTrackingVectorEnv, TrackingReward

ENV_ID = "nmes/KneeTracking-v0"

__all__ = ["ENV_ID", "KneeTrackingEnv", "KneeTrackingVectorEnv", "TrackingReward"]

if ENV_ID not in gymnasium.registry:
    gymnasium.register(id=ENV_ID, entry_point="nmes.gym.knee:KneeTrackingEnv",
                       vector_entry_point="nmes.gym.knee:KneeTrackingVectorEnv")
