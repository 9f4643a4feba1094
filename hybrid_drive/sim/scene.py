"""A snapshot of the simulated world as the cameras see it: road, car pose, other vehicles.

Both the exact labels (:mod:`hybrid_drive.sim.labels`) and the renderer
(:mod:`hybrid_drive.sim.render`) read a :class:`Scene`; vehicles in a lane are obstacles of that
lane (labelled), vehicles off the road (parked cars) are scenery.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .obstacles import Obstacle
from .road import Road


@dataclass(frozen=True, slots=True)
class SceneVehicle:
    """A box-shaped vehicle standing on the road surface.

    Attributes
    ----------
    s, d : float
        Frenet position of its centre [m].
    length_m, width_m, height_m : float
        Size [m].
    colour : tuple of int
        Body colour (B, G, R).
    lane : int
        Lane it occupies (an obstacle of that lane), or -1 when off the road (scenery).
    """

    s: float
    d: float
    length_m: float = 4.5
    width_m: float = 1.8
    height_m: float = 1.5
    colour: tuple = (90, 90, 160)
    lane: int = -1


@dataclass(frozen=True)
class Scene:
    """What the cameras see at one moment.

    Attributes
    ----------
    road : Road
    x, y, yaw : float
        World pose of the car's centre of gravity [m, m, rad].
    s, d, heading : float
        Its Frenet position [m] and heading relative to the road [rad].
    hint : int
        Road sample index of the car (from :meth:`Road.to_frenet`), for fast projections.
    vehicles : tuple of SceneVehicle
    """

    road: Road
    x: float
    y: float
    yaw: float
    s: float
    d: float
    heading: float
    hint: int = -1
    vehicles: tuple = field(default_factory=tuple)

    @classmethod
    def at(cls, road: Road, s: float, d: float, heading: float = 0.0,
           vehicles: tuple = ()) -> "Scene":
        """The scene with the car at Frenet (s, d) and ``heading`` relative to the road."""
        x, y = road.to_cartesian(s, d)
        yaw = float(road.heading_at(s)) + heading
        _, _, _, hint = road.to_frenet(float(x), float(y))
        return cls(road, float(x), float(y), yaw, s, d, heading, hint, tuple(vehicles))

    def world_to_vehicle(self, xw, yw, zw=0.0) -> np.ndarray:
        """World points to the vehicle frame (x forward, y left, z up) [m], shape (..., 3)."""
        xw, yw = np.asarray(xw, dtype=float), np.asarray(yw, dtype=float)
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        dx, dy = xw - self.x, yw - self.y
        z = np.broadcast_to(np.asarray(zw, dtype=float), dx.shape)
        return np.stack([c * dx + s * dy, -s * dx + c * dy, z], axis=-1)

    def frenet_to_vehicle(self, s, d, z=0.0) -> np.ndarray:
        """Frenet points (on or above the road) to the vehicle frame [m], shape (..., 3)."""
        xw, yw = self.road.to_cartesian(s, d)
        return self.world_to_vehicle(xw, yw, z)


def obstacle_vehicles(obstacles: list[Obstacle], road: Road) -> tuple[SceneVehicle, ...]:
    """The revealed obstacles of a run as scene vehicles in their lanes."""
    return tuple(SceneVehicle(ob.s, road.lane_centre_d(ob.spec.lane), ob.spec.length_m,
                              ob.spec.width_m, lane=ob.spec.lane)
                 for ob in obstacles if ob.revealed)
