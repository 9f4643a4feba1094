"""The closed loop: road, car, obstacles, perception, the paper's algorithms and a controller.

Each control tick (20 Hz by default):

1. obstacles whose moment has come appear; the car is projected onto the road (Frenet);
2. collisions (footprints overlap) and lane departures (a wheel off the road) are checked;
3. the perception mode reports the paper's X for the three cameras (exact labels of the scene
   for ``truth``, with errors for ``noisy``); a camera that delivers nothing is held at its last
   reading for up to :attr:`SimSettings.hold_s`; the geometry of eq. 2-6 gives the basic
   cognitive map; with an estimator (:mod:`hybrid_drive.estimators`) its lane-state estimate,
   from the raw labels, replaces the perceived lane distances and heading. Algorithm 1 gives
   D_i, Algorithm 2 gives D_o; the speed command follows traffic knowledge. The road
   curvature in the map comes from the road (navigation-map knowledge): eq. 2-6 give none;
4. the controller steps on a :class:`~hybrid_drive.types.ControlObservation`;
5. the car is integrated over the tick at the physics step (100 Hz by default).

A run ends at the scenario's end position (completed), at the first collision, or at the time
limit. Randomness (reveal moments, the controller's seed) comes from one seed only.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from ..cognitive import CognitiveSettings, LaneChangePlanner, driving_intention, speed_command
from ..controllers import SteeringController
from ..geometry import LaneView, Percept, basic_cognitive_map
from ..types import (SPEED, STATE_SIZE, STEER, X, Y, YAW, YAW_RATE, CognitiveMap,
                     ControlObservation, Intention, LaneState, NavCommand)
from .contact import rectangle_corners, rectangles_overlap, wheels_off_road
from .obstacles import Obstacle
from .perception import Perception, TruthPerception
from .road import Road
from .scenario import NavEvent, Scenario
from .scene import Scene, obstacle_vehicles
from .vehicle import Vehicle, VehicleParams

if TYPE_CHECKING:  # filterpy loads only where the filter is used
    from ..estimators import LaneKalmanFilter


@dataclass(frozen=True)
class SimSettings:
    """Time steps and vehicle of a run.

    Attributes
    ----------
    physics_dt_s : float
        Integration step [s] (100 Hz).
    control_dt_s : float
        Control tick [s] (20 Hz); a whole multiple of the physics step.
    vehicle : VehicleParams
        The car.
    cognitive : CognitiveSettings
        Settings of the paper's algorithms and of the speed command.
    hold_s : float
        Longest time a camera that delivers nothing is held at its last reading [s]; after
        that its distances are NaN (unknown).
    """

    physics_dt_s: float = 0.01
    control_dt_s: float = 0.05
    vehicle: VehicleParams = field(default_factory=VehicleParams)
    cognitive: CognitiveSettings = field(default_factory=CognitiveSettings)
    hold_s: float = 0.5

    def __post_init__(self) -> None:
        if not (math.isfinite(self.physics_dt_s) and 0 < self.physics_dt_s <= 0.05):
            raise ValueError(f"physics_dt_s must be in (0, 0.05] s, got {self.physics_dt_s!r}")
        ratio = self.control_dt_s / self.physics_dt_s
        if not (math.isfinite(ratio) and ratio >= 1 and abs(ratio - round(ratio)) < 1e-9):
            raise ValueError(f"control_dt_s ({self.control_dt_s!r}) must be a whole multiple "
                             f"of physics_dt_s ({self.physics_dt_s!r})")
        if self.control_dt_s > 0.5:
            raise ValueError(f"control_dt_s must be <= 0.5 s, got {self.control_dt_s!r}")
        if not (math.isfinite(self.hold_s) and 0 <= self.hold_s <= 5):
            raise ValueError(f"hold_s must be in [0, 5] s, got {self.hold_s!r}")


@dataclass
class LaneChange:
    """One lane change of a run.

    Attributes
    ----------
    direction : Intention
        CHANGE_LEFT or CHANGE_RIGHT.
    start_t : float
        Tick at which the planner began the change [s].
    crossed_t : float
        Time the car's centre crossed into the target lane [s] (NaN if it never did).
    complete_t : float
        Time Algorithm 2 declared the change complete [s] (NaN if never).
    """

    direction: Intention
    start_t: float
    crossed_t: float = math.nan
    complete_t: float = math.nan


@dataclass
class RunResult:
    """Everything a run produced.

    Attributes
    ----------
    scenario : Scenario
    seed : int
    controller : str
    log : dict of numpy.ndarray
        One entry per control tick for each column (see :data:`LOG_COLUMNS`), plus
        ``active_controller`` (strings) and ``diag_*`` columns from the controller diagnostics
        (scalars as numbers, sequences such as a predicted path as one list per tick).
    obstacles : list of Obstacle
        Obstacles as they ended (revealed ones with their position).
    lane_changes : list of LaneChange
    collisions : int
    lane_departures : int
        Number of times a wheel left the road (rising edges).
    completed : bool
        The car reached the end position without a collision.
    sim_time_s, wall_time_s : float
        Simulated time and wall-clock time of the run [s].
    road : Road
    settings : SimSettings
        The resolved settings of the run.
    """

    scenario: Scenario
    seed: int
    controller: str
    log: dict
    obstacles: list
    lane_changes: list
    collisions: int
    lane_departures: int
    completed: bool
    sim_time_s: float
    wall_time_s: float
    road: Road
    settings: SimSettings


@dataclass(frozen=True, slots=True)
class TickRecord:
    """What an observer of :func:`simulate` sees each control tick.

    Attributes
    ----------
    t : float
        Time [s].
    scene : Scene
        The world as the cameras see it.
    state : numpy.ndarray
        Copy of the vehicle state (layout of :mod:`hybrid_drive.types`).
    lat_accel : float
        Lateral acceleration [m/s^2].
    steer_cmd, speed_cmd : float
        The tick's steering command [rad] and speed command [m/s].
    cmap : CognitiveMap
        The cognitive map handed to the controller.
    percept : Percept or None
        The perception mode's raw output of the tick (None for the camera-less mode).
    """

    t: float
    scene: Scene
    state: np.ndarray
    lat_accel: float
    steer_cmd: float
    speed_cmd: float
    cmap: CognitiveMap
    percept: Percept | None = None


#: Numeric log columns, in order, with units.
LOG_COLUMNS = (
    ("t", "s"), ("x", "m"), ("y", "m"), ("yaw", "rad"), ("speed", "m/s"), ("steer", "rad"),
    ("steer_cmd", "rad"), ("yaw_rate", "rad/s"), ("lat_accel", "m/s^2"), ("s", "m"), ("d", "m"),
    ("heading_error", "rad"), ("lane_index", "-"), ("g_navi", "-"), ("intention", "-"),
    ("d_o", "m"), ("lateral_error", "m"), ("speed_cmd", "m/s"), ("o_c", "m"), ("o_l", "m"),
    ("o_r", "m"), ("off_road", "-"), ("collision", "-"), ("offset_true", "m"),
    ("offset_perceived", "m"), ("heading_perceived", "rad"), ("cameras_held", "-"),
    ("lane_width_true", "m"), ("curvature_true", "1/m"),
    ("est_offset", "m"), ("est_heading", "rad"), ("est_lane_width", "m"),
    ("est_curvature", "1/m"), ("est_offset_std", "m"), ("est_heading_std", "rad"),
    ("est_lane_width_std", "m"), ("est_curvature_std", "1/m"), ("est_healthy", "-"),
    ("kf_nis", "-"), ("kf_nis_dof", "-"), ("kf_accepted", "-"), ("kf_rejected", "-"),
    ("kf_lane_shift", "-"),
)
_NO_ESTIMATE = (math.nan,) * 8 + (0, math.nan, 0, 0, 0, 0)
_INT_COLUMNS = {"lane_index", "g_navi", "intention", "off_road", "collision", "cameras_held",
                "est_healthy", "kf_nis_dof", "kf_accepted", "kf_rejected", "kf_lane_shift"}


class _Hold:
    """Sample and hold of each camera's X while it delivers nothing (at most ``ticks`` ticks)."""

    def __init__(self, ticks: int) -> None:
        self.ticks = ticks
        self._last: list = [None, None, None]
        self._age = [0, 0, 0]

    def __call__(self, percept: Percept) -> tuple[Percept, int]:
        x, obstacle = percept.x, percept.obstacle
        held = 0
        for i in range(3):
            if not percept.lane[i]:
                self._last[i] = None
            elif np.isnan(x[i]).all():
                last = self._last[i]
                if last is not None and self._age[i] < self.ticks:
                    if held == 0:
                        x, obstacle = x.copy(), obstacle.copy()
                    x[i], obstacle[i] = last
                    self._age[i] += 1
                    held += 1
            else:
                self._last[i] = (x[i].copy(), bool(obstacle[i]))
                self._age[i] = 0
        return (Percept(x, percept.lane, obstacle) if held else percept), held


