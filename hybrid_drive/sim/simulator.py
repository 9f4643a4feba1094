"""The closed loop: road, car, obstacles, perception, the paper's algorithms and a controller.

Each control tick (20 Hz by default):

1. obstacles whose moment has come appear; the car is projected onto the road (Frenet);
2. collisions (footprints overlap) and lane departures (a wheel off the road) are checked;
3. the perception mode reports the paper's X for the three cameras (exact labels of the scene
   for ``truth``, with errors for ``noisy``; ``cnn`` renders the images and the pipeline's
   network reads them). Steps 3-4 are the car-side :class:`~hybrid_drive.pipeline.Pipeline`,
   the same object a car would call: a camera that delivers nothing is held at its last
   reading for up to :attr:`SimSettings.hold_s`; the geometry of eq. 2-6 gives the basic
   cognitive map; with an estimator (:mod:`hybrid_drive.estimators`) its lane-state estimate,
   from the raw labels, replaces the perceived lane distances and heading. Algorithm 1 gives
   D_i, Algorithm 2 gives D_o; the speed command follows traffic knowledge. The road
   curvature in the map comes from the road (navigation-map knowledge): eq. 2-6 give none;
   so does its preview ahead (:attr:`~hybrid_drive.types.ControlObservation.curvature_ahead`);
4. the controller steps on a :class:`~hybrid_drive.types.ControlObservation`;
5. the car is integrated over the tick at the physics step (100 Hz by default).

A run ends at the scenario's end position (completed), at the first collision, or at the time
limit. Randomness (reveal moments, the controller's seed) comes from one seed only.

:class:`ClosedLoop` is the loop one tick at a time (steps 1-3 in ``observe``, 4-5 in ``act``);
:func:`simulate` steps its controller between the two, the Gymnasium environment its agent.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from ..cognitive import CognitiveSettings
from ..controllers import SteeringController
from ..geometry import LaneView, Percept
from ..faults import PERCEPTION_KINDS
from ..pipeline import Pipeline
from ..types import (CURVATURE_PREVIEW_M, CURVATURE_PREVIEW_STEP_M, SPEED, STATE_SIZE, STEER, X,
                     Y, YAW, YAW_RATE, CognitiveMap, ControlObservation, Intention, NavCommand,
                     SteeringCommand)
from .contact import rectangle_corners, rectangles_overlap, wheels_off_road
from .obstacles import Obstacle
from .perception import Perception, TruthPerception
from .road import Road
from .scenario import NavEvent, Scenario
from .scene import Scene, obstacle_vehicles
from .vehicle import PlantSettings, Vehicle, VehicleParams

if TYPE_CHECKING:
    from ..faults import FaultPlan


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
    plant : PlantSettings
        The simulated car's own model, friction and disturbances (the controllers see none of
        them); None fields take the scenario's.
    """

    physics_dt_s: float = 0.01
    control_dt_s: float = 0.05
    vehicle: VehicleParams = field(default_factory=VehicleParams)
    cognitive: CognitiveSettings = field(default_factory=CognitiveSettings)
    hold_s: float = 0.5
    plant: PlantSettings = field(default_factory=PlantSettings)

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
    fine_log : dict of numpy.ndarray
        ``t`` [s] and ``lat_accel`` [m/s^2] at the physics rate (100 Hz by default), the
        first sample at the first tick.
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
    fine_log: dict = field(default_factory=dict)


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
    ("perception_age", "s"), ("pipeline_healthy", "-"), ("faults_active", "-"),
    ("lane_width_true", "m"), ("curvature_true", "1/m"),
    ("est_offset", "m"), ("est_heading", "rad"), ("est_lane_width", "m"),
    ("est_curvature", "1/m"), ("est_offset_std", "m"), ("est_heading_std", "rad"),
    ("est_lane_width_std", "m"), ("est_curvature_std", "1/m"), ("est_healthy", "-"),
    ("kf_nis", "-"), ("kf_nis_dof", "-"), ("kf_accepted", "-"), ("kf_rejected", "-"),
    ("kf_lane_shift", "-"), ("est_slip", "rad"),
)
_PREVIEW_COUNT = int(round(CURVATURE_PREVIEW_M / CURVATURE_PREVIEW_STEP_M))
_NO_ESTIMATE = (math.nan,) * 8 + (0, math.nan, 0, 0, 0, 0, math.nan)
_INT_COLUMNS = {"lane_index", "g_navi", "intention", "off_road", "collision", "cameras_held",
                "pipeline_healthy", "faults_active",
                "est_healthy", "kf_nis_dof", "kf_accepted", "kf_rejected", "kf_lane_shift"}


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


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def simulate(scenario: Scenario, controller: SteeringController | None = None, seed: int = 0,
             settings: SimSettings | None = None,
             perception: Perception | None = None,
             observer: Callable[[TickRecord], None] | None = None,
             estimator=None,
             faults: FaultPlan | None = None,
             pipeline: Pipeline | None = None) -> RunResult:
    """Run ``controller`` through ``scenario`` in closed loop.

    Parameters
    ----------
    scenario : Scenario
    controller : SteeringController, optional
        Reset with a seed derived from ``seed`` before the run; leave it out when giving
        ``pipeline`` (whose controller it is).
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
    estimator : LaneKalmanFilter, optional
        Lane-state filter (:mod:`hybrid_drive.estimators`) between perception and the paper's
        algorithms and controllers; it reads the raw labels (dropouts as NaN, no hold) and its
        estimate replaces the perceived lane distances, heading and lane state (obstacle
        distances stay perceived).
    faults : hybrid_drive.faults.FaultPlan, optional
        Injected faults: perception faults act between perception and the pipeline, the
        actuator lag on the simulated car (the controllers keep the nominal model); policy
        and NMPC faults act in the arbiter that holds the same plan. Reset with a seed
        derived from ``seed``.
    pipeline : Pipeline, optional
        The car-side pipeline, as the run's composition built it
        (:func:`hybrid_drive.runs.run_by_name`: tracker, cognitive settings, filter); without
        it, one is built from ``controller``, ``estimator``, the perception's network (a mode
        that renders) and ``settings``.

    Returns
    -------
    RunResult
    """
    loop = ClosedLoop(scenario, controller, seed, settings, perception, observer, estimator,
                      faults, pipeline)
    while not loop.done:
        loop.act(loop.controller.step(loop.observe()))
    return loop.result()


