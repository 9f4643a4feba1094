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
        self._renderer = None
        self._road = None
        self._seed = 0
        self._rng = np.random.default_rng(0)

    def reset(self, seed: int | None = None) -> None:
        """Seed the scenery and the sensor noise."""
        self._seed = 0 if seed is None else int(seed)
        self._rng = np.random.default_rng(self._seed)
        self._renderer = None
        self._road = None

    def _renderer_for(self, scene: Scene):
        from hybrid_drive.sim.render import Renderer
        from hybrid_drive.sim.scenery import make_scenery

        if self._renderer is None or self._road is not scene.road:
            s = self.settings
            scenery = make_scenery(scene.road, s.scene_class, s.condition,
                                   np.random.default_rng(self._seed), traffic=False)
            self._renderer = Renderer(self.rig, scenery, s.noise_sigma)
            self._road = scene.road
        return self._renderer

    def render(self, scene: Scene) -> np.ndarray:
        """The three camera images of ``scene`` (3, H, W, 3) BGR uint8."""
        return self._renderer_for(scene).render(scene, self._rng)

    def perceive(self, scene: Scene) -> Percept:
        """Render the cameras and regress X with the network."""
        return self.model.perceive_images(self.render(scene))
