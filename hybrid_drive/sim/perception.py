"""Perception modes: what the three cameras report, as the paper's X per view.

Every mode delivers a :class:`~hybrid_drive.geometry.Percept` (X = [p_lt, p_lb, p_rt, p_rb, p_o]
per view, eq. 1) and the same geometry (eq. 2-6, :func:`~hybrid_drive.geometry.basic_cognitive_map`)
turns it into the cognitive map, so the CNN can take the place of these modes unchanged:

- ``state``: no cameras; the cognitive map straight from the car's Frenet state
  (:func:`lane_view`), the reference of the geometry tests and the fastest mode;
- ``truth``: the exact labels of the scene (:func:`~hybrid_drive.sim.labels.exact_labels`);
- ``noisy``: the exact labels through a seeded error model (:class:`NoiseModel`): Gaussian pixel
  noise, whole-camera dropouts, missed obstacles and occasional outliers on the boundary points.

"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import ClassVar, Protocol

import numpy as np

from .._checks import require_non_negative, require_positive
from ..camera import CameraRig
from ..geometry import LaneView, Percept
from ..vehicle_params import VehicleParams
from .labels import LabelSettings, exact_labels
from .road import Road
from .scene import Scene, SceneVehicle

NAN = math.nan
INF = math.inf


class Perception(Protocol):
    """A perception mode: the paper's X for the three views of a scene.

    ``perceive`` returns a :class:`~hybrid_drive.geometry.Percept`, which the simulator passes
    through eq. 2-6; only the camera-less ``state`` mode returns the
    :class:`~hybrid_drive.geometry.LaneView` itself.
    """

    name: str
    rig: CameraRig
    #: True for a mode that renders the cameras' images (``render(scene)``) for its network
    #: (``model``, whose ``perceive_images`` the car-side pipeline calls), as ``cnn`` does;
    #: False for the label modes, whose ``perceive`` gives the reading itself.
    renders: bool

    def reset(self, seed: int | None = None) -> None:
        """Start a run; ``seed`` seeds the mode's randomness."""

    def perceive(self, scene: Scene) -> Percept | LaneView:
        """The percept of one tick."""


@dataclass
class StatePerception:
    """The cognitive map straight from the car's Frenet state, no cameras (``state``).

    The reference the geometry is tested against, and the fastest mode (for sweeps and
    training data at the level of the cognitive map).

    Attributes
    ----------
    vehicle : VehicleParams
        The car, for the distances from its centre of gravity to its bumpers.
    rig : CameraRig
        Unused by this mode; kept so that every mode names its calibration.
    """

    vehicle: VehicleParams = field(default_factory=VehicleParams)
    rig: CameraRig = field(default_factory=CameraRig)
    name: str = "state"
    renders: ClassVar[bool] = False

    def __post_init__(self) -> None:
        half, offset = 0.5 * self.vehicle.length_m, self.vehicle.footprint_offset_m
        self.front_m, self.rear_m = half + offset, half - offset

    def reset(self, seed: int | None = None) -> None:
        """Nothing to reset: the mode is deterministic."""

    def perceive(self, scene: Scene) -> LaneView:
        """The state-level :class:`LaneView` of ``scene``."""
        return lane_view(scene.road, scene.s, scene.d, scene.heading, self.front_m, self.rear_m,
                         scene.vehicles)


@dataclass
class TruthPerception:
    """Exact labels from the scene (``--perception truth``).

    Attributes
    ----------
    rig : CameraRig
    labels : LabelSettings
    """

    rig: CameraRig = field(default_factory=CameraRig)
    labels: LabelSettings = field(default_factory=LabelSettings)
    name: str = "truth"
    renders: ClassVar[bool] = False

    def reset(self, seed: int | None = None) -> None:
        """Nothing to reset: the mode is deterministic."""

    def perceive(self, scene: Scene) -> Percept:
        """The exact labels of ``scene``."""
        return exact_labels(scene, self.rig, self.labels)


