"""Stable-Baselines3 on the environment: its checker, a PPO run, the export, and the policy
behind the arbiter through the fault grid's policy faults (slow: a short training)."""

import pytest

pytest.importorskip("stable_baselines3")

from stable_baselines3 import PPO  # noqa: E402
from stable_baselines3.common.env_checker import check_env  # noqa: E402

from hybrid_drive.envs import LaneChangeEnv  # noqa: E402
from hybrid_drive.envs.policy_files import sb3_actor, write_policy  # noqa: E402

pytestmark = [pytest.mark.slow,
              pytest.mark.filterwarnings("ignore:.*Box observation space (minimum|maximum)")]


def test_a_ppo_policy_runs_behind_the_arbiter_through_the_policy_faults(tmp_path, drive):
    env = LaneChangeEnv("paper-c", observation="map")
    check_env(env)
    model = PPO("MlpPolicy", env, n_steps=256, batch_size=64, seed=0, device="cpu")
    model.learn(512)
    path = tmp_path / "ppo.onnx"
    write_policy(sb3_actor(model), path)
    for fault in ("", "policy-saturated", "policy-oscillating", "policy-wrong-sign"):
        result = drive("arbiter", "paper-a", 0, fault, arbiter__learned=f"policy:{path}")
        assert result.collisions == 0 and result.lane_departures == 0 and result.completed
