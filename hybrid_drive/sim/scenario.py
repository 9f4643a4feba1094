"""Scenarios: the paper's lane-change tests and the other built-ins, or a TOML / JSON file.

File schema (TOML shown; JSON has the same keys). Every key but ``road.segments`` is optional::

    name = "my-test"                  # default: the file's stem
    description = "..."
    desired_speed_kmh = 40.0          # desired speed of the speed command, > 0
    duration_s = 60.0                 # time limit, > 0
    start_lane = 0                    # 0 = rightmost lane
    start_s_m = 10.0                  # start position along the road
    end_s_m = 700.0                   # the run is complete here (default: road end - 20 m)
    vehicle_model = "kinematic"       # or "dynamic" (linear tyres), "nonlinear" (Fiala tyres)
    road_friction = 1.0               # mu of the nonlinear plant: dry 1.0, wet 0.6, snow 0.3

    [road]
    lanes = 2
    lane_width_m = 3.5
    markings = ["solid", "dashed", "solid"]         # optional, right edge first
    segments = [
      { kind = "straight", length_m = 200 },
      { kind = "clothoid", length_m = 60 },          # joins its neighbours' curvatures
      { kind = "arc", length_m = 300, radius_m = 250, direction = "left" },
    ]

    [[obstacles]]
    lane = 0
    distance_m = 50                   # ahead of the car when it appears
    reveal_time_s = [2.0, 8.0]        # uniform random moment in this window (or one number)
    speed_mps = 0.0                   # 0: stopped
    length_m = 4.5
    width_m = 1.8

    [[navigation]]                    # navigation guidance G_navi
    time_s = 5.0                      # from this time on (or at_s_m = position)
    command = "left"                  # "left" | "right"

A navigation command stays in force until a lane change in its direction completes.
"""

from __future__ import annotations

import json
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from ..cognitive import CognitiveSettings
from ..types import NavCommand
from .obstacles import ObstacleSpec
from .road import RoadSpec, Segment
from .vehicle import VEHICLE_MODELS


class ScenarioError(ValueError):
    """A scenario name, file or value is invalid; the message names the problem."""


@dataclass(frozen=True)
class NavEvent:
    """A navigation command G_navi that starts at a time or at a position.

    Attributes
    ----------
    command : NavCommand
        LEFT or RIGHT.
    time_s : float
        Start time [s] (used when ``at_s_m`` is NaN).
    at_s_m : float
        Start position along the road [m]; NaN to use ``time_s``.
    """

    command: NavCommand
    time_s: float = 0.0
    at_s_m: float = math.nan