@dataclass(frozen=True)
class NoiseModel:
    """The error model of ``--perception noisy`` (documented choice; per tick, per camera).

    Attributes
    ----------
    line_sigma_px : float
        Standard deviation of the Gaussian noise on p_lt, p_lb, p_rt, p_rb [px].
    obstacle_sigma_px : float
        Standard deviation of the Gaussian noise on p_o [px] (near the horizon a fraction of
        a pixel is metres: at 50 m one pixel is about 8.5 m with the default rig).
    dropout_probability : float
        Chance that a camera delivers nothing in a tick (all of its X NaN).
    miss_probability : float
        Chance that a present obstacle is not detected (reported as "no obstacle").
    outlier_probability : float
        Chance that a boundary point is replaced by an outlier.
    outlier_px : float
        Outliers lie uniformly within this distance of the true point [px].

    Notes
    -----
    The obstacle row gets noise and misses but no outliers: phantom obstacles are the ``wrong``
    fault's (:mod:`hybrid_drive.faults`), which the pipeline's obstacle confirmation
    (:mod:`hybrid_drive.tracking`) meets.
    """

    line_sigma_px: float = 3.0
    obstacle_sigma_px: float = 0.2
    dropout_probability: float = 0.02
    miss_probability: float = 0.02
    outlier_probability: float = 0.01
    outlier_px: float = 60.0

    def __post_init__(self) -> None:
        require_positive(self, ("outlier_px",), "noise ")
        require_non_negative(self, ("line_sigma_px", "obstacle_sigma_px"), "noise ")
        for name in ("dropout_probability", "miss_probability", "outlier_probability"):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0 <= value <= 1):
                raise ValueError(f"noise {name} must be in [0, 1], got {value!r}")

    def apply(self, percept: Percept, rig: CameraRig, rng: np.random.Generator) -> Percept:
        """A noisy copy of an exact ``percept``."""
        x = percept.x.copy()
        obstacle = percept.obstacle.copy()
        lines = x[:, :4]
        lines += rng.normal(0.0, self.line_sigma_px, lines.shape)
        outliers = rng.random(lines.shape) < self.outlier_probability
        lines[outliers] += rng.uniform(-self.outlier_px, self.outlier_px, int(outliers.sum()))
        missed = obstacle & (rng.random(3) < self.miss_probability)
        horizon = np.array([cam.horizon_row for cam in rig.cameras])
        bottom = rig.image_size[1] - 1.0
        noisy_row = np.clip(x[:, 4] + rng.normal(0.0, self.obstacle_sigma_px, 3),
                            horizon + 1e-3, bottom)
        x[:, 4] = np.where(obstacle & ~missed, noisy_row, horizon)
        obstacle &= ~missed
        dropped = percept.lane & (rng.random(3) < self.dropout_probability)
        x[dropped] = np.nan
        return Percept(x, percept.lane, obstacle)


@dataclass
class NoisyPerception:
    """Exact labels through :class:`NoiseModel` (``--perception noisy``).

    Attributes
    ----------
    rig : CameraRig
    noise : NoiseModel
    labels : LabelSettings
    """

    rig: CameraRig = field(default_factory=CameraRig)
    noise: NoiseModel = field(default_factory=NoiseModel)
    labels: LabelSettings = field(default_factory=LabelSettings)
    name: str = "noisy"
    renders: ClassVar[bool] = False

    def __post_init__(self) -> None:
        self._rng = np.random.default_rng(0)

    def reset(self, seed: int | None = None) -> None:
        """Seed the error model."""
        self._rng = np.random.default_rng(seed)

    def perceive(self, scene: Scene) -> Percept:
        """Exact labels of ``scene`` with errors drawn from the noise model."""
        return self.noise.apply(exact_labels(scene, self.rig, self.labels), self.rig, self._rng)


def free_distance(lane: int, s: float, front: float, rear: float, lanes: int,
                  vehicles: Sequence[SceneVehicle]) -> float:
    """Gap from the car's front to the nearest vehicle in ``lane`` [m].

    Parameters
    ----------
    lane : int
        Lane to look into.
    s : float
        Arc length of the car's centre [m].
    front, rear : float
        Distance from the car's centre to its front and rear bumper [m].
    lanes : int
        Number of lanes of the road (a lane outside ``[0, lanes)`` gives 0).
    vehicles : sequence of SceneVehicle
        The scene's vehicles (obstacles of their lanes).

    Returns
    -------
    float
        ``inf`` when nothing is ahead; 0 when an obstacle overlaps the car lengthwise.
    """
    if lane < 0 or lane >= lanes:
        return 0.0
    best = INF
    for veh in vehicles:
        if veh.lane != lane:
            continue
        half = 0.5 * veh.length_m
        if veh.s + half < s - rear:
            continue  # fully behind the car: the cameras look forward
        best = min(best, max(0.0, veh.s - half - (s + front)))
    return best


def lane_view(road: Road, s: float, d: float, heading: float, front: float, rear: float,
              vehicles: Sequence[SceneVehicle]) -> LaneView:
    """The state-level reference :class:`LaneView` for a car at Frenet (s, d).

    Parameters
    ----------
    road : Road
    s, d : float
        Frenet coordinates of the car's centre [m].
    heading : float
        Heading of the car relative to the road [rad].
    front, rear : float
        Distance from the centre to the front and rear bumper [m].
    vehicles : sequence of SceneVehicle
    """
    w, lanes = road.lane_width, road.lanes
    k = min(max(int(math.floor(d / w)), 0), lanes - 1)
    right = k * w - d
    left = right + w
    has_left, has_right = k + 1 < lanes, k > 0
    return LaneView(
        d_m_left=left, d_m_right=right,
        d_l_left=left + w if has_left else NAN, d_l_right=left if has_left else NAN,
        d_r_left=right if has_right else NAN, d_r_right=right - w if has_right else NAN,
        heading=heading, o_c=free_distance(k, s, front, rear, lanes, vehicles),
        o_l=free_distance(k + 1, s, front, rear, lanes, vehicles),
        o_r=free_distance(k - 1, s, front, rear, lanes, vehicles))
