"""The one interface of every steering controller.

Every controller (driver model, DeepDriving rule, LQR, linear MPC, NMPC, LSTM, arbiter) is a
:class:`SteeringController`: ``reset(seed)`` before a run, ``step(obs)`` once per control tick.
The built-in ones are registered by name in :mod:`hybrid_drive.registry` (``--controller
NAME``); this module imports nothing but the shared types, so every controller can depend on it
(docs/design.md, "The controller interface").
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

from .types import ControlObservation, SteeringCommand

#: A controller name ``policy:FILE`` runs the policy in FILE, a TorchScript or ONNX file and the
#: JSON beside it (:mod:`hybrid_drive.models.external_policy`); the registry, the arbiter's
#: ``learned`` setting and the metrics recognise it by this prefix.
POLICY_PREFIX = "policy:"


@runtime_checkable
class SteeringController(Protocol):
    """The shape of every steering controller (docs/design.md)."""

    name: str

    def reset(self, seed: int | None = None) -> None:
        """Forget all state; ``seed`` fixes any randomness of the next run."""

    def step(self, obs: ControlObservation) -> SteeringCommand:
        """The steering command for this tick; reads only ``obs``, never the simulator."""