@dataclass(frozen=True)
class Scenario:
    """A closed-loop test: road, start, desired speed, obstacles and navigation.

    Attributes
    ----------
    name, description : str
    road : RoadSpec
    desired_speed_mps : float
        Desired speed [m/s].
    duration_s : float
        Time limit [s].
    start_lane : int
    start_s_m : float
        Start position [m].
    end_s_m : float
        The run is complete when the car passes this position [m]; NaN: road end - 20 m.
    obstacles : tuple of ObstacleSpec
    navigation : tuple of NavEvent
    vehicle_model : str
        The plant: "kinematic", "dynamic" or "nonlinear"
        (:data:`~hybrid_drive.sim.vehicle.VEHICLE_MODELS`).
    road_friction : float
        Tyre-road friction coefficient mu (the ``nonlinear`` plant's saturation) [-]: dry
        asphalt about 1.0, wet about 0.6, snow about 0.3.
    """

    name: str
    road: RoadSpec
    desired_speed_mps: float
    duration_s: float
    description: str = ""
    start_lane: int = 0
    start_s_m: float = 10.0
    end_s_m: float = math.nan
    obstacles: tuple[ObstacleSpec, ...] = ()
    navigation: tuple[NavEvent, ...] = field(default=())
    vehicle_model: str = "kinematic"
    road_friction: float = 1.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.desired_speed_mps) and 0 < self.desired_speed_mps <= 60):
            raise ScenarioError(f"desired speed must be in (0, 216] km/h, got "
                                f"{self.desired_speed_mps * 3.6:g} km/h")
        if not (math.isfinite(self.duration_s) and 0 < self.duration_s <= 3600):
            raise ScenarioError(f"duration_s must be in (0, 3600], got {self.duration_s!r}")
        if not (isinstance(self.start_lane, int) and 0 <= self.start_lane < self.road.lanes):
            raise ScenarioError(f"start_lane must be in [0, {self.road.lanes - 1}], "
                                f"got {self.start_lane!r}")
        length = sum(seg.length_m for seg in self.road.segments)
        if not (math.isfinite(self.start_s_m) and 0 <= self.start_s_m < length):
            raise ScenarioError(f"start_s_m must be in [0, {length:g}) m, got {self.start_s_m!r}")
        if math.isfinite(self.end_s_m) and not self.start_s_m < self.end_s_m <= length:
            raise ScenarioError(f"end_s_m must be in ({self.start_s_m:g}, {length:g}] m, "
                                f"got {self.end_s_m!r}")
        if not math.isfinite(self.end_s_m) and length - 20.0 <= self.start_s_m:
            raise ScenarioError("the road is too short: it must extend 20 m past start_s_m")
        for i, ob in enumerate(self.obstacles):
            if ob.lane >= self.road.lanes:
                raise ScenarioError(f"obstacles[{i}].lane must be in [0, {self.road.lanes - 1}],"
                                    f" got {ob.lane}")
            if ob.distance_m <= 0.5 * (ob.length_m + 4.3):
                raise ScenarioError(f"obstacles[{i}].distance_m = {ob.distance_m:g} m puts the "
                                    f"obstacle on or behind the car")
            if ob.reveal_time_s[0] > self.duration_s:
                raise ScenarioError(f"obstacles[{i}].reveal_time_s starts after duration_s")
        if self.vehicle_model not in VEHICLE_MODELS:
            raise ScenarioError(f"vehicle_model must be one of {VEHICLE_MODELS}, "
                                f"got {self.vehicle_model!r}")
        if not (math.isfinite(self.road_friction) and 0 < self.road_friction <= 1.5):
            raise ScenarioError(f"road_friction must be in (0, 1.5], got {self.road_friction!r}")

    @property
    def end_s(self) -> float:
        """Position at which the run is complete [m]."""
        if math.isfinite(self.end_s_m):
            return self.end_s_m
        return sum(seg.length_m for seg in self.road.segments) - 20.0


# --- built-in scenarios -------------------------------------------------------------------------

_PAPER_SPEED = 40.0 / 3.6
#: Time a built-in scenario with obstacles gives beyond driving its course at the desired
#: speed, for braking behind a blocked lane [s].
BLOCKED_LANE_SLACK_S = 30.0
_PAPER = {"a": (50.0, 3.5), "b": (80.0, 3.5), "c": (100.0, 3.5), "d": (200.0, 3.5),
          "e": (100.0, 4.0), "f": (100.0, 4.0)}


def _paper(letter: str) -> Scenario:
    """Paper sec. V-B: two lanes, 40 km/h, two obstacles that occur at random moments.

    The first stopped car appears in the ego lane at the figure's distance (50, 80, 100, 200,
    100, 100 m for a-f) within 2-8 s; the second appears the same distance ahead in the other
    lane after the first change is over, which forces the change back. e and f differ in their
    random windows (f reveals later), the paper gives no further difference.
    """
    distance, width = _PAPER[letter]
    safety = CognitiveSettings().safety_distance(_PAPER_SPEED)
    approach = max(0.0, distance - safety) / _PAPER_SPEED
    late = 4.0 if letter == "f" else 0.0
    first = (2.0 + late, 8.0 + late)
    second_start = first[1] + approach + 14.0
    second = (second_start, second_start + 6.0)
    drive = second[1] + approach + 20.0  # time to drive to the end of the road
    length = _PAPER_SPEED * drive + 30.0
    duration = drive + BLOCKED_LANE_SLACK_S
    return Scenario(
        name=f"paper-{letter}",
        description=(f"paper Fig. {letter}: 2 lanes of {width:g} m, 40 km/h, stopped cars "
                     f"appear {distance:g} m ahead in each lane in turn"),
        road=RoadSpec(lanes=2, lane_width_m=width, segments=(Segment("straight", length),)),
        desired_speed_mps=_PAPER_SPEED, duration_s=duration, start_lane=0,
        obstacles=(ObstacleSpec(lane=0, distance_m=distance, reveal_time_s=first),
                   ObstacleSpec(lane=1, distance_m=distance, reveal_time_s=second)))


