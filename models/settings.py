"""The learned parts' run settings, in a module of their own so that a configuration
(:mod:`hybrid_drive.config`) can hold them without loading torch."""

from __future__ import annotations

import math
from dataclasses import dataclass

#: The perception networks: the row-anchor network (default) and the paper's (sec. III-A).
ARCHITECTURES = ("rows", "paper")
#: What the row-anchor network's anchors are trained on: the painted boundaries (read with the
#: navigation map's curvature) or the labels' tangent lines (models/row_anchor_cnn.py).
ANCHOR_KINDS = ("paint", "tangent")
#: Arithmetic of the perception network (auto: bfloat16 where the CPU has its kernels).
PRECISIONS = ("auto", "fp32", "bf16")
#: Plants the LSTM's training drives go round (``plant.model`` values): the kinematic bicycle,
#: the built-in scenarios' plant (docs/lstm.md: a policy trained on the tyre plants too holds
#: them but left the lane in curves on the network's reading).
POLICY_PLANTS = ("kinematic",)
#: Training drives per built-in scenario of the LSTM's data.
POLICY_RUNS = 10


@dataclass(frozen=True)
class PerceptionSettings:
    """Settings of ``--perception cnn`` (rendered cameras through the network).

    Attributes
    ----------
    weights : str or None
        Weights file; None: the committed weights of ``arch``.
    arch : {"rows", "paper"}
        The row-anchor network (default) or the paper's regression network (sec. III-A).
    scene_class, condition : str
        Scenery along the road (:data:`~hybrid_drive.sim.SCENE_CLASSES`,
        :data:`~hybrid_drive.sim.CONDITIONS`).
    noise_sigma : float
        Sensor noise of the renderer [grey levels].
    precision : {"auto", "fp32", "bf16"}
        Arithmetic of the network (auto: bfloat16 where the CPU has its kernels).
    """

    weights: str | None = None
    arch: str = "rows"
    scene_class: str = "highway"
    condition: str = "clear"
    noise_sigma: float = 3.0
    precision: str = "auto"

    def __post_init__(self) -> None:
        from hybrid_drive.sim.scenery import CONDITIONS, SCENE_CLASSES

        for name, allowed in (("arch", ARCHITECTURES), ("scene_class", SCENE_CLASSES),
                              ("condition", CONDITIONS), ("precision", PRECISIONS)):
            if getattr(self, name) not in allowed:
                raise ValueError(f"{name} must be one of {', '.join(allowed)}, "
                                 f"got {getattr(self, name)!r}")
        if not (math.isfinite(self.noise_sigma) and 0 <= self.noise_sigma <= 50):
            raise ValueError(f"noise_sigma must be in [0, 50] grey levels, "
                             f"got {self.noise_sigma!r}")


@dataclass(frozen=True)
class PolicySettings:
    """Settings of the learned policy (``lstm`` and the arbiter's learned side).

    Attributes
    ----------
    weights : str or None
        Weights file of the LSTM policy; None: the committed ones.
    adapt_to_car : bool
        Steer the car as the kinematic bicycle the policy learnt on, through its felt yaw-rate
        gain and steering centre (:class:`~hybrid_drive.models.lstm_policy.LSTMController`).
    """

    weights: str | None = None
    adapt_to_car: bool = True
