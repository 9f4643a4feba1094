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


@dataclass
class CNNPerception:
    """Rendered cameras through the perception network.

    Attributes
    ----------
    rig : CameraRig
    weights : Path, optional
        Weights file (default: the committed ones of ``arch``); must fit ``rig``.
    arch : {"rows", "paper"}
        Whose committed weights load when ``weights`` is None: the row-anchor network or the
        paper's.
    scene_class, condition : str
        Scenery laid along the scenario's road
        (:data:`~hybrid_drive.sim.scenery.SCENE_CLASSES`,
        :data:`~hybrid_drive.sim.scenery.CONDITIONS`).
    noise_sigma : float
        Sensor noise of the renderer [grey levels].
    precision : {"auto", "fp32", "bf16"}
        Arithmetic of the network
        (:class:`~hybrid_drive.models.perception_cnn.PerceptionModel`; auto: bf16 where the
        CPU has bfloat16 kernels).
    """

    rig: CameraRig = field(default_factory=CameraRig)
    weights: Path | None = None
    arch: str = "rows"
    scene_class: str = "highway"
    condition: str = "clear"
    noise_sigma: float = 3.0
    precision: str = "auto"
    name: str = "cnn"
    #: The simulator renders the cameras for this mode's network (the Perception protocol).
    renders: ClassVar[bool] = True

    def __post_init__(self) -> None:
        from hybrid_drive.sim.scenery import CONDITIONS, SCENE_CLASSES

        if self.scene_class not in SCENE_CLASSES:
            raise ValueError(f"unknown scene class {self.scene_class!r}; choose from "
                             f"{', '.join(SCENE_CLASSES)}")
        if self.condition not in CONDITIONS:
            raise ValueError(f"unknown condition {self.condition!r}; choose from "
                             f"{', '.join(CONDITIONS)}")
        self.model = load_perception(self.weights, self.rig, self.precision, self.arch)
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
            scenery = make_scenery(scene.road, self.scene_class, self.condition,
                                   np.random.default_rng(self._seed), traffic=False)
            self._renderer = Renderer(self.rig, scenery, self.noise_sigma)
            self._road = scene.road
        return self._renderer

    def render(self, scene: Scene) -> np.ndarray:
        """The three camera images of ``scene`` (3, H, W, 3) BGR uint8."""
        return self._renderer_for(scene).render(scene, self._rng)

    def perceive(self, scene: Scene) -> Percept:
        """Render the cameras and regress X with the network."""
        return self.model.perceive_images(self.render(scene))