def _iso3888() -> Scenario:
    """A double lane change over the ISO 3888-1 layout (sections 15/30/25/25/15 m, 3.5 m offset).

    The cones of the test are stood for by stopped blocks that close the lane outside the
    course: lane 0 along section 3 (25 m), lane 1 from section 5 on. They are there from the
    start. The course is driven at 40 km/h: the human-like driver and the paper's intention
    algorithm start their manoeuvres at the safety distance, not at ISO's gates, so this is the
    layout of ISO 3888-1, not its handling test at 80 km/h. The change back starts only once
    the first block is no longer beside the car, 25 m before the second one, too short for a
    change at 40 km/h, so the car brakes behind that block before it changes: the run gets the
    paper scenarios' :data:`BLOCKED_LANE_SLACK_S` for braking behind a blocked lane.
    """
    entry = 150.0  # where section 1 begins
    s3 = entry + 15.0 + 30.0
    s5 = s3 + 25.0 + 25.0
    start, end, speed = 10.0, 480.0, 40.0 / 3.6
    return Scenario(
        name="iso3888-double-lane-change",
        description="ISO 3888-1 layout: out to the left lane for 25 m and back, 40 km/h",
        road=RoadSpec(lanes=2, lane_width_m=3.5, segments=(Segment("straight", 500.0),)),
        desired_speed_mps=speed, duration_s=(end - start) / speed + BLOCKED_LANE_SLACK_S,
        start_lane=0, start_s_m=start, end_s_m=end,
        obstacles=(ObstacleSpec(lane=0, distance_m=s3 + 12.5 - start, length_m=25.0),
                   ObstacleSpec(lane=1, distance_m=s5 + 30.0 - start, length_m=60.0)))


def _builtin() -> dict[str, Scenario]:
    straight = RoadSpec(lanes=2, lane_width_m=3.5, segments=(Segment("straight", 800.0),))
    short = RoadSpec(lanes=2, lane_width_m=3.5, segments=(Segment("straight", 600.0),))
    curved = RoadSpec(lanes=3, lane_width_m=3.5, segments=(
        Segment("straight", 150.0), Segment("clothoid", 60.0), Segment("arc", 350.0, 1 / 250),
        Segment("clothoid", 60.0), Segment("straight", 100.0), Segment("clothoid", 60.0),
        Segment("arc", 300.0, -1 / 400), Segment("clothoid", 60.0), Segment("straight", 300.0)))
    scenarios = [_paper(letter) for letter in _PAPER]
    scenarios += [
        Scenario(name="lane-keep-straight", description="keep the lane, 2 lanes of 3.5 m, 60 km/h",
                 road=straight, desired_speed_mps=60 / 3.6, duration_s=60.0),
        Scenario(name="curved-highway",
                 description="3 lanes of 3.5 m, 80 km/h, R 250 m left and R 400 m right with "
                             "60 m clothoids",
                 road=curved, desired_speed_mps=80 / 3.6, duration_s=80.0, start_lane=1),
        _iso3888(),
        Scenario(name="nav-change-left", description="navigation asks for the left lane at 5 s, "
                 "no obstacles, 60 km/h", road=short, desired_speed_mps=60 / 3.6,
                 duration_s=45.0, start_lane=0, navigation=(NavEvent(NavCommand.LEFT, 5.0),)),
        Scenario(name="nav-change-right", description="navigation asks for the right lane at 5 s,"
                 " no obstacles, 60 km/h", road=short, desired_speed_mps=60 / 3.6,
                 duration_s=45.0, start_lane=1, navigation=(NavEvent(NavCommand.RIGHT, 5.0),)),
    ]
    return {sc.name: sc for sc in scenarios}


