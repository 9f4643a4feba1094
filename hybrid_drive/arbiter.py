"""Runtime assurance (Simplex) between the learned LSTM policy and the NMPC.

Every tick both controllers compute a command on the same cognitive map and the same D_o
(side by side, both logged). The learned command passes only while the safety check below
holds; otherwise the NMPC's command is sent; when the NMPC fails too, or perception has been
unhealthy too long, a minimal-risk manoeuvre (hold the lane with the LQR law, brake to a stop)
takes over.

Safety check of a learned command u (in the target-lane frame of
:mod:`hybrid_drive.planners.lateral`):

1. health: the map and D_o finite, the lane estimate healthy, perception fresh
   (:attr:`~hybrid_drive.types.ControlObservation.perception_age_s` within the limit);
2. the command: finite, within the steering limit and the lateral-acceleration limit
   (v^2 tan(u) / L);
3. the predicted path: from the state at the end of the actuation delay, u is held for
   ``commit_s`` (the time the arbiter needs to notice and hand over), then the NMPC plans its
   recovery from the state that results (a second NMPC, the same problem and solver); the
   whole path must keep the car's footprint inside the lane corridor (the ego lane, and the
   target lane during a change), clear of the perceived obstacles (stopped, ``obstacle_half_
   width_m`` either side of their lane's centre, from their gap on), within the steering,
   steering-rate and lateral-acceleration limits, and the recovery solve must succeed. So the
   check is Simplex's recoverability condition: after u, the safety controller can still keep
   the car safe. The learned policy's own future commands are not predicted (they depend on
   maps not yet seen). Both predictions carry the NMPC's disturbance estimate (offset-free
   MPC, :mod:`~hybrid_drive.planners.disturbance`): the car they predict is the one measured.

The NMPC drives with R79's comfort envelope (0.8 m/s^2, approach angle 0.18 rad). When the
arbiter has given it the car and its own plan of the tick fails the same path check (an
obstacle too close for that envelope, typically after a learned command drifted the wrong way),
an emergency NMPC with a wider envelope (``emergency_lateral_accel_mps2``,
``emergency_heading_rad``; solved from the first tick of a conflict on, cold from a rollout
and warm after, so it has converged by the time it may drive; its delay compensation follows
the commands sent on every tick) drives instead, for as long as the comfort plan fails or the
heading is beyond the comfort bound (``diag_emergency``).
Only an obstacle conflict on a healthy, fresh map, seen ``emergency_ticks`` ticks in a row,
counts: on a corrupted map (phantom obstacles, misplaced lanes) a swerve does more harm than
the comfort plan (docs/decisions.md). The obstacles it sees are the pipeline's confirmed ones
(:mod:`hybrid_drive.tracking`): with raw readings it swerved at phantoms the lane filter
accepted. On by default; ``ArbiterSettings(emergency=False)`` drives with the comfort
envelope alone.

The NMPC "fails" when its solve fails (or a fault says so), and when it fails while its solves
succeed: the fallback monitor (:mod:`~hybrid_drive.fallback_monitor`) compares its plans'
predictions with the offset the car then has, and a lasting divergence starts the minimal-risk
manoeuvre for the rest of the run (``mpc_diverging``; the LQR law steers). Perception that has
been unhealthy for ``blind_s``, and a D_o that points into no perceived lane (a corrupted map
can send Algorithm 2's target off the road), also trigger the minimal-risk manoeuvre: neither
controller can be given the target then. Its steering is the NMPC on the ego lane's centre
(the LQR law if the NMPC failed), within ``minimal_risk_steer_rad`` of the curve's
feed-forward, and the speed command is capped at 0. Switching back to the learned policy
needs ``return_ticks`` consecutive safe ticks (hysteresis); the switch to the NMPC is
immediate. Hand-over without a steering
jerk: the NMPC always plans from the command actually sent, within its rate limit
(:meth:`~hybrid_drive.planners.lateral.RecedingHorizon.sent_instead`); a hand-back to the
learned policy moves at ``handover_rate_radps`` until it meets the learned command.

Modes: ``simplex`` (default), ``learned-only`` (the learned command always, the NMPC still
computed and logged) and ``mpc-only``. No blend mode: a weighted mean of two commands is
certified by neither check (a blend of a safe and an unsafe command can be unsafe, and the
check would have to run on every weight), so it adds no assurance over ``simplex``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace

import numpy as np

from ._checks import require_int_at_least, require_non_negative, require_positive
from .controllers import POLICY_PREFIX
from .fallback_monitor import FallbackMonitor
from .types import ControlObservation, SteeringCommand

MODES = ("simplex", "learned-only", "mpc-only")
#: The arbiter's states, as logged in ``diag_arbiter_state``.
LEARNED, MPC, MINIMAL_RISK = 0, 1, 2


@dataclass(frozen=True)
class ArbiterSettings:
    """Settings of :class:`Arbiter`.

    Attributes
    ----------
    mode : str
        ``simplex``, ``learned-only`` or ``mpc-only``.
    commit_s : float
        How long the checked learned command is held before the NMPC's recovery [s].
    corridor_margin_m : float
        Least distance between the car's footprint and the corridor's edges [m].
    obstacle_half_width_m : float
        Half width of a perceived obstacle about its lane's centre [m] (the map has no
        obstacle width).
    obstacle_margin_m : float
        Least longitudinal gap to a perceived obstacle the path may close to [m].
    max_lateral_accel_mps2 : float
        Lateral-acceleration limit of the path [m/s^2]: a safety limit within the tyres' grip
        on a dry road (about 0.6 g), not the comfort limit of the NMPC's own plans.
    max_perception_age_s : float
        Perception older than this is stale [s].
    blind_s : float
        Unhealthy perception for this long starts the minimal-risk manoeuvre [s].
    return_ticks : int
        Consecutive safe ticks before the learned policy is given the car back.
    handover_rate_radps : float
        Steering rate of a hand-back to the learned policy [rad/s].
    minimal_risk_steer_rad : float
        The minimal-risk manoeuvre steers at most this far from the curve's feed-forward
        [rad]: it brakes, and a controller tuned for speed steers hard as the car slows.
    emergency_lateral_accel_mps2, emergency_heading_rad : float
        The envelope of the emergency NMPC [m/s^2, rad]: when the NMPC's own comfort plan
        (0.8 m/s^2, 0.18 rad) runs into a perceived obstacle, on a healthy map, for
        ``emergency_ticks`` ticks in a row, the NMPC drives with this one instead.
    emergency_ticks : int
        Consecutive ticks of that conflict before the emergency envelope is used.
    emergency : bool
        Use the emergency NMPC at all (default True): it clears the stopped car that the
        comfort envelope hits under a wrong-sign policy. Sound only on confirmed obstacles:
        fed raw readings it swerved at the ``wrong`` fault's phantoms (docs/arbiter-and-faults.md).
    recovery_speed_mps : float
        While the car is outside the comfort envelope (the emergency NMPC drives, or the
        heading to the lane exceeds the comfort NMPC's bound), the speed command is held at
        the present speed, but not below this [m/s]: the check and the NMPC predict at the
        present speed, and a car that speeds up under them with a large heading drifts off
        the road; the floor keeps a car that stopped that way from standing for ever.
    monitor_lookahead_s, monitor_divergence_m, monitor_ticks : float, float, int
        The fallback monitor (:mod:`~hybrid_drive.fallback_monitor`): while the NMPC drives,
        its plan's offset ``monitor_lookahead_s`` ahead is compared with the measured one when
        that time comes; a divergence beyond ``monitor_divergence_m`` on ``monitor_ticks``
        comparisons in a row is a failing fallback, and the minimal-risk manoeuvre takes the
        car for the rest of the run, steering with the LQR law (not the NMPC) [s, m, -].
    learned : str
        The learned side: ``lstm`` (the paper's policy, default) or ``policy:FILE``, a
        policy from a file (:mod:`hybrid_drive.models.external_policy`).
    """

    mode: str = "simplex"
    learned: str = "lstm"
    commit_s: float = 0.25
    corridor_margin_m: float = 0.0
    obstacle_half_width_m: float = 1.0
    obstacle_margin_m: float = 2.0
    max_lateral_accel_mps2: float = 6.0
    max_perception_age_s: float = 0.25
    blind_s: float = 1.0
    return_ticks: int = 10
    handover_rate_radps: float = 0.35
    minimal_risk_steer_rad: float = 0.1
    emergency_lateral_accel_mps2: float = 4.0
    emergency_heading_rad: float = 0.35
    emergency_ticks: int = 3
    emergency: bool = True
    recovery_speed_mps: float = 2.0
    monitor_lookahead_s: float = 1.0
    monitor_divergence_m: float = 0.5
    monitor_ticks: int = 5

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"ArbiterSettings mode must be one of {', '.join(MODES)}, "
                             f"got {self.mode!r}")
        if self.learned != "lstm" and not self.learned.startswith(POLICY_PREFIX):
            raise ValueError(f"ArbiterSettings learned must be lstm or policy:FILE, got "
                             f"{self.learned!r}")
        prefix = "ArbiterSettings "
        require_positive(self, ("max_lateral_accel_mps2", "handover_rate_radps",
                                "obstacle_half_width_m", "minimal_risk_steer_rad",
                                "emergency_lateral_accel_mps2", "emergency_heading_rad",
                                "monitor_lookahead_s", "monitor_divergence_m"),
                         prefix)
        require_non_negative(self, ("commit_s", "corridor_margin_m", "obstacle_margin_m",
                                    "max_perception_age_s", "blind_s",
                                    "recovery_speed_mps"), prefix)
        require_int_at_least(self, ("return_ticks", "emergency_ticks", "monitor_ticks"), 1,
                             prefix)


def _lanes(cmap):
    """(right edge, left edge, obstacle gap) of the ego, left and right lane in the car's frame
    (left positive) [m]; None where the lane is not seen."""
    out = []
    for lo, hi, gap in ((cmap.d_m_right, cmap.d_m_left, cmap.o_c),
                        (cmap.d_l_right, cmap.d_l_left, cmap.o_l),
                        (cmap.d_r_right, cmap.d_r_left, cmap.o_r)):
        out.append((lo, hi, gap) if math.isfinite(lo) and math.isfinite(hi) else None)
    return out


def _target_in_a_lane(cmap) -> bool:
    """D_o lies inside the ego lane or a side lane that perception sees."""
    return any(ln is not None and ln[0] <= cmap.d_o <= ln[1] for ln in _lanes(cmap))


def path_violation(y: np.ndarray, psi: np.ndarray, delta: np.ndarray, u: np.ndarray,
                   travel: np.ndarray, step_s: np.ndarray, cmap, speed: float, vehicle,
                   settings: ArbiterSettings, approaching: bool = True) -> str:
    """Why a predicted path is unsafe, or ``""`` when it is safe.

    The corridor is the ego lane and the target lane (the lane of D_o), with a side lane the
    car still straddles at the path's start while it is ``approaching`` the target (the last
    part of a change). A car that straddles a line while it moves away from its target is
    drifting out of its lane: the side lane is then not part of the corridor (an instant's
    geometry does not tell the two apart: past the line of a change the car straddles the
    lane it left, with the target on its other side, as a car that drifts does).

    Parameters
    ----------
    y, psi, delta : numpy.ndarray
        Lateral position of the centre of gravity in the car's current frame (left positive)
        [m], heading to the lane [rad] and steering angle [rad] at each point of the path.
    u : numpy.ndarray
        Commands along the path [rad]; ``u[0]`` follows the last one sent.
    travel : numpy.ndarray
        Distance driven to each point [m].
    step_s : numpy.ndarray
        Time between consecutive commands [s] (``len(u)``, the first from the last sent).
    cmap : CognitiveMap
    speed : float
        [m/s]
    vehicle : VehicleParams
    settings : ArbiterSettings
    approaching : bool, optional
        Whether the car is getting closer to its target at the path's start (default True).

    Returns
    -------
    str
        ``corridor``, ``obstacle``, ``steer_limit``, ``rate_limit``, ``lateral_accel`` or "".
    """
    if np.any(np.abs(delta) > vehicle.max_steer_rad + 1e-6) or np.any(
            np.abs(u[1:]) > vehicle.max_steer_rad + 1e-6):
        return "steer_limit"
    if np.any(np.abs(np.diff(u)) > vehicle.max_steer_rate_radps * step_s[1:] + 1e-4):
        return "rate_limit"
    lat = speed * speed * np.tan(delta) / vehicle.wheelbase_m
    if np.any(np.abs(lat) > settings.max_lateral_accel_mps2):
        return "lateral_accel"
    lanes = _lanes(cmap)
    ego = lanes[0]
    target = next((ln for ln in lanes if ln is not None and ln[0] <= cmap.d_o <= ln[1]), ego)
    front = vehicle.cg_to_front_m + 0.5 * (vehicle.length_m - vehicle.wheelbase_m)
    extent = 0.5 * vehicle.width_m + front * np.abs(np.sin(psi))
    # the corridor: the ego lane, the target lane, and a lane the car still straddles
    lo, hi = min(ego[0], target[0]), max(ego[1], target[1])
    for ln in lanes[1:] if approaching else ():
        if ln is not None and y[0] - extent[0] < ln[1] and y[0] + extent[0] > ln[0]:
            lo, hi = min(lo, ln[0]), max(hi, ln[1])
    m = settings.corridor_margin_m
    if np.any(y - extent < lo + m) or np.any(y + extent > hi - m):
        return "corridor"
    for ln in lanes:
        if ln is None or not math.isfinite(ln[2]):
            continue
        centre = 0.5 * (ln[0] + ln[1])
        near = travel > ln[2] - settings.obstacle_margin_m
        overlap = (y + extent > centre - settings.obstacle_half_width_m) & (
            y - extent < centre + settings.obstacle_half_width_m)
        if np.any(near & overlap):
            return "obstacle"
    return ""


class Arbiter:
    """The Simplex arbiter, registered as ``arbiter`` (and ``arbiter-learned-only``,
    ``arbiter-mpc-only`` for its other modes).

    Parameters
    ----------
    learned : SteeringController
        The learned policy (``lstm``).
    mpc : NonlinearMPC
        The safety controller.
    recovery : NonlinearMPC
        A second NMPC for the recovery plans of the check.
    emergency : NonlinearMPC, optional
        The NMPC with the emergency envelope; None: no emergency authority.
    lane_hold : LQR
        The minimal-risk manoeuvre's steering law (its gain; no state): on the kinematic
        model, whose state the lane's offset and heading and the steering give.
    vehicle : VehicleParams
    settings : ArbiterSettings, optional
    faults : FaultPlan, optional
        Injected policy and solver faults (:mod:`hybrid_drive.faults`).

    Notes
    -----
    Diagnostics each tick: ``learned_steer``, ``mpc_steer`` (both commands), ``arbiter_state``
    (0 learned, 1 NMPC, 2 minimal risk), ``reason`` (why: ``safe``, ``hysteresis``, a check
    failure, ``learned_nan``, ``learned_out_of_range``, ``mode``, ``mpc_failed``,
    ``mpc_diverging``, ``blind``, ``bad_target``),
    ``learned_safe``, ``mpc_status``,
    ``check_time_s``, ``emergency`` (1 while the emergency NMPC drives), ``mpc_leaving_lane``
    (1 while the NMPC's comfort band is widened for a car leaving its lane),
    ``fallback_divergence_m`` (the fallback monitor's comparison, NaN on ticks without one).
    """

    def __init__(self, learned, mpc, recovery, lane_hold, vehicle,
                 settings: ArbiterSettings | None = None, faults=None, emergency=None) -> None:
        self.learned, self.mpc, self.recovery, self.lane_hold = learned, mpc, recovery, lane_hold
        self.emergency = emergency
        self.vehicle = vehicle
        self.settings = settings or ArbiterSettings()
        self.faults = faults
        s = self.settings
        self.monitor = FallbackMonitor(s.monitor_lookahead_s, s.monitor_divergence_m,
                                       s.monitor_ticks, vehicle.actuation_delay_s)
        self.name = "arbiter" if self.settings.mode == "simplex" else \
            f"arbiter-{self.settings.mode}"
        self.reset()

    def reset(self, seed: int | None = None) -> None:
        """Forget the state: start on the NMPC, which hands over after ``return_ticks``."""
        self.learned.reset(seed)
        self.mpc.reset(seed)
        self.recovery.reset(seed)
        if self.emergency is not None:
            self.emergency.reset(seed)
        self._state = LEARNED if self.settings.mode == "learned-only" else MPC
        self._safe_run = 0
        self._unhealthy_s = 0.0
        self._last_sent: float | None = None
        self._handing_over = False
        self._conflict_ticks = 0
        self._emergency = False
        self.monitor.reset()
        self._fallback_failing = False

    # --- the check ----------------------------------------------------------------------------
    def _healthy(self, obs: ControlObservation) -> str:
        c = obs.cmap
        if not all(math.isfinite(v) for v in (c.d_o, c.d_m_left, c.d_m_right, obs.lane.heading,
                                              obs.lane.curvature)):
            return "no_map"
        if not obs.lane.healthy:
            return "estimator_unhealthy"
        if obs.perception_age_s > self.settings.max_perception_age_s:
            return "stale_perception"
        return ""

    def check(self, obs: ControlObservation, u: float, x_act: np.ndarray) -> str:
        """Why sending ``u`` now is unsafe, or ``""`` (module docstring).

        ``x_act`` is the NMPC's model state ([e_y, e_psi, delta] first) when ``u`` starts to
        act."""
        s, vp = self.settings, self.vehicle
        speed, kappa, dt = max(obs.speed, 0.0), obs.lane.curvature, obs.dt
        model, d = self.mpc.model, self.mpc.disturbance
        n_commit = max(1, int(math.ceil(s.commit_s / dt - 1e-9)))
        path = [x_act]
        x = x_act
        for _ in range(n_commit):
            x = model.step(x, u, speed, kappa, dt, d)
            path.append(x)
        if self.faults is not None and self.faults.mpc_fails(obs.t):
            return "unrecoverable"
        # the recovery has the band the fallback has now (widened while the car leaves its lane)
        self.recovery.leaving_lane = self.mpc.leaving_lane
        u_rec, states, ok, _ = self.recovery.solve(x, speed, kappa, u, d)
        if not ok or not np.isfinite(states).all():
            return "unrecoverable"
        h = self.recovery.settings.step_s
        xs = np.vstack([np.array(path), states[1:]])
        times = np.concatenate([np.arange(n_commit + 1) * dt,
                                n_commit * dt + h * np.arange(1, len(states))])
        # the first command follows the last one sent by a control period, so does the
        # recovery's first (the NMPC's own constraint), then the NMPC's steps
        commands = np.concatenate([[self._last_sent, u], u_rec])
        steps = np.concatenate([[0.0, dt, dt], np.full(len(u_rec) - 1, h)])
        y = xs[:, 0] + obs.cmap.d_o  # target frame to the car's frame
        # approaching: the learned command's own part of the path ends nearer the target
        approaching = abs(path[-1][0]) < abs(path[0][0])
        return path_violation(y, xs[:, 1], xs[:, 2], commands, speed * times, steps,
                              obs.cmap, speed, vp, s, approaching)

    def plan_violation(self, mpc, obs: ControlObservation) -> str:
        """Why ``mpc``'s plan of this tick is unsafe (``no_plan`` without one), or ``""``: the
        same path check as a learned command's."""
        if mpc.plan is None:
            return "no_plan"
        u, states = mpc.plan
        h, dt = mpc.settings.step_s, obs.dt
        commands = np.concatenate([[self._last_sent], u])
        steps = np.concatenate([[0.0, dt], np.full(len(u) - 1, h)])
        travel = max(obs.speed, 0.0) * h * np.arange(len(states))
        return path_violation(states[:, 0] + obs.cmap.d_o, states[:, 1], states[:, 2],
                              commands, travel, steps, obs.cmap, max(obs.speed, 0.0),
                              self.vehicle, self.settings)

    # --- the tick -----------------------------------------------------------------------------
    def step(self, obs: ControlObservation) -> SteeringCommand:
        """Both commands, the check, and the command sent (class docstring)."""
        from .planners.lateral import clip_command

        s, vp, dt = self.settings, self.vehicle, obs.dt
        if self._last_sent is None:
            self._last_sent = obs.steer
        last = self._last_sent
        x, speed, kappa = self.mpc.model.state_of(obs, self.mpc.disturbance)
        x_act = self.mpc.in_flight.predict(self.mpc.model, x, speed, kappa, self.mpc.disturbance) \
            if np.isfinite(x).all() and math.isfinite(kappa) else None

        learned_cmd = self.learned.step(obs)
        u_learned = float(learned_cmd.steer)
        if self.faults is not None:
            u_learned = self.faults.policy_command(obs.t, u_learned, vp.max_steer_rad)
        health = self._healthy(obs)
        self._unhealthy_s = self._unhealthy_s + dt if health else 0.0
        blind = s.mode != "learned-only" and self._unhealthy_s >= s.blind_s
        # D_o must point into a lane that perception sees (a corrupted map can send it off
        # the road); otherwise, and when blind, the NMPC holds the ego lane while the car brakes
        bad_target = s.mode != "learned-only" and not health and not _target_in_a_lane(obs.cmap)
        hold_lane = blind or bad_target
        mpc_obs = replace(obs, cmap=replace(obs.cmap, d_o=-obs.lane.offset)) if hold_lane \
            else obs
        injected = self.faults is not None and self.faults.mpc_fails(obs.t)
        mpc_cmd = self.mpc.hold_plan(mpc_obs, "injected_failure") if injected \
            else self.mpc.step(mpc_obs)
        bias = self.faults.mpc_bias(obs.t) if self.faults is not None else 0.0
        if bias:  # nmpc-drift: the command is off, the solve reports success
            mpc_cmd = SteeringCommand(mpc_cmd.steer + bias, mpc_cmd.source, mpc_cmd.diagnostics)
        mpc_status = int(mpc_cmd.diagnostics.get("status", 0))
        mpc_failed = injected or (mpc_status != 0 and x_act is not None) \
            or not math.isfinite(mpc_cmd.steer)
        # the emergency NMPC solves only from the first tick of a conflict on (it cannot drive
        # before emergency_ticks of them) and while it drives: a third solve less on most ticks
        emergency_cmd, stepped = None, False

        def solve_emergency():
            cmd = self.emergency.step(mpc_obs)
            ok = int(cmd.diagnostics.get("status", 0)) == 0 and math.isfinite(cmd.steer)
            return cmd if ok else None

        can_swerve = self.emergency is not None and not injected
        if can_swerve and (self._emergency or self._conflict_ticks > 0):
            emergency_cmd, stepped = solve_emergency(), True
        if mpc_failed and self._emergency and emergency_cmd is not None:
            mpc_failed = False  # outside its envelope the comfort solve may fail: no matter

        handing_over = self._state != LEARNED or self._handing_over
        rate = s.handover_rate_radps if handing_over else vp.max_steer_rate_radps
        candidate = math.nan
        if math.isfinite(u_learned):
            candidate = min(max(u_learned, last - rate * dt, -vp.max_steer_rad),
                            last + rate * dt, vp.max_steer_rad)
        t0 = time.perf_counter()
        if s.mode == "mpc-only":
            unsafe = "mode"
        elif not math.isfinite(u_learned):
            unsafe = "learned_nan"
        elif abs(u_learned) > vp.max_steer_rad * (1.0 + 1e-6):  # float32 policies at the limit
            unsafe = "learned_out_of_range"
        elif health:
            unsafe = health
        elif x_act is None:
            unsafe = "no_map"
        else:
            unsafe = self.check(obs, candidate, x_act)
        check_s = time.perf_counter() - t0
        self._safe_run = 0 if unsafe else self._safe_run + 1

        if s.mode == "learned-only":
            state, reason = LEARNED, unsafe or "safe"
        elif self._fallback_failing:
            state, reason = MINIMAL_RISK, "mpc_diverging"
            mpc_failed = True  # the lane hold steers with the LQR law, not the NMPC
        elif hold_lane:
            state, reason = MINIMAL_RISK, "blind" if blind else "bad_target"
        elif not unsafe and (self._state == LEARNED or self._safe_run >= s.return_ticks
                             or mpc_failed):
            state, reason = LEARNED, "safe"
        elif mpc_failed:
            state, reason = MINIMAL_RISK, "mpc_failed"
        else:
            state, reason = MPC, unsafe or "hysteresis"

        max_speed = math.inf
        # the comfort plan itself runs into a perceived obstacle (too close for 0.8 m/s^2):
        # the wider envelope drives, but only on a map that is trusted (healthy, fresh) and has
        # shown the conflict for emergency_ticks in a row: on a corrupted map (phantom
        # obstacles, wrong lanes) a swerve does more harm than the comfort plan. Once engaged
        # it drives until the comfort plan is clean again (any violation keeps it) and the
        # heading is within the comfort bound: it has taken the car outside the comfort
        # envelope, and must bring it back
        planning = state == MPC and not health and can_swerve \
            and (emergency_cmd is not None or not stepped)
        violation = self.plan_violation(self.mpc, obs) if planning else ""
        if self._emergency:
            # back inside the comfort envelope: the comfort plan clean, and the heading within
            # the comfort bound (beyond it the comfort band turns the car back too slowly for
            # its own plan on a car it does not model: ISO 3888 on the wet plant)
            outside = abs(obs.lane.heading - self._feedforward(obs)[1]) \
                > self.mpc.settings.max_heading_rad
            self._emergency = bool(violation) or outside
            self._conflict_ticks = 0
        else:
            self._conflict_ticks = self._conflict_ticks + 1 if violation == "obstacle" else 0
            self._emergency = self._conflict_ticks >= s.emergency_ticks
        if self._emergency and not stepped:  # emergency_ticks 1: the conflict's first tick
            emergency_cmd, stepped = solve_emergency(), True
        self._emergency = self._emergency and emergency_cmd is not None
        emergency = self._emergency
        if emergency:
            mpc_cmd = emergency_cmd
        # the fallback monitor: the driving NMPC's predictions against the measured offset
        self.monitor.update(obs.t, float(x[0]), obs.cmap.d_o, self.mpc.plan,
                            self.mpc.settings.step_s,
                            s.mode != "learned-only" and state == MPC and not emergency)
        self._fallback_failing = self._fallback_failing or self.monitor.failing
        if state == LEARNED:
            u = candidate if math.isfinite(candidate) else last
            self._handing_over = handing_over and abs(u - u_learned) > 1e-9
        elif state == MPC:
            self._handing_over = False
            u = clip_command(float(mpc_cmd.steer), last, vp, dt)
        else:
            self._handing_over = False
            hold = float(mpc_cmd.steer) if not mpc_failed else self._lane_hold(obs)
            u_ff = self._feedforward(obs)[0]
            band = s.minimal_risk_steer_rad
            u = clip_command(hold, last, vp, dt, u_ff - band, u_ff + band)
            max_speed = 0.0
        # the check and the NMPC predict at the present speed: outside the comfort envelope
        # (an evasive manoeuvre, or a heading beyond the comfort bound) the car must not speed
        # up under them, or a heading built at walking pace drifts it off the road
        if s.mode != "learned-only" and (
                emergency or abs(obs.lane.heading) > self.mpc.settings.max_heading_rad):
            max_speed = min(max_speed, max(obs.speed, s.recovery_speed_mps))
        self._state = state
        self._last_sent = u
        # nmpc-drift: the NMPC believes it sent its own command; the car got it biased
        self.mpc.sent_instead(u - bias if state == MPC and not emergency else u)
        if stepped:
            self.emergency.sent_instead(u)
        elif self.emergency is not None:
            self.emergency.idle(obs, u)
        diag = {"learned_steer": u_learned, "mpc_steer": float(mpc_cmd.steer),
                "emergency": int(emergency),
                "arbiter_state": state, "reason": reason, "learned_safe": int(not unsafe),
                "mpc_status": mpc_status, "check_time_s": check_s,
                "mpc_leaving_lane": int(self.mpc.leaving_lane),
                "fallback_divergence_m": self.monitor.divergence,
                "mpc_solve_time_s": float(mpc_cmd.diagnostics.get("solve_time_s", math.nan))}
        source = {LEARNED: self.learned.name, MPC: self.mpc.name,
                  MINIMAL_RISK: "minimal_risk"}[state]
        return SteeringCommand(u, source, diag, max_speed)

    def _feedforward(self, obs: ControlObservation) -> tuple[float, float]:
        """The curve's steady-state (steering, heading), with the NMPC's disturbance estimate;
        a straight road when the curvature is unknown."""
        kappa = obs.lane.curvature
        return self.mpc.model.feedforward(kappa if math.isfinite(kappa) else 0.0, obs.speed,
                                          self.mpc.disturbance)

    def _lane_hold(self, obs: ControlObservation) -> float:
        """The minimal-risk steering without the NMPC: the LQR law on the ego lane's centre
        (stateless, no solver, the offset limited as the LQR controller limits it); the
        curve's feed-forward when the lane state is unknown."""
        lane = obs.lane
        u_ff, psi_ff = self._feedforward(obs)
        if not (math.isfinite(lane.offset) and math.isfinite(lane.heading)):
            return u_ff
        limit = self.lane_hold.settings.max_offset_m
        k = self.lane_hold.gain(max(obs.speed, 0.5))[0]
        x = np.array([min(max(lane.offset, -limit), limit), lane.heading - psi_ff,
                      obs.steer - u_ff])
        return float(u_ff - k @ x)


def make_arbiter(learned, vehicle, control_dt_s: float,
                 settings: ArbiterSettings | None = None, nmpc_settings=None,
                 faults=None) -> Arbiter:
    """The arbiter around ``learned``, with its NMPC fallback, recovery and emergency NMPCs
    and the LQR lane hold built from ``nmpc_settings``.

    Parameters
    ----------
    learned : SteeringController
        The learned policy the arbiter passes while it is safe.
    vehicle : VehicleParams
    control_dt_s : float
        Control period [s].
    settings : ArbiterSettings, optional
        Its ``mode`` picks simplex, learned-only or mpc-only.
    nmpc_settings : NMPCSettings, optional
    faults : FaultPlan, optional
        The run's fault plan (the policy and NMPC faults act here).
    """
    from .planners.lqr import LQR
    from .planners.nmpc import NonlinearMPC
    from .planners.settings import LQRSettings, NMPCSettings

    settings = settings or ArbiterSettings()
    nmpc_settings = nmpc_settings or NMPCSettings()
    mpc = NonlinearMPC(vehicle, control_dt_s, nmpc_settings)
    recovery = NonlinearMPC(vehicle, control_dt_s, nmpc_settings)
    emergency = NonlinearMPC(vehicle, control_dt_s, replace(
        nmpc_settings, max_lateral_accel_mps2=settings.emergency_lateral_accel_mps2,
        max_heading_rad=settings.emergency_heading_rad)) if settings.emergency else None
    lane_hold = LQR(vehicle, control_dt_s, LQRSettings(model="kinematic"))
    return Arbiter(learned, mpc, recovery, lane_hold, vehicle, settings, faults, emergency)