class _Navigator:
    """G_navi over time: each event holds from its start until a change its way completes."""

    def __init__(self, events: tuple[NavEvent, ...]) -> None:
        self._pending = list(events)

    def command(self, t: float, s: float) -> NavCommand:
        for ev in self._pending:
            started = s >= ev.at_s_m if math.isfinite(ev.at_s_m) else t >= ev.time_s
            if started:
                return ev.command
        return NavCommand.STAY

    def completed(self, direction: Intention, t: float, s: float) -> None:
        want = NavCommand.LEFT if direction == Intention.CHANGE_LEFT else NavCommand.RIGHT
        if self._pending and self.command(t, s) == want:
            for i, ev in enumerate(self._pending):
                if ev.command == want:
                    del self._pending[i]
                    return


def _estimated_view(est, view: LaneView, lane: np.ndarray) -> LaneView:
    """The geometric cognitive map from the filter's estimate (obstacles stay perceived).

    The side lanes exist where perception says so; the filter's lane is perception's ego lane
    except for the tick of a crossing, when the lane flags are taken one view over.
    """
    w, e_y = est.lane_width, est.offset
    shift = est.perception_lane  # perception's ego lane relative to the filter's lane

    def exists(rel: int) -> bool:
        view_index = 1 - (rel - shift)  # views are left, middle, right: lane +1, 0, -1
        return 0 <= view_index < 3 and bool(lane[view_index])

    nan = math.nan
    left, right = exists(1), exists(-1)
    return LaneView(0.5 * w - e_y, -0.5 * w - e_y,
                    1.5 * w - e_y if left else nan, 0.5 * w - e_y if left else nan,
                    -0.5 * w - e_y if right else nan, -1.5 * w - e_y if right else nan,
                    est.heading, view.o_c, view.o_l, view.o_r)


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def simulate(scenario: Scenario, controller: SteeringController, seed: int = 0,
             settings: SimSettings | None = None,
             perception: Perception | None = None,
             observer: Callable[[TickRecord], None] | None = None,
             estimator: LaneKalmanFilter | None = None) -> RunResult:
    """Run ``controller`` through ``scenario`` in closed loop.

    Parameters
    ----------
    scenario : Scenario
    controller : SteeringController
        Reset with a seed derived from ``seed`` before the run.
    seed : int
        Seed of all randomness of the run (reveal moments, the controller's and the
        perception's own randomness).
    settings : SimSettings, optional
    perception : Perception, optional
        Perception mode (default: :class:`~hybrid_drive.sim.perception.TruthPerception` with the
        default rig); reset with a seed derived from ``seed``.
    observer : callable, optional
        Called every control tick with a :class:`TickRecord` (the data-set generator uses it
        to render the drive).
    estimator : hybrid_drive.estimators.LaneKalmanFilter, optional
        Lane-state filter between perception and the paper's algorithms and controllers; it
        reads the raw labels (dropouts as NaN, no hold) and its estimate replaces the
        perceived lane distances, heading and lane state (obstacle distances stay perceived).

    Returns
    -------
    RunResult
    """
    settings = settings or SimSettings()
    wall0 = time.perf_counter()
    vp, cog = settings.vehicle, settings.cognitive
    seq = np.random.SeedSequence(seed)
    world_rng = np.random.default_rng(seq.spawn(1)[0])
    controller.reset(int(seq.generate_state(1)[0]))
    perception = perception or TruthPerception()
    perception.reset(int(seq.spawn(1)[0].generate_state(1)[0]))
    if estimator is not None:
        estimator.reset()
    rig = perception.rig

    road = Road(scenario.road)
    obstacles = [Obstacle(spec, float(world_rng.uniform(*spec.reveal_time_s)))
                 for spec in scenario.obstacles]
    s0, d0 = scenario.start_s_m, road.lane_centre_d(scenario.start_lane)
    x0, y0 = road.to_cartesian(s0, d0)
    state = np.zeros(STATE_SIZE)
    state[X], state[Y] = float(x0), float(y0)
    state[YAW] = float(road.heading_at(s0))
    state[SPEED] = scenario.desired_speed_mps
    vehicle = Vehicle(vp, scenario.vehicle_model, settings.physics_dt_s, state)
    planner = LaneChangePlanner(cog.straddle_margin_m)
    nav = _Navigator(scenario.navigation)

    dt = settings.control_dt_s
    substeps = int(round(dt / settings.physics_dt_s))
    offset = vp.footprint_offset_m
    front = 0.5 * vp.length_m + offset  # centre of gravity to the front bumper [m]
    road_width = road.lanes * road.lane_width
    lane_width = road.lane_width
    end_s = scenario.end_s
    n_ticks = int(math.ceil(scenario.duration_s / dt - 1e-9)) + 1

    rows: list[tuple] = []
    sources: list[str] = []
    diagnostics: list[dict] = []
    lane_changes: list[LaneChange] = []
    collisions = departures = 0
    was_off = False
    completed = False
    hint = -1
    hold = _Hold(int(round(settings.hold_s / dt)))
    vehicles, n_revealed = (), 0
    any_moving = any(ob.spec.speed_mps > 0 for ob in obstacles)
    prev_lane = road.lane_of(d0)
    st = vehicle.state
    for tick in range(n_ticks):
        t = tick * dt
        s, d, road_heading, hint = road.to_frenet(st[X], st[Y], hint)
        for ob in obstacles:
            ob.update(t, dt, s)
        heading = _wrap(st[YAW] - road_heading)
        kappa = road.sample_curvature(hint)

        off = wheels_off_road(d, heading, vp.cg_to_front_m, vp.cg_to_rear_m, vp.track_m,
                              road_width)
        departures += off and not was_off
        was_off = off
        hit = _collides(st, offset, vp, road, obstacles, s)
        collisions += hit

        revealed = sum(ob.revealed for ob in obstacles)
        if revealed != n_revealed or any_moving:  # stopped obstacles stay where they appeared
            vehicles, n_revealed = obstacle_vehicles(obstacles, road), revealed
        scene = Scene(road, st[X], st[Y], st[YAW], s, d, heading, hint, vehicles)
        seen = perception.perceive(scene)
        est = None
        if isinstance(seen, LaneView):
            if estimator is not None:
                raise ValueError(f"the {estimator.name} estimator needs camera labels; the "
                                 f"{perception.name} perception gives none")
            view, held = seen, 0
        else:
            percept, held = hold(seen)
            view = basic_cognitive_map(percept, rig, front)
            if estimator is not None:  # the filter sees the raw labels, dropouts as NaN
                est = estimator.step(seen, st[SPEED], st[YAW_RATE], st[STEER], dt)
        mapview = view if est is None else _estimated_view(est, view, seen.lane)
        lane = road.lane_of(d)
        if lane != prev_lane and lane_changes and math.isnan(lane_changes[-1].crossed_t):
            lane_changes[-1].crossed_t = t
        prev_lane = lane
        g_navi = nav.command(t, s)
        wanted = driving_intention(g_navi, view.o_c, view.o_l, view.o_r,
                                   cog.safety_distance(st[SPEED]))
        was_changing = planner.changing
        plan = planner.step(wanted, mapview.d_m_left, mapview.d_m_right, mapview.d_l_left,
                            mapview.d_l_right, mapview.d_r_left, mapview.d_r_right)
        if planner.changing is not None and was_changing is None:
            lane_changes.append(LaneChange(planner.changing, t))
        if plan.completed is not None:
            lane_changes[-1].complete_t = t
            nav.completed(plan.completed, t, s)
        v_cmd = speed_command(view.o_c, plan.intention, scenario.desired_speed_mps, cog)

        cmap = CognitiveMap(mapview.d_m_left, mapview.d_m_right, mapview.d_l_left,
                            mapview.d_l_right, mapview.d_r_left, mapview.d_r_right,
                            mapview.heading, kappa, view.o_c, view.o_l, view.o_r, plan.intention,
                            st[SPEED], st[YAW_RATE], st[STEER], plan.d_o)
        offset_perceived = -0.5 * (view.d_m_left + view.d_m_right)
        if est is None:
            measured_width = view.d_m_left - view.d_m_right
            lane_state = LaneState(
                offset=offset_perceived, heading=view.heading,
                lane_width=measured_width if math.isfinite(measured_width) else lane_width,
                curvature=kappa)
            est_row = _NO_ESTIMATE
        else:
            lane_state = LaneState(est.offset, est.heading, est.lane_width,
                                   est.curvature if estimator.settings.curvature else kappa,
                                   est.covariance, est.healthy)
            est_row = (est.offset, est.heading, est.lane_width, est.curvature,
                       math.sqrt(est.covariance[0, 0]), math.sqrt(est.covariance[1, 1]),
                       math.sqrt(est.covariance[2, 2]), math.sqrt(est.covariance[3, 3]),
                       int(est.healthy), est.nis, est.nis_dof, est.accepted, est.rejected,
                       est.lane_shift)
        # truth error to the target: the centre of the real lane that the perceived D_o points to
        lateral_error = math.nan
        if math.isfinite(plan.d_o):
            target = min(max(road.lane_of(d + plan.d_o), 0), road.lanes - 1)
            lateral_error = d - road.lane_centre_d(target)
        obs = ControlObservation(t, cmap, lane_state, st[SPEED], st[STEER], dt)
        cmd = controller.step(obs)
        steer_cmd = float(cmd.steer)
        if not math.isfinite(steer_cmd):
            steer_cmd = st[STEER]  # a broken command holds the wheel; the log shows the NaN
        rows.append((t, st[X], st[Y], st[YAW], st[SPEED], st[STEER], float(cmd.steer),
                     st[YAW_RATE], vehicle.lat_accel, s, d, heading, lane, int(g_navi),
                     int(plan.intention), plan.d_o, lateral_error, v_cmd, view.o_c, view.o_l,
                     view.o_r, int(off), int(hit), d - road.lane_centre_d(min(max(lane, 0),
                                                                              road.lanes - 1)),
                     offset_perceived, view.heading, held, lane_width, kappa) + est_row)
        if observer is not None:
            observer(TickRecord(t, scene, np.array(st), vehicle.lat_accel, steer_cmd, v_cmd,
                                cmap, None if isinstance(seen, LaneView) else seen))
        sources.append(cmd.source or controller.name)
        diagnostics.append(cmd.diagnostics)
        if hit:
            break
        if s >= end_s:
            completed = True
            break
        if tick + 1 < n_ticks:
            vehicle.advance(steer_cmd, v_cmd, substeps)

    log = _columns(rows, sources, diagnostics)
    return RunResult(scenario=scenario, seed=seed, controller=controller.name, log=log,
                     obstacles=obstacles, lane_changes=lane_changes, collisions=collisions,
                     lane_departures=departures, completed=completed,
                     sim_time_s=float(log["t"][-1]) if rows else 0.0,
                     wall_time_s=time.perf_counter() - wall0, road=road, settings=settings)


