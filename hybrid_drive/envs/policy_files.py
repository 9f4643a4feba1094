"""A policy trained on the environment, written as the file ``--controller policy:FILE`` runs
(:mod:`hybrid_drive.models.external_policy`).

:func:`write_policy` writes any torch module that maps the ``map`` observation (batch, 21) to
the steering angle (batch, 1) as ONNX or TorchScript with its JSON, and loads it back as a
check. :func:`sb3_actor` makes that module of a Stable-Baselines3 model trained on the
environment (PPO, SAC, ...): its deterministic action, clipped to the action space, as SB3's
own ONNX export does it.
"""

from __future__ import annotations

import json
from pathlib import Path

import torch
from torch import nn

from ..models.lstm_policy import N_FEATURES


class _Actor(nn.Module):
    def __init__(self, policy: nn.Module, low: float, high: float) -> None:
        super().__init__()
        self.policy, self.low, self.high = policy, float(low), float(high)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        action = self.policy(x, deterministic=True)
        action = action[0] if isinstance(action, tuple) else action
        return torch.clamp(action, self.low, self.high)


def sb3_actor(model) -> nn.Module:
    """The deterministic actor of a Stable-Baselines3 ``model`` trained on the environment's
    ``map`` observation and ``steer`` action, clipped to its action space.

    Raises
    ------
    ValueError
        A model for another observation or action shape.
    """
    space, obs = model.action_space, model.observation_space
    if tuple(obs.shape) != (N_FEATURES,) or tuple(space.shape) != (1,):
        raise ValueError(f"the model must map the map observation ({N_FEATURES},) to one "
                         f"action, maps {tuple(obs.shape)} to {tuple(space.shape)}")
    return _Actor(model.policy, space.low[0], space.high[0]).eval()


def write_policy(policy: nn.Module, out: Path, action: str = "steer") -> None:
    """Write ``policy`` (``map`` in, ``action`` out) as ONNX (``.onnx``) or TorchScript
    (``.pt``) with the JSON that :mod:`hybrid_drive.models.external_policy` reads, then load
    it back as a check.

    Raises
    ------
    ValueError
        Another suffix, or a file that does not load back.
    """
    from ..models.external_policy import FilePolicy

    out = Path(out)
    example = torch.zeros(1, N_FEATURES)
    out.parent.mkdir(parents=True, exist_ok=True)
    if out.suffix == ".onnx":
        torch.onnx.export(policy, (example,), str(out), input_names=["map"],
                          output_names=["steer"], dynamo=False)
    elif out.suffix == ".pt":
        torch.jit.trace(policy, example).save(str(out))
    else:
        raise ValueError(f"the policy file must end in .onnx or .pt, got {out.name!r}")
    out.with_suffix(".json").write_text(json.dumps({"observation": "map",
                                                    "action": action}) + "\n")
    FilePolicy(out)
