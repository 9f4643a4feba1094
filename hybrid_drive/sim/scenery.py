"""Scene classes and conditions of the paper's tables, and the scenery laid along a road for them.

Scene classes (the traffic scenes of the free-space and lane-boundary tables, sec. V-A-2):

- ``highway``: grass verges, clean markings, little else;
- ``moderate_urban``: buildings behind a pavement, a few parked cars and poles, slightly worn
  markings;
- ``heavy_urban``: dense buildings, many parked cars and poles, other traffic in the lanes that
  hides the markings, worn markings with gaps.

Conditions (the tables' illumination and weather rows): ``clear``, ``illumination`` (complex
illumination: cast shadows across the road and sun glare), ``cloudy``, ``rain``, ``snow``,
``night`` (headlight fall-off, low contrast, sensor noise) and ``fog`` (RVD's "foggy", sec. IV-B).

The scenery is fixed in the world (drawn once per road from a seed), so consecutive frames of a
drive show the same buildings and shadows.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .road import Road
from .scene import SceneVehicle

SCENE_CLASSES = ("highway", "moderate_urban", "heavy_urban")
CONDITIONS = ("clear", "illumination", "cloudy", "rain", "snow", "night", "fog")

#: Per scene class: buildings per 100 m per side, parked cars per 100 m per side, poles per
#: 100 m per side, traffic vehicles per 100 m per lane, marking wear (0 new .. 1 gone), the share
#: of dashes missing.
_CLASS_DENSITY = {
    "highway": (0.0, 0.0, 1.0, 0.15, 0.0, 0.0),
    "moderate_urban": (3.0, 2.0, 3.0, 0.3, 0.25, 0.05),
    "heavy_urban": (6.0, 6.0, 5.0, 0.8, 0.5, 0.2),
}

_BODY_COLOURS = ((40, 40, 40), (200, 200, 200), (60, 60, 150), (140, 90, 40), (30, 30, 90),
                 (170, 170, 160), (50, 110, 160), (90, 60, 60))


@dataclass(frozen=True)
class Scenery:
    """World-fixed scenery along a road.

    Attributes
    ----------
    scene_class, condition : str
        One of :data:`SCENE_CLASSES` and :data:`CONDITIONS`.
    buildings : numpy.ndarray
        (N, 5) rows of (s_start, s_end, d of the facade, height, grey level) [m, m, m, m, 0-255].
    poles : numpy.ndarray
        (M, 3) rows of (s, d, height) [m].
    shadows : numpy.ndarray
        (K, 4) ground quads cast across the road: (s_start, s_end, d_start, d_end) [m].
    parked : tuple of SceneVehicle
        Cars off the road (scenery, never labelled).
    traffic : tuple of SceneVehicle
        Vehicles in the lanes (obstacles of their lanes, labelled).
    marking_wear : float
        0 (fresh paint) .. 1 (invisible).
    missing_dash_fraction : float
        Share of dashes worn away completely.
    sun_azimuth : float
        World direction of the sun, for glare [rad].
    """

    scene_class: str
    condition: str
    buildings: np.ndarray = field(default_factory=lambda: np.zeros((0, 5)))
    poles: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    shadows: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    parked: tuple = ()
    traffic: tuple = ()
    marking_wear: float = 0.0
    missing_dash_fraction: float = 0.0
    sun_azimuth: float = 0.0


def _count(rate_per_100m: float, length: float, rng: np.random.Generator) -> int:
    return int(rng.poisson(rate_per_100m * length / 100.0)) if rate_per_100m > 0 else 0


def make_scenery(road: Road, scene_class: str, condition: str, rng: np.random.Generator,
                 traffic: bool = True, keep_clear: tuple[float, float] | None = None) -> Scenery:
    """Lay the scenery of ``scene_class`` along ``road``.

    Parameters
    ----------
    road : Road
    scene_class, condition : str
    rng : numpy.random.Generator
    traffic : bool
        Put other vehicles into the lanes (heavy urban's occluding traffic).
    keep_clear : (float, float), optional
        Stations (s_start, s_end) kept free of traffic, e.g. around the ego car's start [m].
    """
    if scene_class not in SCENE_CLASSES:
        raise ValueError(f"scene class must be one of {SCENE_CLASSES}, got {scene_class!r}")
    if condition not in CONDITIONS:
        raise ValueError(f"condition must be one of {CONDITIONS}, got {condition!r}")
    b_rate, p_rate, pole_rate, t_rate, wear, missing = _CLASS_DENSITY[scene_class]
    length = road.length
    width = road.lanes * road.lane_width

    buildings = []
    for side, base in ((-1, -4.0), (1, width + 4.0)):
        for _ in range(_count(b_rate, length, rng)):
            s0 = rng.uniform(0, length)
            buildings.append((s0, s0 + rng.uniform(8, 30), base + side * rng.uniform(0, 4),
                              rng.uniform(6, 25), rng.uniform(90, 200)))
    poles = [(rng.uniform(0, length), d, rng.uniform(5, 8))
             for d in (-1.0, width + 1.0) for _ in range(_count(pole_rate, length, rng))]
    parked = tuple(
        SceneVehicle(rng.uniform(0, length), d, rng.uniform(4.0, 4.8), 1.8,
                     rng.uniform(1.4, 1.8), _BODY_COLOURS[rng.integers(len(_BODY_COLOURS))], -1)
        for d in (-1.6, width + 1.6) for _ in range(_count(p_rate, length, rng)))
    vehicles = []
    if traffic:
        for lane in range(road.lanes):
            for _ in range(_count(t_rate, length, rng)):
                s = rng.uniform(0, length)
                if keep_clear is not None and keep_clear[0] - 10 <= s <= keep_clear[1] + 10:
                    continue
                vehicles.append(SceneVehicle(
                    s, road.lane_centre_d(lane) + rng.normal(0, 0.15), rng.uniform(4.0, 5.0),
                    rng.uniform(1.7, 1.9), rng.uniform(1.4, 1.9),
                    _BODY_COLOURS[rng.integers(len(_BODY_COLOURS))], lane))
    shadows = []
    if condition == "illumination":
        for _ in range(_count(8.0, length, rng)):
            s0 = rng.uniform(0, length)
            d0 = rng.uniform(-2, 0.5 * width)
            shadows.append((s0, s0 + rng.uniform(1.5, 10), d0, d0 + rng.uniform(2, width + 2)))
    return Scenery(scene_class, condition, np.array(buildings).reshape(-1, 5),
                   np.array(poles).reshape(-1, 3), np.array(shadows).reshape(-1, 4), parked,
                   tuple(vehicles), min(1.0, wear + (0.35 if condition == "snow" else 0.0)),
                   missing, float(rng.uniform(-math.pi, math.pi)))