BUILTIN_SCENARIOS: dict[str, Scenario] = _builtin()


# --- loading ------------------------------------------------------------------------------------

def _number(table: dict, key: str, where: str, default=None) -> float:
    value = table.get(key, default)
    if value is None:
        raise ScenarioError(f"{where}{key} is required")
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ScenarioError(f"{where}{key} must be a finite number, got {value!r}")
    return float(value)


def _integer(table: dict, key: str, where: str, default: int) -> int:
    value = table.get(key, default)
    if isinstance(value, bool) or not isinstance(value, int):
        raise ScenarioError(f"{where}{key} must be an integer, got {value!r}")
    return value


def _check_keys(table, allowed: set[str], where: str) -> None:
    if not isinstance(table, dict):
        raise ScenarioError(f"{where.rstrip('.') or 'scenario'} must be a table")
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise ScenarioError(f"unknown key {where}{unknown[0]} "
                            f"(allowed: {', '.join(sorted(allowed))})")


def _segment(table: dict, where: str) -> Segment:
    _check_keys(table, {"kind", "length_m", "radius_m", "direction"}, where)
    kind = table.get("kind")
    if kind not in ("straight", "arc", "clothoid"):
        raise ScenarioError(f"{where}kind must be straight, arc or clothoid, got {kind!r}")
    length = _number(table, "length_m", where)
    curvature = 0.0
    if kind == "arc":
        radius = _number(table, "radius_m", where)
        if radius < 5:
            raise ScenarioError(f"{where}radius_m must be >= 5 m, got {radius:g}")
        direction = table.get("direction", "left")
        if direction not in ("left", "right"):
            raise ScenarioError(f"{where}direction must be left or right, got {direction!r}")
        curvature = (1.0 if direction == "left" else -1.0) / radius
    try:
        return Segment(kind, length, curvature)
    except ValueError as exc:
        raise ScenarioError(f"{where}{exc}") from None


def _road(table: dict) -> RoadSpec:
    _check_keys(table, {"lanes", "lane_width_m", "segments", "markings"}, "road.")
    segments = table.get("segments")
    if not isinstance(segments, list) or not segments:
        raise ScenarioError("road.segments must be a non-empty list")
    markings = table.get("markings", [])
    if not isinstance(markings, list):
        raise ScenarioError("road.markings must be a list")
    try:
        return RoadSpec(lanes=_integer(table, "lanes", "road.", 2),
                        lane_width_m=_number(table, "lane_width_m", "road.", 3.5),
                        segments=tuple(_segment(seg, f"road.segments[{i}].")
                                       for i, seg in enumerate(segments)),
                        markings=tuple(markings))
    except ScenarioError:
        raise
    except ValueError as exc:
        raise ScenarioError(f"road: {exc}") from None


def _obstacle(table: dict, where: str) -> ObstacleSpec:
    _check_keys(table, {"lane", "distance_m", "reveal_time_s", "speed_mps", "length_m",
                        "width_m"}, where)
    reveal = table.get("reveal_time_s", 0.0)
    if isinstance(reveal, (int, float)) and not isinstance(reveal, bool):
        reveal = [reveal, reveal]
    if (not isinstance(reveal, list) or len(reveal) != 2
            or not all(isinstance(r, (int, float)) and not isinstance(r, bool) for r in reveal)):
        raise ScenarioError(f"{where}reveal_time_s must be a number or [earliest, latest]")
    try:
        return ObstacleSpec(lane=_integer(table, "lane", where, 0),
                            distance_m=_number(table, "distance_m", where),
                            reveal_time_s=(float(reveal[0]), float(reveal[1])),
                            speed_mps=_number(table, "speed_mps", where, 0.0),
                            length_m=_number(table, "length_m", where, 4.5),
                            width_m=_number(table, "width_m", where, 1.8))
    except ScenarioError:
        raise
    except ValueError as exc:
        raise ScenarioError(f"{where.rstrip('.')}: {exc}") from None


