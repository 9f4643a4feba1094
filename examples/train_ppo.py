"""Train a PPO policy (Stable-Baselines3) on the Gymnasium environment and write it as the
file ``--controller policy:FILE`` runs (docs/gymnasium.md, "Stable-Baselines3").

    python examples/train_ppo.py --out ppo.onnx --steps 100000
    hybrid-drive compare --scenarios paper-a paper-c --controllers policy:ppo.onnx nmpc --out cmp

Needs the ``.[peers]`` extra (stable-baselines3). The scenarios are driven side by side in a
vector environment, one each, on noisy labels through the lane filter, with the default
reward; PPO's default hyperparameters.
"""

import argparse
from pathlib import Path

from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import DummyVecEnv
from tqdm import tqdm

from hybrid_drive.envs import LaneChangeEnv
from hybrid_drive.envs.policy_files import sb3_actor, write_policy

SCENARIOS = ("paper-a", "paper-c", "paper-f", "curved-highway")


class Progress(BaseCallback):
    """A tqdm bar over the environment steps."""

    def __init__(self, total: int) -> None:
        super().__init__()
        self.bar = tqdm(total=total, desc="PPO steps", unit="step")

    def _on_step(self) -> bool:
        self.bar.update(self.training_env.num_envs)
        return True

    def _on_training_end(self) -> None:
        self.bar.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True, help="policy file (.onnx or .pt)")
    parser.add_argument("--steps", type=int, default=100_000, help="environment steps")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    envs = DummyVecEnv([lambda name=name: LaneChangeEnv(name, perception="noisy")
                        for name in SCENARIOS])
    envs.seed(args.seed)
    model = PPO("MlpPolicy", envs, seed=args.seed, device="cpu")
    rollout = model.n_steps * envs.num_envs  # PPO collects whole rollouts
    model.learn(args.steps, callback=Progress(-(-args.steps // rollout) * rollout))
    write_policy(sb3_actor(model), args.out)
    print(f"wrote {args.out} and {args.out.with_suffix('.json')} after {args.steps} steps")


if __name__ == "__main__":
    main()
