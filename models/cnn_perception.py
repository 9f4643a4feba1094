"""``--perception cnn``: the three cameras rendered every tick and read by the perception CNN.

The closed loop of the paper's Algorithm 1 with the network in it: the renderer
(:class:`~hybrid_drive.sim.render.Renderer`) draws the scene from the three cameras, the
network regresses X per view (:class:`~hybrid_drive.models.perception_cnn.PerceptionModel`),
and the simulator passes the percept through eq. 2-6 like every other mode.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar

import numpy as np

from hybrid_drive.camera import CameraRig
from hybrid_drive.geometry import Percept
from hybrid_drive.sim.render import SceneCameras
from hybrid_drive.sim.scene import Scene

from .perception_cnn import load_perception
from .settings import PerceptionSettings


@dataclass
class CNNPerception:
    """Rendered cameras through the perception network (``--perception cnn``).

    Attributes
    ----------
    rig : CameraRig
        Must fit the weights.
    settings : PerceptionSettings
        The weights (default: the committed ones of ``arch``), the scenery laid along the
        scenario's road, the renderer's sensor noise and the network's arithmetic
        (:class:`~hybrid_drive.models.perception_cnn.PerceptionModel`).
    """

    rig: CameraRig = field(default_factory=CameraRig)
    settings: PerceptionSettings = field(default_factory=PerceptionSettings)
    name: str = "cnn"
    #: The simulator renders the cameras for this mode's network (the Perception protocol).
    renders: ClassVar[bool] = True

    def __post_init__(self) -> None:
        s = self.settings
        weights = None if s.weights is None else Path(s.weights)
        self.model = load_perception(weights, self.rig, s.precision, s.arch)
        self._cameras = SceneCameras(self.rig, s.scene_class, s.condition, s.noise_sigma)

    def reset(self, seed: int | None = None) -> None:
        """Seed the scenery and the sensor noise."""
        self._cameras.reset(seed)

    def render(self, scene: Scene) -> np.ndarray:
        """The three camera images of ``scene`` (3, H, W, 3) BGR uint8."""
        return self._cameras.render(scene)

    def perceive(self, scene: Scene) -> Percept:
        """Render the cameras and regress X with the network (given the navigation map's
        curvature at the car, as the controllers are)."""
        kappa = scene.road.sample_curvature(scene.hint) if scene.hint >= 0 else \
            scene.road.curvature_at(scene.s)
        return self.model.perceive_images(self.render(scene), float(kappa))