def _nav(table: dict, where: str) -> NavEvent:
    _check_keys(table, {"time_s", "at_s_m", "command"}, where)
    command = table.get("command")
    if command not in ("left", "right"):
        raise ScenarioError(f"{where}command must be left or right, got {command!r}")
    if ("time_s" in table) == ("at_s_m" in table):
        raise ScenarioError(f"{where.rstrip('.')} needs exactly one of time_s and at_s_m")
    time_s = _number(table, "time_s", where, 0.0)
    at_s = _number(table, "at_s_m", where, math.nan) if "at_s_m" in table else math.nan
    if time_s < 0 or (math.isfinite(at_s) and at_s < 0):
        raise ScenarioError(f"{where.rstrip('.')}: time_s and at_s_m must be >= 0")
    return NavEvent(NavCommand.LEFT if command == "left" else NavCommand.RIGHT, time_s, at_s)


_TOP_KEYS = {"name", "description", "desired_speed_kmh", "duration_s", "start_lane", "start_s_m",
             "end_s_m", "vehicle_model", "road_friction", "road", "obstacles", "navigation"}


def scenario_from_dict(data: dict, default_name: str = "custom") -> Scenario:
    """Build and validate a :class:`Scenario` from parsed TOML / JSON (schema: module docstring).

    Raises
    ------
    ScenarioError
        Naming the offending key and value.
    """
    _check_keys(data, _TOP_KEYS, "")
    if "road" not in data:
        raise ScenarioError("road is required")
    obstacles = data.get("obstacles", [])
    navigation = data.get("navigation", [])
    if not isinstance(obstacles, list) or not isinstance(navigation, list):
        raise ScenarioError("obstacles and navigation must be lists of tables")
    name = data.get("name", default_name)
    if not isinstance(name, str) or not name:
        raise ScenarioError(f"name must be a non-empty string, got {name!r}")
    vehicle_model = data.get("vehicle_model", "kinematic")
    speed = _number(data, "desired_speed_kmh", "", 40.0)
    if speed <= 0:
        raise ScenarioError(f"desired_speed_kmh must be positive, got {speed:g}")
    try:
        return Scenario(
            name=name, description=str(data.get("description", "")), road=_road(data["road"]),
            desired_speed_mps=speed / 3.6,
            duration_s=_number(data, "duration_s", "", 60.0),
            start_lane=_integer(data, "start_lane", "", 0),
            start_s_m=_number(data, "start_s_m", "", 10.0),
            end_s_m=_number(data, "end_s_m", "", math.nan) if "end_s_m" in data else math.nan,
            obstacles=tuple(_obstacle(ob, f"obstacles[{i}].") for i, ob in enumerate(obstacles)),
            navigation=tuple(_nav(ev, f"navigation[{i}].") for i, ev in enumerate(navigation)),
            vehicle_model=vehicle_model,
            road_friction=_number(data, "road_friction", "", 1.0))
    except ScenarioError:
        raise
    except ValueError as exc:
        raise ScenarioError(str(exc)) from None


def load_scenario(name_or_path: str) -> Scenario:
    """A built-in scenario by name, or a scenario from a ``.toml`` / ``.json`` file.

    Raises
    ------
    ScenarioError
        Unknown name, unreadable or malformed file, or invalid values.
    """
    if name_or_path in BUILTIN_SCENARIOS:
        return BUILTIN_SCENARIOS[name_or_path]
    path = Path(name_or_path)
    if path.suffix.lower() not in (".toml", ".json"):
        raise ScenarioError(f"unknown scenario {name_or_path!r} (built-in: "
                            f"{', '.join(BUILTIN_SCENARIOS)}; or a .toml / .json file)")
    if not path.is_file():
        raise ScenarioError(f"scenario file not found: {path}")
    try:
        text = path.read_text(encoding="utf-8")
        data = tomllib.loads(text) if path.suffix.lower() == ".toml" else json.loads(text)
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(f"cannot read scenario file {path}: {exc}") from None
    except (tomllib.TOMLDecodeError, json.JSONDecodeError) as exc:
        raise ScenarioError(f"malformed scenario file {path}: {exc}") from None
    try:
        return scenario_from_dict(data, default_name=path.stem)
    except ScenarioError as exc:
        raise ScenarioError(f"{path}: {exc}") from None
