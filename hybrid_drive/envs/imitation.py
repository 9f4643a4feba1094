"""A steering policy cloned from a controller through the Gymnasium environment
(``hybrid-drive train imitation``): the worked example of an external policy.

DAgger (Ross, Gordon & Bagnell 2011): round 0 records the expert (a registered controller,
the NMPC by default) driving the environment (:class:`~.lane_change.LaneChangeEnv`); each
later round drives with the policy trained so far while the expert, stepped on the same
observations, labels every visited state with its own command; the policy is trained again
on everything recorded. The drives' seeds are 100000 + 1000 k + e (round k, episode e),
apart from the small seeds an evaluation by ``compare`` uses. So the policy learns to
correct from the states its own errors lead to, which plain behaviour cloning never shows
it.

The policy reads the environment's ``map`` observation (the 21 numbers of the cognitive map
C^t, :func:`~hybrid_drive.models.lstm_policy.features`), normalised by the mean and standard
deviation of round 0's maps (saved inside), through an MLP (two hidden layers, tanh) whose
output is scaled to the car's steering limit (so it cannot command beyond it). It is written
as an ONNX file with its JSON (:mod:`hybrid_drive.models.external_policy`):
``--controller policy:FILE`` runs it, alone or behind the arbiter.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from ..controllers import POLICY_PREFIX
from ..models.lstm_policy import N_FEATURES

#: The scenarios of the default training drives: lane keeping, both lane changes, curves.
IMITATION_SCENARIOS = ("paper-a", "paper-c", "paper-f", "curved-highway", "nav-change-left",
                       "nav-change-right", "iso3888-double-lane-change")


@dataclass(frozen=True)
class ImitationSettings:
    """Settings of :func:`train_imitation`.

    Attributes
    ----------
    expert : str
        The registered controller that is cloned.
    scenarios : tuple of str
        Scenarios of the drives.
    episodes : int
        Drives per scenario and round.
    rounds : int
        DAgger rounds after round 0 (the expert's own drives).
    perception : str
        Perception of the drives (``noisy``: the lane filter's estimates from noisy labels).
    hidden : int
        Width of the two hidden layers.
    epochs : int
        Training epochs after each round (Adam, mini-batches of 256).
    seed : int
        Seeds the drives (module docstring), the initial weights and the mini-batches.
    """

    expert: str = "nmpc"
    scenarios: tuple[str, ...] = IMITATION_SCENARIOS
    episodes: int = 2
    rounds: int = 3
    perception: str = "noisy"
    hidden: int = 64
    epochs: int = 30
    seed: int = 0

    def __post_init__(self) -> None:
        if self.expert.startswith("arbiter") or self.expert.startswith(POLICY_PREFIX):
            raise ValueError(f"expert must be a plain registered controller, got "
                             f"{self.expert!r}")
        if not self.scenarios:
            raise ValueError("scenarios must name at least one scenario")
        for name in ("episodes", "hidden", "epochs"):
            if not (isinstance(getattr(self, name), int) and getattr(self, name) >= 1):
                raise ValueError(f"{name} must be an integer >= 1, got {getattr(self, name)!r}")
        if not (isinstance(self.rounds, int) and self.rounds >= 0):
            raise ValueError(f"rounds must be an integer >= 0, got {self.rounds!r}")


class ClonedPolicy(nn.Module):
    """Map (batch, 21) -> steering angle (batch, 1) [rad], within +-``max_steer_rad``."""

    def __init__(self, mean: np.ndarray, std: np.ndarray, max_steer_rad: float,
                 hidden: int = 64) -> None:
        super().__init__()
        self.register_buffer("mean", torch.as_tensor(mean, dtype=torch.float32))
        self.register_buffer("std", torch.as_tensor(std, dtype=torch.float32))
        self.max_steer_rad = float(max_steer_rad)
        self.net = nn.Sequential(nn.Linear(N_FEATURES, hidden), nn.Tanh(),
                                 nn.Linear(hidden, hidden), nn.Tanh(), nn.Linear(hidden, 1))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.max_steer_rad * torch.tanh(self.net((x - self.mean) / self.std))


def _drive(env, expert, policy, seed: int) -> tuple[list, list, dict]:
    """One episode: the expert's labels on every state; the policy drives when given."""
    obs, _ = env.reset(seed=seed)
    expert.reset(env.unwrapped.controller_seed)
    observations, labels, done, info = [], [], False, {}
    while not done:
        label = float(expert.step(env.unwrapped.control_observation).steer)
        observations.append(obs)
        labels.append(label)
        u = label
        if policy is not None:
            with torch.inference_mode():
                u = float(policy(torch.from_numpy(obs[None]))[0, 0])
            sent = getattr(expert, "sent_instead", None)
            if sent is not None:
                sent(u)
        obs, _, terminated, truncated, info = env.step([u])
        done = terminated or truncated
    return observations, labels, info.get("metrics", {})


def _fit(policy: ClonedPolicy, x: np.ndarray, y: np.ndarray, epochs: int,
         rng: np.random.Generator) -> float:
    """Train on all of (x, y); returns the last epoch's RMS error [rad]."""
    opt = torch.optim.Adam(policy.parameters(), lr=1e-3)
    xt, yt = torch.from_numpy(x), torch.from_numpy(y)[:, None]
    last = float("nan")
    for _ in range(epochs):
        order = torch.from_numpy(rng.permutation(len(x)))
        total = 0.0
        for start in range(0, len(x), 256):
            idx = order[start:start + 256]
            loss = torch.mean((policy(xt[idx]) - yt[idx]) ** 2)
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += loss.item() * len(idx)
        last = (total / len(x)) ** 0.5
    return last


def train_imitation(out: Path, settings: ImitationSettings | None = None,
                    progress: bool = True) -> dict:
    """Clone ``settings.expert`` by DAgger and write ``out`` (ONNX, or TorchScript for a
    ``.pt`` suffix) with its JSON; returns the training report (also written beside it as
    ``OUT.report.json``).

    Raises
    ------
    ValueError
        A bad scenario or expert name.
    """
    from tqdm import tqdm

    from ..registry import make_controller
    from .lane_change import LaneChangeEnv
    from .policy_files import write_policy

    settings = settings or ImitationSettings()
    torch.manual_seed(settings.seed)
    rng = np.random.default_rng(settings.seed)
    envs = {name: LaneChangeEnv(name, observation="map", perception=settings.perception)
            for name in settings.scenarios}
    expert = make_controller(settings.expert)
    vehicle = next(iter(envs.values())).vehicle
    t0 = time.perf_counter()
    xs: list = []
    ys: list = []
    policy, rounds = None, []
    total = (settings.rounds + 1) * len(settings.scenarios) * settings.episodes
    bar = tqdm(total=total, desc="imitation drives", unit="drive", disable=not progress)
    for k in range(settings.rounds + 1):
        departures = collisions = 0
        for name, env in envs.items():
            for e in range(settings.episodes):
                seed = 100_000 + settings.seed + 1000 * k + e
                obs, labels, metrics = _drive(env, expert, policy, seed)
                xs.extend(obs)
                ys.extend(labels)
                departures += int(metrics.get("lane_departures", 0))
                collisions += int(metrics.get("collisions", 0))
                bar.update()
        x, y = np.asarray(xs, np.float32), np.asarray(ys, np.float32)
        if policy is None:
            std = x.std(axis=0)
            policy = ClonedPolicy(x.mean(axis=0), np.where(std > 1e-6, std, 1.0),
                                  vehicle.max_steer_rad, settings.hidden)
        rms = _fit(policy.train(), x, y, settings.epochs, rng)
        policy.eval()
        rounds.append({"round": k, "driver": settings.expert if k == 0 else "policy",
                       "samples": len(x), "lane_departures": departures,
                       "collisions": collisions, "train_rms_rad": rms})
    bar.close()
    write_policy(policy, out)
    report = {"settings": asdict(settings), "rounds": rounds,
              "wall_time_s": time.perf_counter() - t0}
    out.with_name(out.name + ".report.json").write_text(json.dumps(report, indent=2) + "\n")
    return report
