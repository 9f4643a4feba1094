"""The three-camera rig of the paper (sec. IV-A): pinhole intrinsics, roof-mounted extrinsics.

Conventions
-----------
- Vehicle frame (ISO 8855): origin at the centre of gravity on the ground, x forward, y left,
  z up [m].
- Camera frame: x right, y down, z along the optical axis [m].
- Pixel coordinates: continuous, OpenCV's convention: the centre of pixel (row i, column j) is at
  (x, y) = (j, i); x grows to the right, y downwards.

The paper's cameras are IDS UI-5240CP with 3.5 mm KOWA lenses, 89.0 degrees horizontal and
73.8 degrees vertical field of view, processed at 320x240 (sec. IV-A). Eq. 2 of the paper has one
focal length ``f``, i.e. square pixels; we take ``f`` from the horizontal field of view,
f = 160 / tan(44.5 deg) = 162.8 px, which gives 72.8 degrees vertically (the stated 73.8 degrees
would be f_y = 160.0 px, 2 % less). The principal point is the image centre (159.5, 119.5).

The paper does not give the mounting. Our rig (documented choice): all three cameras on the roof
at H = 1.80 m, 0.5 m ahead of the centre of gravity, the middle one on the centre line, the side
ones 0.5 m to each side and yawed 15 degrees outwards so that each "monitors a corresponding lane"
(the left / right lane centre, 3.5 m aside, is at the image centre about 11 m ahead). Pitch is 0
(the paper: "the pitch angle of the camera is approximate to 0", sec. V-A-1); a small pitch is
supported (the geometry levels the image first), roll is not modelled.
"""

from __future__ import annotations

import functools
import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

#: Names of the three views, in the order used everywhere (labels, images, arrays).
VIEWS = ("left", "middle", "right")
#: Lane each view looks at, relative to the ego lane (+1 = the lane to the left).
VIEW_LANE_OFFSET = {"left": 1, "middle": 0, "right": -1}

PAPER_HFOV_DEG = 89.0
PAPER_VFOV_DEG = 73.8


def _require(cond: bool, message: str) -> None:
    if not cond:
        raise ValueError(message)


