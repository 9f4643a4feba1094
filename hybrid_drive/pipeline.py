"""The car-side entry point: one call per control tick from images (or labels) to commands.

:class:`Pipeline` is what a car's control loop or a ROS node calls each tick with the three
camera images, the vehicle's own readings and the navigation command; it returns the steering
and speed commands with their diagnostics. The simulator calls the same object every tick
(``--perception cnn`` with the rendered images, the other modes with their labels), so what
the tests drive is what would run on the car.

One tick (paper sec. III):

1. the perception network regresses X for the three views (when images are given);
2. a stale reading (a frozen frame: the same image bytes again; or one delivered more than
   ``max_reading_age_s`` after its capture) counts as no reading, and so does a middle
   camera that reports no lane (the car is always in a lane: a network that cannot see it,
   in a black, white or noise image, says so through its confidence); a camera without a
   reading is held at its last one up to ``hold_s``; the time since the oldest camera in use
   last delivered a fresh reading is the perception age of :class:`TickOutput` (infinite
   before a camera's first reading, so a pipeline that has never seen its lane is not
   healthy);
3. eq. 2-6 give the basic cognitive map; the lane filter (if any) replaces the lane distances
   and heading by its estimate; the obstacle tracker (:mod:`hybrid_drive.tracking`, if any)
   replaces the obstacle gaps by the confirmed ones;
4. Algorithm 1 gives D_i, Algorithm 2 gives D_o, traffic knowledge gives the speed command.
   No lane change begins while perception is not healthy (stale, or the filter unhealthy):
   Algorithm 1's change becomes "brake and stay in lane" until it is; a change in progress
   goes on (Algorithm 2 carries it through);
5. the steering controller (any registered one, the ``arbiter`` included) steps on the
   :class:`~hybrid_drive.types.ControlObservation`; its ``max_speed`` caps the speed command.

:meth:`Pipeline.step` is :meth:`~Pipeline.observe` (steps 1-4), the controller, and
:meth:`~Pipeline.finish`; the Gymnasium environment calls the two halves and lets its agent
steer between them.

Example
-------
>>> from hybrid_drive.models.perception_cnn import load_perception
>>> from hybrid_drive.pipeline import Pipeline
>>> from hybrid_drive.registry import make_controller
>>> pipe = Pipeline(make_controller("arbiter"),
...                 perception_model=load_perception())                 # doctest: +SKIP
>>> out = pipe.step(t, images=frames, speed=v, yaw_rate=r, steer=delta)      # doctest: +SKIP
>>> out.steer, out.speed, out.source, out.reason, out.healthy                # doctest: +SKIP
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from .camera import CameraRig
from .cognitive import (CognitiveSettings, LaneChangePlanner, PlanStep, driving_intention,
                        speed_command)
from .controllers import SteeringController
from .geometry import LaneView, Percept, basic_cognitive_map
from .tracking import ObstacleTracker
from .types import (CognitiveMap, ControlObservation, Intention, LaneState, NavCommand,
                    SteeringCommand)
from .vehicle_params import VehicleParams


@dataclass(slots=True)
class TickOutput:
    """What one :meth:`Pipeline.step` returns.

    Attributes
    ----------
    steer : float
        Steering command [rad] (the current angle when the controller's is not finite).
    speed : float
        Speed command [m/s].
    source : str
        Controller whose command is sent (the arbiter names the active one).
    reason : str
        Why that controller is active (the arbiter's reason; empty for a plain controller).
    healthy : bool
        Perception fresh and the estimate (if any) healthy.
    command : SteeringCommand
        The controller's full output (diagnostics included).
    cmap : CognitiveMap
        The cognitive map the controller saw.
    view : LaneView
        The perceived basic cognitive map (before the filter), its obstacle gaps those of the
        tracker (if any).
    lane : LaneState
        The lane state handed to the controller.
    plan : PlanStep
        Algorithm 2's output of the tick.
    started_change : Intention or None
        The lane change Algorithm 2 began this tick.
    estimate : LaneEstimate or None
        The filter's output (None without a filter or for a camera-less map).
    percept : Percept or None
        The raw perception output of the tick.
    held : int
        Cameras held at their last reading this tick.
    perception_age_s : float
        Age of the oldest camera reading in use [s].
    """

    steer: float
    speed: float
    source: str
    reason: str
    healthy: bool
    command: SteeringCommand
    cmap: CognitiveMap
    view: LaneView
    lane: LaneState
    plan: PlanStep
    started_change: Intention | None
    estimate: object | None
    percept: Percept | None
    held: int
    perception_age_s: float


@dataclass(slots=True)
class PendingTick:
    """A tick between :meth:`Pipeline.observe` and :meth:`Pipeline.finish`.

    Attributes
    ----------
    obs : ControlObservation
        What the controller steps on.
    speed_cmd : float
        Traffic knowledge's speed command [m/s] (before the controller's cap).
    healthy, view, plan, started_change, estimate, percept, held
        As in :class:`TickOutput`.
    """

    obs: ControlObservation
    speed_cmd: float
    healthy: bool
    view: LaneView
    plan: PlanStep
    started_change: Intention | None
    estimate: object | None
    percept: Percept | None
    held: int


class _Freshness:
    """Stale readings out, dropped cameras held, and the age of what is used.

    A camera's reading is stale when its frame is frozen (the same image bytes again: with
    sensor noise no two real frames are equal) or older than ``max_age_s``
    (:attr:`Percept.age_s`, a late delivery); a stale reading counts as no reading. A camera
    without a reading is held at its last one for at most ``ticks`` ticks. The age is the time
    since the oldest camera in use last delivered a fresh reading.
    """

    def __init__(self, ticks: int, dt: float, max_age_s: float) -> None:
        self.ticks, self.dt, self.max_age_s = ticks, dt, max_age_s
        self._last: list = [None, None, None]
        self._age = [math.inf, math.inf, math.inf]  # ticks since the last fresh reading
        self._frozen = [False, False, False]
        self._frames: list = [None, None, None]  # the last image of each camera, as bytes

    def images(self, images) -> None:
        """Note this tick's images (before :meth:`fresh`), to see frozen frames (compared
        byte for byte: a copy and a ``memcmp`` that stops at the first difference)."""
        for i in range(3):
            frame = images[i].tobytes()
            self._frozen[i] = frame == self._frames[i]
            self._frames[i] = frame

    def fresh(self, percept: Percept) -> Percept:
        """``percept`` with the stale cameras' readings as NaN (no reading), and a middle
        camera without its lane as a camera without a reading."""
        stale = [f or percept.age_s > self.max_age_s for f in self._frozen]
        self._frozen = [False, False, False]
        blind = not percept.lane[1]
        if not any(stale) and not blind:
            return percept
        x, lane = percept.x.copy(), percept.lane.copy()
        x[np.array(stale)] = np.nan
        if blind:
            x[1], lane[1] = np.nan, True
        return Percept(x, lane, percept.obstacle, percept.age_s)

    def __call__(self, percept: Percept) -> tuple[Percept, int, float]:
        """(the percept with held cameras filled in, cameras held, age [s])."""
        x, obstacle = percept.x, percept.obstacle
        held = 0
        for i in range(3):
            if not percept.lane[i]:
                self._last[i] = None
                self._age[i] = 0
            elif np.isnan(x[i]).all():
                last = self._last[i]
                if last is not None and self._age[i] < self.ticks:
                    if held == 0:
                        x, obstacle = x.copy(), obstacle.copy()
                    x[i], obstacle[i] = last
                    held += 1
                self._age[i] += 1
            else:
                self._last[i] = (x[i].copy(), bool(obstacle[i]))
                self._age[i] = 0
        age = max(self.dt * max(self._age), percept.age_s if not np.isnan(x).all() else 0.0)
        if held:
            percept = Percept(x, percept.lane, obstacle, percept.age_s)
        return percept, held, age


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


@dataclass
class Pipeline:
    """Images (or labels) and vehicle readings in, steering and speed commands out.

    Parameters
    ----------
    controller : SteeringController
        Any registered controller; the ``arbiter`` for a learned policy behind a fallback.
    vehicle : VehicleParams, optional
        The car (obstacle gaps are to its front bumper).
    rig : CameraRig, optional
        Calibration of the three cameras (default rig).
    cognitive : CognitiveSettings, optional
        Settings of Algorithms 1-2 and of the speed command.
    estimator : LaneKalmanFilter, optional
        Lane-state filter between perception and control.
    perception_model : PerceptionModel, optional
        The perception network for :meth:`step` with ``images``
        (:func:`hybrid_drive.models.load_perception` loads the committed weights).
    control_dt_s : float
        Control period [s].
    hold_s : float
        Longest time a camera that delivers nothing is held at its last reading [s].
    max_reading_age_s : float
        A reading delivered later than this after its capture is not used (as a frozen frame
        is not) [s].
    max_perception_age_s : float
        Perception older than this is not fresh (``healthy`` False) [s].
    tracker : ObstacleTracker or None
        Obstacle confirmation between perception and Algorithm 1 (default on; None feeds the
        raw obstacle readings, as the paper does).
    """

    controller: SteeringController
    vehicle: VehicleParams = field(default_factory=VehicleParams)
    rig: CameraRig = field(default_factory=CameraRig)
    cognitive: CognitiveSettings = field(default_factory=CognitiveSettings)
    estimator: object | None = None
    perception_model: object | None = None
    control_dt_s: float = 0.05
    hold_s: float = 0.5
    max_reading_age_s: float = 0.1
    max_perception_age_s: float = 0.25
    tracker: ObstacleTracker | None = field(default_factory=ObstacleTracker)

    def __post_init__(self) -> None:
        self.front_m = 0.5 * self.vehicle.length_m + self.vehicle.footprint_offset_m
        for name in ("max_reading_age_s", "max_perception_age_s"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be >= 0 s, got {value!r}")
        self.reset()

    def reset(self, seed: int | None = None) -> None:
        """Forget all state (planner, hold, filter, controller) before a new drive."""
        self._planner = LaneChangePlanner(self.cognitive.straddle_margin_m)
        self._width = math.nan  # last measured lane width, for ticks without a measurement
        # without a filter, perception's last ego-lane offset [m]; with one, perception's lane
        # relative to the filter's after the last tick (LaneEstimate.perception_lane)
        self._ego = (math.nan, 0)
        self._fresh = _Freshness(int(round(self.hold_s / self.control_dt_s)), self.control_dt_s,
                                 self.max_reading_age_s)
        if self.estimator is not None:
            self.estimator.reset()
        if self.tracker is not None:
            self.tracker.reset()
        self.controller.reset(seed)

    def perceive(self, images: np.ndarray, curvature: float = 0.0) -> Percept:
        """The perception network's reading of one tick's three images (step 1 alone; a
        frozen frame is noted here); ``curvature``: the navigation map's at the car [1/m],
        which a network with anchors on the paint reads its lines with.

        Raises
        ------
        ValueError
            No perception model, or images that are not three uint8 BGR images of the rig's
            size.
        """
        if self.perception_model is None:
            raise ValueError("perceive needs a perception_model")
        width, height = self.rig.image_size
        images = np.asarray(images)
        if images.dtype != np.uint8 or images.shape != (3, height, width, 3):
            raise ValueError(f"images must be three {height} x {width} BGR uint8 images "
                             f"(3, {height}, {width}, 3), left, middle, right; got "
                             f"{images.dtype} {images.shape}")
        self._fresh.images(images)
        return self.perception_model.perceive_images(images, curvature)

    def _ego_lane_shift(self, view: LaneView, est) -> int:
        """+1 / -1 when perception's ego lane became the one to its left / right this tick.

        With a filter, from its crossing and its association of perception's lanes; without,
        from a jump of the perceived offset by more than half a lane width (the offset is
        continuous but at a crossing, where it changes sign by a lane width)."""
        if est is not None:
            shift = est.lane_shift + est.perception_lane - self._ego[1]
            self._ego = (math.nan, est.perception_lane)
            return int(shift)
        offset = -0.5 * (view.d_m_left + view.d_m_right)
        last, _ = self._ego
        if not math.isfinite(offset):
            return 0
        self._ego = (offset, 0)
        width = view.d_m_left - view.d_m_right
        if not (math.isfinite(last) and math.isfinite(width)) or abs(offset - last) < 0.5 * width:
            return 0
        return 1 if offset < last else -1

    def _tracked(self, view: LaneView, percept: Percept, est, travelled_m: float) -> LaneView:
        """``view`` with the tracker's confirmed obstacle gaps: a camera's reading is trusted
        when it is fresh (not held, frozen or late) and, with a filter, its lines passed the
        filter's gate; the tracks move with a lane crossing."""
        self.tracker.shift(self._ego_lane_shift(view, est))
        consistent = est.views_consistent if est is not None else (True, True, True)
        trusted = tuple(not np.isnan(percept.x[i]).all() and consistent[i] for i in range(3))
        o_l, o_c, o_r = self.tracker.step((view.o_l, view.o_c, view.o_r), trusted,
                                          tuple(bool(v) for v in percept.lane), travelled_m)
        return replace(view, o_c=o_c, o_l=o_l, o_r=o_r)

    def observe(self, t: float, *, speed: float, yaw_rate: float, steer: float,
                images: np.ndarray | None = None, percept: Percept | None = None,
                view: LaneView | None = None, nav: NavCommand = NavCommand.STAY,
                curvature: float = 0.0, curvature_ahead=(),
                desired_speed: float = 40.0 / 3.6) -> PendingTick:
        """The first half of :meth:`step`: everything up to the controller's observation
        (steps 1-4 of the module docstring). Hand the controller's command for it to
        :meth:`finish`; an outside agent (the Gymnasium environment) steers between the two.

        Parameters
        ----------
        t : float
            Time [s].
        speed, yaw_rate, steer : float
            The car's speed [m/s], yaw rate [rad/s] and road-wheel angle [rad].
        images : numpy.ndarray, optional
            (3, 240, 320, 3) BGR uint8: left, middle, right camera (needs a perception model).
        percept : Percept, optional
            The paper's X per view, instead of images (labels, or a perception of your own).
        view : LaneView, optional
            A basic cognitive map, instead of images or labels (no camera stage, no filter).
        nav : NavCommand
            G_navi from the navigation.
        curvature : float
            Road curvature from the navigation map [1/m] (eq. 2-6 give none).
        curvature_ahead : sequence of float
            The map's curvature ahead, every ``CURVATURE_PREVIEW_STEP_M`` along the road
            [1/m] (:attr:`~hybrid_drive.types.ControlObservation.curvature_ahead`); may be
            empty.
        desired_speed : float
            Cruise speed [m/s].

        Returns
        -------
        PendingTick
            The controller's observation (``obs``) and what :meth:`finish` needs.
        """
        if sum(v is not None for v in (images, percept, view)) != 1:
            raise ValueError("give exactly one of images, percept and view")
        dt, cog = self.control_dt_s, self.cognitive
        held, age, est = 0, 0.0, None
        if images is not None:
            percept = self.perceive(images, curvature)
        if percept is not None:
            percept = self._fresh.fresh(percept)
            used, held, age = self._fresh(percept)
            view = basic_cognitive_map(used, self.rig, self.front_m)
            if self.estimator is not None:  # the filter sees the raw labels, dropouts as NaN
                est = self.estimator.step(percept, speed, yaw_rate, steer, dt)
            if self.tracker is not None:
                view = self._tracked(view, percept, est, speed * dt)
        elif self.estimator is not None:
            raise ValueError(f"the {self.estimator.name} estimator needs camera labels; a "
                             f"basic cognitive map gives none")
        mapview = view if est is None else _estimated_view(est, view, percept.lane)
        healthy = (est is None or est.healthy) and age <= self.max_perception_age_s
        wanted = driving_intention(nav, view.o_c, view.o_l, view.o_r, cog.safety_distance(speed))
        if not healthy and wanted in (Intention.CHANGE_LEFT, Intention.CHANGE_RIGHT):
            wanted = Intention.BRAKE_STAY  # no manoeuvre begins on a map that is not trusted
        planner = self._planner
        was_changing = planner.changing
        plan = planner.step(wanted, mapview.d_m_left, mapview.d_m_right, mapview.d_l_left,
                            mapview.d_l_right, mapview.d_r_left, mapview.d_r_right)
        started = planner.changing if planner.changing not in (None, was_changing) else None
        v_cmd = speed_command(view.o_c, plan.intention, desired_speed, cog)
        cmap = CognitiveMap(mapview.d_m_left, mapview.d_m_right, mapview.d_l_left,
                            mapview.d_l_right, mapview.d_r_left, mapview.d_r_right,
                            mapview.heading, view.o_c, view.o_l, view.o_r, curvature,
                            plan.intention, speed, yaw_rate, steer, plan.d_o)
        if est is None:
            width = view.d_m_left - view.d_m_right
            if math.isfinite(width):
                self._width = width
            lane = LaneState(offset=-0.5 * (view.d_m_left + view.d_m_right),
                             heading=view.heading, lane_width=self._width, curvature=curvature,
                             healthy=healthy)
        else:
            lane = LaneState(est.offset, est.heading, est.lane_width,
                             est.curvature if self.estimator.settings.curvature else curvature,
                             est.covariance[:4, :4], est.healthy)
        obs = ControlObservation(t, cmap, lane, speed, steer, dt, age,
                                 tuple(float(k) for k in curvature_ahead))
        return PendingTick(obs, v_cmd, healthy, view, plan, started, est, percept, held)

    def finish(self, pending: PendingTick, cmd: SteeringCommand) -> TickOutput:
        """The second half of :meth:`step`: the tick's output for the controller's command
        ``cmd`` on ``pending.obs``."""
        obs = pending.obs
        u = float(cmd.steer)
        return TickOutput(steer=u if math.isfinite(u) else obs.steer,
                          speed=max(0.0, min(pending.speed_cmd, cmd.max_speed)),
                          source=cmd.source or self.controller.name,
                          reason=str(cmd.diagnostics.get("reason", "")),
                          healthy=pending.healthy, command=cmd, cmap=obs.cmap,
                          view=pending.view, lane=obs.lane, plan=pending.plan,
                          started_change=pending.started_change, estimate=pending.estimate,
                          percept=pending.percept, held=pending.held,
                          perception_age_s=obs.perception_age_s)

    def step(self, t: float, **inputs) -> TickOutput:
        """One control tick: :meth:`observe`, the controller, :meth:`finish`.

        Parameters
        ----------
        t : float
            Time [s].
        **inputs
            The readings of :meth:`observe` (``speed``, ``yaw_rate``, ``steer``, one of
            ``images`` / ``percept`` / ``view``, ``nav``, ``curvature``, ``curvature_ahead``,
            ``desired_speed``).

        Returns
        -------
        TickOutput
        """
        pending = self.observe(t, **inputs)
        return self.finish(pending, self.controller.step(pending.obs))
