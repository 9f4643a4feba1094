"""Gymnasium environments of the closed loop (the optional extra ``.[gym]``).

Importing this package registers ``hybrid_drive/LaneChange-v0``
(:class:`~.lane_change.LaneChangeEnv`)::

    import gymnasium as gym
    import hybrid_drive.envs

    gym.register_envs(hybrid_drive.envs)      # a no-op that shows the import is used
    env = gym.make("hybrid_drive/LaneChange-v0", scenario="paper-c", observation="map")

Gymnasium 1.x has no plugin entry points (they were removed in 1.0), so the import, or the
``"hybrid_drive.envs:hybrid_drive/LaneChange-v0"`` form of the id, is what registers it.
"""

from __future__ import annotations

import gymnasium

from .lane_change import (ACTIONS, OBSERVATIONS, STATE_FEATURES, LaneChangeEnv, RewardWeights)

ENV_ID = "hybrid_drive/LaneChange-v0"

if ENV_ID not in gymnasium.registry:
    gymnasium.register(id=ENV_ID, entry_point="hybrid_drive.envs.lane_change:LaneChangeEnv")

__all__ = ["ACTIONS", "ENV_ID", "OBSERVATIONS", "STATE_FEATURES", "LaneChangeEnv",
           "RewardWeights"]