def _collides(st: list, offset: float, vp: VehicleParams, road: Road, obstacles: list,
              s: float) -> bool:
    """Footprint overlap of the car with any revealed obstacle near it."""
    ego = None
    for ob in obstacles:
        if not ob.revealed or abs(ob.s - s) > 0.5 * (ob.spec.length_m + vp.length_m) + 2.0:
            continue
        if ego is None:
            cx = st[X] + offset * math.cos(st[YAW])
            cy = st[Y] + offset * math.sin(st[YAW])
            ego = rectangle_corners(cx, cy, st[YAW], vp.length_m, vp.width_m)
        ox, oy = road.to_cartesian(ob.s, road.lane_centre_d(ob.spec.lane))
        other = rectangle_corners(float(ox), float(oy), float(road.heading_at(ob.s)),
                                  ob.spec.length_m, ob.spec.width_m)
        if rectangles_overlap(ego, other):
            return True
    return False


def _columns(rows: list[tuple], sources: list[str], diagnostics: list[dict]) -> dict:
    names = [name for name, _ in LOG_COLUMNS]
    if rows:
        table = np.array(rows, dtype=float)
    else:
        table = np.zeros((0, len(names)))
    log = {}
    for i, name in enumerate(names):
        col = table[:, i]
        log[name] = col.astype(np.int64) if name in _INT_COLUMNS else col
    log["active_controller"] = np.array(sources, dtype=object)
    scalar = (int, float, bool, np.floating, np.integer)
    keys = sorted({k for diag in diagnostics for k, v in diag.items() if isinstance(v, scalar)})
    for key in keys:
        log[f"diag_{key}"] = np.array([float(diag.get(key, math.nan)) for diag in diagnostics])
    # sequences (an MPC's predicted path) become one list per tick (a Parquet list column)
    lists = sorted({k for diag in diagnostics for k, v in diag.items()
                    if isinstance(v, (list, tuple))})
    for key in lists:
        column = np.empty(len(diagnostics), dtype=object)
        column[:] = [list(map(float, diag.get(key, ()))) for diag in diagnostics]
        log[f"diag_{key}"] = column
    return log