class ClosedLoop:
    """:func:`simulate` one tick at a time: :meth:`observe` begins a tick and returns the
    controller's observation, :meth:`act` ends it with a steering command.

    :func:`simulate` steps its controller between the two; the Gymnasium environment
    (:mod:`hybrid_drive.envs`) lets an outside agent steer there instead, so a run through
    the environment is the same run. The parameters are :func:`simulate`'s; ``controller``
    (or the pipeline's) is reset with the run's seed but stepped by the caller.

    Attributes
    ----------
    controller_seed : int
        The seed the run's controller was reset with (derived from ``seed``).
    scene : Scene
        The world of the tick last observed.
    images : numpy.ndarray or None
        That tick's three camera images, (3, H, W, 3) BGR uint8, when the perception mode
        renders them (None otherwise).
    collisions, departures : int
        Collisions and lane departures so far (counted as a tick is observed).
    completed, done : bool
        The car reached the end position; the run is over.
    """

    def __init__(self, scenario: Scenario, controller: SteeringController | None = None,
                 seed: int = 0, settings: SimSettings | None = None,
                 perception: Perception | None = None,
                 observer: Callable[[TickRecord], None] | None = None, estimator=None,
                 faults: FaultPlan | None = None, pipeline: Pipeline | None = None) -> None:
        settings = settings or SimSettings()
        self._wall0 = time.perf_counter()
        vp, cog = settings.vehicle, settings.cognitive
        seq = np.random.SeedSequence(seed)
        world_rng = np.random.default_rng(seq.spawn(1)[0])
        controller_seed = int(seq.generate_state(1)[0])
        perception = perception or TruthPerception()
        perception.reset(int(seq.spawn(1)[0].generate_state(1)[0]))
        renders = bool(perception.renders)
        if pipeline is None:
            if controller is None:
                raise ValueError("simulate needs a controller or a pipeline")
            pipeline = Pipeline(controller, vp, perception.rig, cog, estimator,
                                perception.model if renders else None, settings.control_dt_s,
                                settings.hold_s)
        elif (controller is not None and controller is not pipeline.controller) \
                or estimator is not None:
            raise ValueError("give the controller and the estimator inside the pipeline, not "
                             "beside it")
        pipeline.reset(controller_seed)
        self.controller_seed = controller_seed
        if faults is not None:
            faults.reset(int(seq.spawn(1)[0].generate_state(1)[0]))

        road = Road(scenario.road)
        self.obstacles = [Obstacle(spec, float(world_rng.uniform(*spec.reveal_time_s)))
                          for spec in scenario.obstacles]
        s0, d0 = scenario.start_s_m, road.lane_centre_d(scenario.start_lane)
        x0, y0 = road.to_cartesian(s0, d0)
        state = np.zeros(STATE_SIZE)
        state[X], state[Y] = float(x0), float(y0)
        state[YAW] = float(road.heading_at(s0))
        state[SPEED] = scenario.desired_speed_mps
        real = faults.vehicle_params(vp) if faults is not None else vp
        plant = settings.plant
        self.vehicle = Vehicle(real, plant.model or scenario.vehicle_model,
                               settings.physics_dt_s, state,
                               plant.friction or scenario.road_friction, plant.steer_offset_rad,
                               plant.crosswind_n, plant.kinematic_understeer)
        if plant.start_trimmed:
            try:
                self.vehicle.trim(float(road.curvature_at(s0)))
            except ValueError as exc:
                raise ValueError(f"the start cannot be trimmed: {exc}; plant.start_trimmed="
                                 f"false starts the car with the wheel straight") from None
        self.scenario, self.seed, self.settings, self.road = scenario, seed, settings, road
        self.perception, self.pipeline, self.faults, self.observer = (perception, pipeline,
                                                                      faults, observer)
        self.controller, self.estimator = pipeline.controller, pipeline.estimator
        self._nav = _Navigator(scenario.navigation)
        self._substeps = int(round(settings.control_dt_s / settings.physics_dt_s))
        self._n_ticks = int(math.ceil(scenario.duration_s / settings.control_dt_s - 1e-9)) + 1
        self._rows: list[tuple] = []
        self._sources: list[str] = []
        self._diagnostics: list[dict] = []
        self.lane_changes: list[LaneChange] = []
        self.collisions = self.departures = 0
        self.completed = self.done = False
        self._was_off = False
        self._hint = -1
        self._vehicles, self._n_revealed = (), 0
        self._any_moving = any(ob.spec.speed_mps > 0 for ob in self.obstacles)
        self._prev_lane = road.lane_of(d0)
        self._fine = [self.vehicle.lat_accel]
        self._tick = 0
        self._pending = None
        self.scene, self.images = None, None

    def observe(self) -> ControlObservation:
        """Begin the next tick (steps 1-3 of the module docstring): the controller's
        observation.

        Raises
        ------
        RuntimeError
            The run is over, or the last observation has not been acted on.
        """
        if self.done or self._pending is not None:
            raise RuntimeError("the run is over" if self.done else
                               "act on the last observation before the next one")
        vp, road, faults, pipeline = (self.settings.vehicle, self.road, self.faults,
                                      self.pipeline)
        perception, estimator = self.perception, self.estimator
        st = self.vehicle.state
        t = self._tick * self.settings.control_dt_s
        s, d, road_heading, self._hint = road.to_frenet(st[X], st[Y], self._hint)
        for ob in self.obstacles:
            ob.update(t, self.settings.control_dt_s, s)
        heading = _wrap(st[YAW] - road_heading)
        kappa = road.sample_curvature(self._hint)
        ahead = road.curvature_ahead(self._hint, CURVATURE_PREVIEW_STEP_M, _PREVIEW_COUNT)

        off = wheels_off_road(d, heading, vp.cg_to_front_m, vp.cg_to_rear_m, vp.track_m,
                              road.lanes * road.lane_width)
        self.departures += off and not self._was_off
        self._was_off = off
        hit = _collides(st, vp.footprint_offset_m, vp, road, self.obstacles, s)
        self.collisions += hit

        revealed = sum(ob.revealed for ob in self.obstacles)
        if revealed != self._n_revealed or self._any_moving:  # stopped ones stay put
            self._vehicles, self._n_revealed = obstacle_vehicles(self.obstacles, road), revealed
        scene = Scene(road, st[X], st[Y], st[YAW], s, d, heading, self._hint, self._vehicles)
        g_navi = self._nav.command(t, s)
        map_kappa, ahead = (faults.map_curvature(t, kappa, ahead) if faults is not None
                            else (kappa, ahead))
        reading = dict(speed=st[SPEED], yaw_rate=st[YAW_RATE], steer=st[STEER], nav=g_navi,
                       curvature=map_kappa, curvature_ahead=ahead,
                       desired_speed=self.scenario.desired_speed_mps)
        self.scene = scene
        self.images = perception.render(scene) if perception.renders else None
        if self.images is not None and faults is None:
            pending = pipeline.observe(t, images=self.images, **reading)
        else:
            seen = pipeline.perceive(self.images, map_kappa) if self.images is not None \
                else perception.perceive(scene)
            if isinstance(seen, LaneView):
                if estimator is not None:
                    raise ValueError(f"the {estimator.name} estimator needs camera labels; the "
                                     f"{perception.name} perception gives none")
                if faults is not None and any(k in PERCEPTION_KINDS for k in faults.kinds):
                    raise ValueError(f"perception faults need camera labels; the "
                                     f"{perception.name} perception gives none")
                pending = pipeline.observe(t, view=seen, **reading)
            else:
                if faults is not None:
                    seen = faults.percept(t, seen, perception.rig)
                pending = pipeline.observe(t, percept=seen, **reading)
        self._pending = (pending, t, s, d, heading, kappa, scene, g_navi, off, hit)
        return pending.obs

    def act(self, command: SteeringCommand) -> None:
        """End the tick with ``command`` (the controller's for the last observation): log it
        and move the car over the tick (steps 4-5).

        Raises
        ------
        RuntimeError
            No observation is waiting for a command.
        """
        if self._pending is None:
            raise RuntimeError("observe before acting")
        pending, t, s, d, heading, kappa, scene, g_navi, off, hit = self._pending
        self._pending = None
        road, faults = self.road, self.faults
        out = self.pipeline.finish(pending, command)
        plan, view, est, cmd = out.plan, out.view, out.estimate, out.command
        lane_changes = self.lane_changes
        lane = road.lane_of(d)
        if lane != self._prev_lane and lane_changes and math.isnan(lane_changes[-1].crossed_t):
            lane_changes[-1].crossed_t = t
        self._prev_lane = lane
        if out.started_change is not None:
            lane_changes.append(LaneChange(out.started_change, t))
        if plan.completed is not None:
            if not lane_changes or math.isfinite(lane_changes[-1].complete_t):
                lane_changes.append(LaneChange(plan.completed, t))  # begun and done at once
            lane_changes[-1].complete_t = t
            self._nav.completed(plan.completed, t, s)
        if est is None:
            est_row = _NO_ESTIMATE
        else:
            est_row = (est.offset, est.heading, est.lane_width, est.curvature,
                       math.sqrt(est.covariance[0, 0]), math.sqrt(est.covariance[1, 1]),
                       math.sqrt(est.covariance[2, 2]), math.sqrt(est.covariance[3, 3]),
                       int(est.healthy), est.nis, est.nis_dof, est.accepted, est.rejected,
                       est.lane_shift, est.slip)
        lateral_error = self._lateral_error(d, plan.d_o)
        st, vehicle = self.vehicle.state, self.vehicle
        steer_cmd, v_cmd = out.steer, out.speed
        self._rows.append((t, st[X], st[Y], st[YAW], st[SPEED], st[STEER], float(cmd.steer),
                           st[YAW_RATE], vehicle.lat_accel, s, d, heading, lane, int(g_navi),
                           int(plan.intention), plan.d_o, lateral_error, v_cmd, view.o_c,
                           view.o_l, view.o_r, int(off), int(hit),
                           d - road.lane_centre_d(min(max(lane, 0), road.lanes - 1)),
                           -0.5 * (view.d_m_left + view.d_m_right), view.heading, out.held,
                           out.perception_age_s, int(out.healthy),
                           len(faults.active_kinds(t)) if faults is not None else 0,
                           road.lane_width, kappa) + est_row)
        if self.observer is not None:
            self.observer(TickRecord(t, scene, np.array(st), vehicle.lat_accel, steer_cmd,
                                     v_cmd, out.cmap, out.percept))
        self._sources.append(out.source)
        self._diagnostics.append(cmd.diagnostics)
        self._tick += 1
        if hit:
            self.done = True
        elif s >= self.scenario.end_s:
            self.completed = self.done = True
        elif self._tick >= self._n_ticks:
            self.done = True
        else:
            vehicle.advance(steer_cmd, v_cmd, self._substeps, self._fine)

    def _lateral_error(self, d: float, d_o: float) -> float:
        """The truth error to the target: the car's lateral position ``d`` to the centre of the
        real lane that the perceived D_o points to [m] (NaN without a target)."""
        if not math.isfinite(d_o):
            return math.nan
        road = self.road
        return d - road.lane_centre_d(min(max(road.lane_of(d + d_o), 0), road.lanes - 1))

    def truth(self) -> dict:
        """The simulator's truth at the tick last observed: ``lateral_error`` [m] (to the
        target lane's centre), ``heading_error`` [rad] (to the road), ``curvature`` [1/m],
        ``lat_accel`` [m/s^2], ``d`` [m] (across the road) and ``s`` [m] (along it)."""
        if self._pending is None:
            raise RuntimeError("observe first")
        pending, t, s, d, heading, kappa = self._pending[:6]
        return {"lateral_error": self._lateral_error(d, pending.plan.d_o),
                "heading_error": heading, "curvature": kappa,
                "lat_accel": self.vehicle.lat_accel, "d": d, "s": s}

    def last_row(self) -> dict:
        """The last finished tick's log row by :data:`LOG_COLUMNS` name (empty before the
        first)."""
        if not self._rows:
            return {}
        return dict(zip((name for name, _ in LOG_COLUMNS), self._rows[-1]))

    def result(self) -> RunResult:
        """The run so far (the whole run once :attr:`done`)."""
        log = _columns(self._rows, self._sources, self._diagnostics)
        dt = self.settings.physics_dt_s
        return RunResult(scenario=self.scenario, seed=self.seed, controller=self.controller.name,
                         log=log, obstacles=self.obstacles, lane_changes=self.lane_changes,
                         collisions=self.collisions, lane_departures=self.departures,
                         completed=self.completed,
                         sim_time_s=float(log["t"][-1]) if self._rows else 0.0,
                         wall_time_s=time.perf_counter() - self._wall0, road=self.road,
                         settings=self.settings,
                         fine_log={"t": np.arange(len(self._fine)) * dt,
                                   "lat_accel": np.array(self._fine)})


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
    for key in sorted({k for diag in diagnostics for k, v in diag.items() if isinstance(v, str)}):
        log[f"diag_{key}"] = np.array([diag.get(key, "") for diag in diagnostics], dtype=object)
    # sequences (an MPC's predicted path) become one list per tick (a Parquet list column)
    lists = sorted({k for diag in diagnostics for k, v in diag.items()
                    if isinstance(v, (list, tuple))})
    for key in lists:
        column = np.empty(len(diagnostics), dtype=object)
        column[:] = [list(map(float, diag.get(key, ()))) for diag in diagnostics]
        log[f"diag_{key}"] = column
    return log