def _finite(value) -> bool:
    return (isinstance(value, (int, float)) and not isinstance(value, bool)
            and math.isfinite(value))


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics with square pixels (paper eq. 2 uses one focal length).

    Attributes
    ----------
    width, height : int
        Image size [px] (the paper processes 320x240).
    f : float
        Focal length [px], > 0.
    cx, cy : float
        Principal point [px]: column and row. The paper's eq. 2 calls the row ``u_0`` and the
        column ``v_0``.
    """

    width: int = 320
    height: int = 240
    f: float = 160.0 / math.tan(math.radians(PAPER_HFOV_DEG / 2))
    cx: float = 159.5
    cy: float = 119.5

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            value = getattr(self, name)
            _require(isinstance(value, int) and not isinstance(value, bool) and 16 <= value <= 4096,
                     f"intrinsics {name} must be an integer in [16, 4096] px, got {value!r}")
        _require(_finite(self.f) and self.f > 0,
                 f"intrinsics f (focal length) must be a positive number of pixels, got {self.f!r}")
        _require(_finite(self.cx) and 0 <= self.cx <= self.width - 1,
                 f"intrinsics cx must lie inside the image [0, {self.width - 1}], got {self.cx!r}")
        _require(_finite(self.cy) and 0 <= self.cy <= self.height - 1,
                 f"intrinsics cy must lie inside the image [0, {self.height - 1}], got {self.cy!r}")

    @property
    def matrix(self) -> np.ndarray:
        """The 3x3 camera matrix K."""
        return np.array([[self.f, 0.0, self.cx], [0.0, self.f, self.cy], [0.0, 0.0, 1.0]])

    @property
    def fov_deg(self) -> tuple[float, float]:
        """Horizontal and vertical field of view [deg]."""
        return (2 * math.degrees(math.atan(0.5 * self.width / self.f)),
                2 * math.degrees(math.atan(0.5 * self.height / self.f)))


@dataclass(frozen=True)
class Extrinsics:
    """Mounting of one camera on the vehicle.

    Attributes
    ----------
    x_m : float
        Longitudinal position ahead of the centre of gravity [m].
    y_m : float
        Lateral position, positive left [m].
    height_m : float
        Height of the optical centre above the ground, H in eq. 2 [m], > 0.
    yaw_rad : float
        Yaw of the optical axis from the vehicle's x axis, positive left [rad], |yaw| < 60 deg.
    pitch_rad : float
        Pitch of the optical axis, positive looking down [rad], |pitch| < 20 deg ("close to 0").
    """

    x_m: float = 0.5
    y_m: float = 0.0
    height_m: float = 1.8
    yaw_rad: float = 0.0
    pitch_rad: float = 0.0

    def __post_init__(self) -> None:
        for name in ("x_m", "y_m"):
            value = getattr(self, name)
            _require(_finite(value) and abs(value) <= 10,
                     f"extrinsics {name} must be a finite position within 10 m, got {value!r}")
        _require(_finite(self.height_m) and 0.2 <= self.height_m <= 5,
                 f"extrinsics height_m must be in [0.2, 5] m above the ground, "
                 f"got {self.height_m!r}")
        _require(_finite(self.yaw_rad) and abs(self.yaw_rad) < math.radians(60),
                 f"extrinsics yaw_rad must be within +-60 deg, got {self.yaw_rad!r}")
        _require(_finite(self.pitch_rad) and abs(self.pitch_rad) < math.radians(20),
                 f"extrinsics pitch_rad must be within +-20 deg (close to 0), "
                 f"got {self.pitch_rad!r}")


@dataclass(frozen=True)
class Camera:
    """One calibrated camera: intrinsics and extrinsics.

    Attributes
    ----------
    intrinsics : Intrinsics
    extrinsics : Extrinsics
    """

    intrinsics: Intrinsics = field(default_factory=Intrinsics)
    extrinsics: Extrinsics = field(default_factory=Extrinsics)

    # --- frames ---------------------------------------------------------------------------
    @functools.cached_property
    def rotation(self) -> np.ndarray:
        """3x3 rotation from vehicle axes to camera axes (x right, y down, z optical axis)."""
        e = self.extrinsics
        c, s = math.cos(e.yaw_rad), math.sin(e.yaw_rad)
        cp, sp = math.cos(e.pitch_rad), math.sin(e.pitch_rad)
        # levelled camera: right = (s, -c, 0), down = (0, 0, -1), forward = (c, s, 0);
        # then the pitch turns the optical axis down about the camera's x axis
        right, down, forward = np.array([s, -c, 0.0]), np.array([0.0, 0.0, -1.0]), np.array(
            [c, s, 0.0])
        return np.stack([right, -sp * forward + cp * down, cp * forward + sp * down])

    @functools.cached_property
    def projection(self) -> np.ndarray:
        """3x4 projection matrix P = K [R | t] of vehicle-frame points (homogeneous)."""
        e = self.extrinsics
        rot = self.rotation
        t = -rot @ np.array([e.x_m, e.y_m, e.height_m])
        return self.intrinsics.matrix @ np.column_stack([rot, t])

    @functools.cached_property
    def projection_rows(self) -> tuple[tuple[float, ...], ...]:
        """:attr:`projection` as nested tuples of floats, for fast scalar projection."""
        return tuple(tuple(float(v) for v in row) for row in self.projection)

    @functools.cached_property
    def near_ground_m(self) -> float:
        """Forward distance at which the ground becomes visible (bottom image row) [m]."""
        return self.ground_depth_of_row(self.intrinsics.height - 1.0)

    def vehicle_to_camera(self, points: np.ndarray) -> np.ndarray:
        """Vehicle-frame points (..., 3) [m] to camera-frame points (..., 3) [m]."""
        e = self.extrinsics
        p = np.asarray(points, dtype=float) - np.array([e.x_m, e.y_m, e.height_m])
        return p @ self.rotation.T

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Project vehicle-frame points (..., 3) to pixels.

        Returns
        -------
        u, v : numpy.ndarray
            Pixel column and row [px] (meaningless where ``depth <= 0``).
        depth : numpy.ndarray
            Depth along the optical axis [m].
        """
        p = self.projection
        pts = np.asarray(points, dtype=float)
        uvw = pts @ p[:, :3].T + p[:, 3]
        z = uvw[..., 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            return uvw[..., 0] / z, uvw[..., 1] / z, z

    @functools.cached_property
    def levelling(self) -> np.ndarray:
        """Homography from this camera's pixels to those of the same camera with pitch 0."""
        k = self.intrinsics.matrix
        cp, sp = math.cos(self.extrinsics.pitch_rad), math.sin(self.extrinsics.pitch_rad)
        # camera (pitched) -> levelled camera: the inverse of the pitch rotation
        rot = np.array([[1.0, 0.0, 0.0], [0.0, cp, sp], [0.0, -sp, cp]])
        return k @ rot @ np.linalg.inv(k)

    @property
    def horizon_row(self) -> float:
        """Image row of the horizon of flat ground [px]."""
        k, e = self.intrinsics, self.extrinsics
        return k.cy - k.f * math.tan(e.pitch_rad)

    def ground_depth_of_row(self, row: float) -> float:
        """Forward distance from the camera to the flat ground seen at image ``row`` [m].

        Measured horizontally along the optical axis' heading; ``inf`` at or above the horizon.
        """
        k, e = self.intrinsics, self.extrinsics
        t = (row - k.cy) / k.f
        cp, sp = math.cos(e.pitch_rad), math.sin(e.pitch_rad)
        down = t * cp + sp
        return e.height_m * (cp - t * sp) / down if down > 0 else math.inf


@dataclass(frozen=True)
class CameraRig:
    """The three cameras (left, middle, right), serialisable to JSON.

    Attributes
    ----------
    left, middle, right : Camera
    """

    left: Camera = field(default_factory=lambda: Camera(
        extrinsics=Extrinsics(y_m=0.5, yaw_rad=math.radians(15.0))))
    middle: Camera = field(default_factory=Camera)
    right: Camera = field(default_factory=lambda: Camera(
        extrinsics=Extrinsics(y_m=-0.5, yaw_rad=math.radians(-15.0))))

    def __post_init__(self) -> None:
        sizes = {(c.intrinsics.width, c.intrinsics.height) for c in self.cameras}
        _require(len(sizes) == 1, f"the three cameras must share one image size, got {sizes}")

    @property
    def cameras(self) -> tuple[Camera, Camera, Camera]:
        """The cameras in :data:`VIEWS` order."""
        return (self.left, self.middle, self.right)

    @property
    def image_size(self) -> tuple[int, int]:
        """(width, height) of every image [px]."""
        return self.middle.intrinsics.width, self.middle.intrinsics.height

    def to_dict(self) -> dict:
        """Plain-data form (the ``calibration`` of a data set)."""
        return {view: asdict(cam) for view, cam in zip(VIEWS, self.cameras)}

    @classmethod
    def from_dict(cls, data: dict) -> "CameraRig":
        """Inverse of :meth:`to_dict`; raises ``ValueError`` naming the offending entry."""
        if not isinstance(data, dict):
            raise ValueError(f"calibration must be a mapping of {VIEWS}, got {type(data).__name__}")
        missing = [v for v in VIEWS if v not in data]
        if missing:
            raise ValueError(f"calibration lacks the camera(s) {missing}")
        cams = {}
        for view in VIEWS:
            entry = data[view]
            try:
                cams[view] = Camera(Intrinsics(**entry["intrinsics"]),
                                    Extrinsics(**entry["extrinsics"]))
            except (KeyError, TypeError) as exc:
                raise ValueError(f"calibration of the {view} camera is malformed: {exc}") from None
            except ValueError as exc:
                raise ValueError(f"calibration of the {view} camera: {exc}") from None
        return cls(**cams)

    def save(self, path: Path) -> None:
        """Write the calibration as JSON."""
        Path(path).write_text(json.dumps(self.to_dict(), indent=2) + "\n")

    @classmethod
    def load(cls, path: Path) -> "CameraRig":
        """Read a calibration written by :meth:`save`; ``ValueError`` if it makes no sense."""
        try:
            data = json.loads(Path(path).read_text())
        except json.JSONDecodeError as exc:
            raise ValueError(f"calibration {path} is not valid JSON: {exc}") from None
        return cls.from_dict(data)
