"""What the model-based controllers share: the lateral error model, delay compensation, the
tracking state read from the observation, and speed-scheduled weights.

Error state (path coordinates of the target lane centre D_o, SI units)::

    x = [e_y, e_psi, delta]
        e_y    lateral position of the centre of gravity relative to the target, left
               positive [m] (= -D_o of the cognitive map)
        e_psi  heading relative to the lane [rad]
        delta  road-wheel steering angle [rad]
    u = the commanded steering angle [rad]; kappa (road curvature) enters as a disturbance.

Nonlinear kinematic bicycle at the centre of gravity with side slip beta = atan(l_r tan(delta)
/ L), the car's steady-state understeer, and the vehicle's first-order steering lag tau::

    e_y'   = v sin(e_psi + beta)
    e_psi' = v cos(beta) tan(delta) / L_u(v) - v kappa cos(e_psi + beta) / (1 - kappa e_y)
    delta' = (u - delta) / tau

with L_u(v) = L + K_us v^2: a car with the understeer gradient K_us needs the steering
delta = (L + K_us v^2) kappa for a curve (Gillespie, *Fundamentals of Vehicle Dynamics*,
eq. 6-15: delta = L / R + K a_y), so at speed it turns less per radian than the kinematic
bicycle (by 1 / (1 + K_us v^2 / L): a third less at 80 km/h for the default car). K_us =
(m / L) (l_r / C_f - l_f / C_r) of the single-track model with the car's mass and cornering
stiffnesses (:attr:`~hybrid_drive.vehicle_params.VehicleParams.understeer_gradient`);
``understeer=False`` gives the pure kinematic bicycle.
The yaw and side-slip transients of the real car are not modelled; the disturbance estimate
of offset-free MPC takes what remains.

Linearised about the lane (e_psi, delta, beta small)::

    e_y'   = v e_psi + v (l_r / L) delta
    e_psi' = (v / L_u(v)) delta - v kappa
    delta' = (u - delta) / tau

Steady state on a curve (curvature feed-forward): delta ~ atan(L_u(v) kappa), e_psi = -beta
(:meth:`LateralModel.feedforward`, exact, and with the disturbance of offset-free MPC).

Offset-free tracking (:mod:`~hybrid_drive.planners.disturbance`): constant disturbances d_y,
d_psi add to e_y' and e_psi'; the MPCs estimate them every tick and predict, plan and take the
feed-forward with them.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import casadi as ca
import numpy as np
from scipy.linalg import expm

from hybrid_drive.types import ControlObservation, SteeringCommand
from hybrid_drive.vehicle_params import VehicleParams

from .disturbance import FREEZE_OFFSET_M, JUMP_OFFSET_M, DisturbanceObserver
from .settings import MPCSettings

#: Lowest speed the models are evaluated at [m/s] (the linear model degenerates at 0).
MIN_MODEL_SPEED_MPS = 0.5
#: Speed below which the lateral weight stops growing [m/s] (see :func:`speed_weight`).
MIN_SCHEDULE_SPEED_MPS = 5.0


def zero_order_hold(A: np.ndarray, B: np.ndarray, E: np.ndarray, dt: float
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation of x' = A x + B u + E kappa over ``dt`` [s]:
    (Ad, Bd, Ed), from the matrix exponential of the augmented system."""
    n = A.shape[0]
    M = np.zeros((n + 2, n + 2))
    M[:n, :n], M[:n, n], M[:n, n + 1] = A, B, E
    Md = expm(M * dt)
    return Md[:n, :n], Md[:n, n], Md[:n, n + 1]


@dataclass(frozen=True)
class LateralModel:
    """The lateral error model of one car.

    Attributes
    ----------
    wheelbase_m, cg_to_rear_m : float
        L and l_r [m].
    steer_time_constant_s : float
        First-order steering lag tau [s] (> 0).
    understeer_gradient : float
        K_us [rad/(m/s^2)]; 0: the kinematic bicycle.
    """

    #: Size of the state x = [e_y, e_psi, delta].
    n_states = 3

    wheelbase_m: float
    cg_to_rear_m: float
    steer_time_constant_s: float
    understeer_gradient: float = 0.0

    @classmethod
    def of(cls, vehicle: VehicleParams, understeer: bool = True) -> "LateralModel":
        """The model of ``vehicle`` (a lag of 0 is taken as 10 ms, the model needs one), with
        its understeer gradient unless ``understeer`` is False."""
        return cls(vehicle.wheelbase_m, vehicle.cg_to_rear_m,
                   max(vehicle.steer_time_constant_s, 0.01),
                   vehicle.understeer_gradient if understeer else 0.0)

    def yaw_wheelbase(self, speed: float) -> float:
        """L_u(v) = L + K_us v^2 [m]: the wheelbase of the kinematic bicycle that turns as
        this car does at ``speed``."""
        return self.wheelbase_m + self.understeer_gradient * speed * speed

    def continuous(self, speed: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Linear model (A, B, E): x' = A x + B u + E kappa, at ``speed`` [m/s]."""
        v = max(speed, MIN_MODEL_SPEED_MPS)
        L, lr, tau = self.wheelbase_m, self.cg_to_rear_m, self.steer_time_constant_s
        A = np.array([[0.0, v, v * lr / L], [0.0, 0.0, v / self.yaw_wheelbase(v)],
                      [0.0, 0.0, -1.0 / tau]])
        B = np.array([0.0, 0.0, 1.0 / tau])
        E = np.array([0.0, -v, 0.0])
        return A, B, E

    def discrete(self, speed: float, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Zero-order-hold discretisation (Ad, Bd, Ed) over ``dt`` [s] (exact, by expm)."""
        return zero_order_hold(*self.continuous(speed), dt)

    def feedforward(self, curvature: float, speed: float = 0.0,
                    disturbance: np.ndarray | None = None) -> tuple[float, float]:
        """Steady-state (steering, heading) that holds the target's centre on ``curvature``,
        with the constant ``disturbance`` [d_y, d_psi] of offset-free MPC
        (:mod:`~hybrid_drive.planners.disturbance`) compensated when given.

        From e_y' = 0 and e_psi' = 0 of the nonlinear model at e_y = 0:
        sin(e_psi + beta) = -d_y / v, and cos(beta) tan(delta) = a with
        a = L_u(v) (kappa cos(e_psi + beta) - d_psi / v), so
        tan(delta) = a / sqrt(1 - (a l_r / L)^2).
        """
        L, lr = self.wheelbase_m, self.cg_to_rear_m
        drift, yaw = (0.0, 0.0) if disturbance is None else (float(disturbance[0]),
                                                             float(disturbance[1]))
        v = max(speed, MIN_MODEL_SPEED_MPS)
        sin_slip = min(max(-drift / v, -0.5), 0.5)
        a = self.yaw_wheelbase(speed) * (curvature * math.sqrt(1.0 - sin_slip ** 2) - yaw / v)
        a = min(max(a, -0.9 * L / lr), 0.9 * L / lr)
        delta = math.atan(a / math.sqrt(1.0 - (a * lr / L) ** 2))
        beta = math.atan(lr * math.tan(delta) / L)
        return delta, math.asin(sin_slip) - beta

    def steady_state(self, curvature: float, speed: float = 0.0,
                     disturbance: np.ndarray | None = None) -> np.ndarray:
        """The state x = [0, e_psi, delta] of :meth:`feedforward`."""
        delta, e_psi = self.feedforward(curvature, speed, disturbance)
        return np.array([0.0, e_psi, delta])

    def derivative(self, x, u, speed, curvature, disturbance=(0.0, 0.0)) -> list:
        """[e_y', e_psi', delta'] of the nonlinear model at ``x`` under the command ``u``, plus
        the ``disturbance`` [d_y, d_psi] [m/s, rad/s, rad/s]; numbers or CasADi symbols (the
        NMPC's problem is built from this same expression)."""
        op = math_of(x, speed)
        L, lr = self.wheelbase_m, self.cg_to_rear_m
        beta = op.atan(lr * op.tan(x[2]) / L)
        # the symbolic L_u(v) as K_us v^2, the numeric one as (K_us v) v: each rounds as it
        # always has, so plans stay bitwise those of before the models shared this function
        # (the real-time iteration's QPs at walking pace are sensitive to the last bit)
        yaw_wheelbase = self.yaw_wheelbase(speed) if op is math \
            else L + self.understeer_gradient * speed ** 2
        return [speed * op.sin(x[1] + beta) + disturbance[0],
                speed * op.cos(beta) * op.tan(x[2]) / yaw_wheelbase
                - speed * curvature * op.cos(x[1] + beta) / (1 - curvature * x[0])
                + disturbance[1],
                (u - x[2]) / self.steer_time_constant_s]

    def rates(self, z: np.ndarray, delta: float, speed: float, curvature: float,
              disturbance: np.ndarray | None = None) -> np.ndarray:
        """[e_y', e_psi'] of the nonlinear model at z = [e_y, e_psi] and steering ``delta``,
        plus the ``disturbance`` [d_y, d_psi] [m/s, rad/s] (what the disturbance estimate
        propagates)."""
        d = (0.0, 0.0) if disturbance is None else disturbance
        return np.array(self.derivative((z[0], z[1], delta), delta, speed, curvature, d)[:2])

    def state_of(self, obs: ControlObservation, disturbance: np.ndarray | None = None
                 ) -> tuple[np.ndarray, float, float]:
        """(x, speed, curvature) of an observation (:func:`tracking_state`; the
        ``disturbance`` does not enter the kinematic state)."""
        return tracking_state(obs)

    def substeps(self, dt: float) -> int:
        """RK4 steps an interval of ``dt`` [s] is integrated in (one: the model is not stiff)."""
        return 1

    def step(self, x: np.ndarray, u: float, speed: float, curvature: float,
             dt: float, disturbance: np.ndarray | None = None) -> np.ndarray:
        """The state ``dt`` [s] later (:func:`rk4`), with the ``disturbance`` [d_y, d_psi]."""
        return rk4(self, x, u, speed, curvature, dt, disturbance)


def math_of(*values):
    """The functions for ``values``: CasADi's where one is a CasADi symbol, else :mod:`math`."""
    return ca if any(isinstance(v, (ca.SX, ca.MX)) for v in values) else math


def rk4(model, x, u, speed, curvature, dt: float, disturbance=None):
    """``x`` integrated over ``dt`` [s] under the constant command ``u`` by classical RK4 in
    ``model.substeps(dt)`` equal steps of ``model.derivative``: numbers (a numpy array) or
    CasADi symbols (the NMPC's problem is built from this same integration)."""
    d = (0.0, 0.0) if disturbance is None else disturbance
    n = model.substeps(dt)
    h = dt / n
    symbolic = math_of(x, speed) is ca
    if not symbolic:
        x = np.asarray(x, dtype=float)

    def f(s):
        rates = model.derivative(s, u, speed, curvature, d)
        return ca.vertcat(*rates) if symbolic else np.array(rates)

    for _ in range(n):
        k1 = f(x)
        k2 = f(x + 0.5 * h * k1)
        k3 = f(x + 0.5 * h * k2)
        k4 = f(x + h * k3)
        x = x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


class InFlight:
    """Commands sent but not yet acting (actuation delay), for delay compensation.

    Parameters
    ----------
    delay_s : float
        Actuation delay [s].
    control_dt_s : float
        Control period [s]; the delay is rounded to whole ticks.
    """

    def __init__(self, delay_s: float, control_dt_s: float) -> None:
        self.ticks = int(round(delay_s / control_dt_s))
        self.dt = control_dt_s
        self.reset(0.0)

    def reset(self, steer: float) -> None:
        """Nothing in flight but ``steer`` held."""
        self._queue: deque[float] = deque([steer] * self.ticks, maxlen=max(self.ticks, 1))

    def predict(self, model: LateralModel, x: np.ndarray, speed: float,
                curvature: float, disturbance: np.ndarray | None = None) -> np.ndarray:
        """The state when the next command starts to act: ``x`` driven by the commands in
        flight, each for one control period (with the ``disturbance`` [d_y, d_psi])."""
        for u in list(self._queue)[-self.ticks:] if self.ticks else ():
            x = model.step(x, u, speed, curvature, self.dt, disturbance)
        return x

    def sent(self, u: float) -> None:
        """Record the command sent this tick."""
        if self.ticks:
            self._queue.append(u)

    def replace_last(self, u: float) -> None:
        """The command recorded last was not sent; ``u`` was."""
        if self.ticks:
            self._queue[-1] = u


def tracking_state(obs: ControlObservation) -> tuple[np.ndarray, float, float]:
    """(x = [e_y, e_psi, delta], speed, curvature) from an observation: e_y = -D_o."""
    return (np.array([-obs.cmap.d_o, obs.lane.heading, obs.steer]), max(obs.speed, 0.0),
            obs.lane.curvature)


def speed_weight(weight: float, speed: float, reference_speed: float) -> float:
    """Lateral-error weight scheduled with speed: ``weight * (v_ref / v)^2``.

    The steering-to-lateral-error gain of the car grows with v^2 (the error's second
    derivative is v^2 / L times the steering), so a fixed weight over-steers at speed and
    under-steers slowly; dividing by v^2 keeps the closed loop's lateral behaviour about the
    same at every speed. Below :data:`MIN_SCHEDULE_SPEED_MPS` the weight is held: at walking
    pace it would otherwise ask for full lock to close a lane-wide error, and the car, speeding
    up on that lock, overshoots (as after the arbiter's minimal-risk stop).
    """
    v = max(speed, MIN_SCHEDULE_SPEED_MPS)
    return weight * (reference_speed / v) ** 2


def lateral_steer_bound(max_lateral_accel: float, speed: float, wheelbase: float) -> float:
    """Steering angle beyond which the car's lateral acceleration v^2 tan(delta) / wheelbase
    exceeds the limit [rad] (``wheelbase``: L, or L_u(v) for an understeering model)."""
    v = max(speed, MIN_MODEL_SPEED_MPS)
    return math.atan(max_lateral_accel * wheelbase / (v * v))


class LeavingLane:
    """Whether the car is leaving its lane where no lane is free beside it: its offset to the
    target beyond ``recovery_offset_m``, towards the road's edge or a blocked lane, after the
    lane change to that target has reached it.

    A new target (the offset steps by more than the disturbance estimate's
    :data:`~hybrid_drive.planners.disturbance.JUMP_OFFSET_M` between ticks: a lane change, a
    return, the arbiter's hold of the ego lane) starts a change, which lasts until the offset
    is first within its :data:`~hybrid_drive.planners.disturbance.FREEZE_OFFSET_M` (the same
    notion of a manoeuvre as the estimate's freeze); a run starts as such a change, so a
    car that starts off its target is driven there in comfort. After that an offset beyond
    ``recovery_offset_m``, measured or in the last plan, is the car going over its lane's line
    (an overshoot of the change, a drift on a curve); where the map has no free lane on that
    side (O_L_line or O_R_line 0: no lane, or one blocked beside the car; or unknown), the car
    is leaving the road or running into the blocked lane, and :func:`comfort_limits` widens
    the band for the correction. Over a line with a free lane beyond it the band stays: the
    car is not in danger there, and a correction at the wider band only shakes it (a drift
    out of a curve taken back at the band's lateral acceleration plus the curve's;
    docs/decisions.md has the figures of this and of the alternatives).

    The last plan counts because the measured offset comes late: a change that overshoots on
    a car that turns slower than the model is past the line by the time the offset shows it,
    and the plan, predicting with the disturbance estimate, sees the overshoot ahead of it.
    The band yields tick by tick, on the ticks whose measured offset or last plan crosses the
    line: held open until the car is back near its target, the wider band let the plan swing
    the car through its lane to the other side.

    Parameters
    ----------
    recovery_offset_m : float
        [m], > 0.
    """

    def __init__(self, recovery_offset_m: float) -> None:
        self.recovery_offset_m = recovery_offset_m
        self.reset()

    def reset(self) -> None:
        """A new run: a change towards the first target is under way."""
        self._last: float | None = None
        self._changing = True

    def update(self, e_y: float, planned=(), free_left: float = math.inf,
               free_right: float = math.inf) -> bool:
        """Whether the car is leaving its lane this tick.

        Parameters
        ----------
        e_y : float
            This tick's offset to the target, left positive [m]; unknown (NaN): False, and
            the state stays as it was.
        planned : sequence of float
            The last plan's offsets to the target [m] (empty without a plan).
        free_left, free_right : float
            The map's free distance in the lane to the left and to the right (O_L_line,
            O_R_line) [m]: 0 where there is no lane or it is blocked beside the car.
        """
        if not math.isfinite(e_y):
            return False
        if self._last is not None and abs(e_y - self._last) > JUMP_OFFSET_M:
            self._changing = True
        self._last = e_y
        if self._changing and abs(e_y) < FREEZE_OFFSET_M:
            self._changing = False
        if self._changing:
            return False
        worst = max((e_y, *planned), key=abs)
        if abs(worst) <= self.recovery_offset_m:
            return False
        free = free_left if worst > 0 else free_right
        return not free > 0  # no lane, a blocked one, or unknown (NaN)


def comfort_limits(model: "LateralModel", settings: MPCSettings, vehicle: VehicleParams,
                   x0: np.ndarray, speed: float, u_ref: float, psi_ref: float, last_u: float,
                   first_step_s: float, leaving_lane: bool = False
                   ) -> tuple[float, float, float]:
    """The MPCs' comfort limits: (lo, hi) of the command and the heading bound's half width
    [rad].

    The band is the steering within ``max_lateral_accel_mps2`` of lateral acceleration about
    the curve's feed-forward ``u_ref`` (within ``recovery_lateral_accel_mps2`` where
    ``leaving_lane``, :class:`LeavingLane`: a comfort limit must not keep the car from its
    lane); when the last command sent is outside it by more than
    the rate limit allows in the first step (the band moves with the speed, the curve and the
    disturbance estimate), the band's near edge is moved to what is reachable: the band and
    the rate limit never conflict (a band that cannot be met would fail the solve and hand the
    car to the fallback at the worst moment). The heading bound is ``max_heading_rad`` about
    ``psi_ref``, widened to the present heading only (widening it by what the heading still
    turns while the steering unwinds ratchets it open tick by tick, and a lane change begun
    slowly then builds the heading the bound is there to stop); where the dynamics cannot meet
    it the solve fails and the last good plan's next command is held (``status`` 1).
    """
    accel = settings.max_lateral_accel_mps2
    if leaving_lane:
        accel = max(accel, settings.recovery_lateral_accel_mps2)
    lat = lateral_steer_bound(accel, speed, model.yaw_wheelbase(speed))
    lim = vehicle.max_steer_rad
    lo, hi = max(-lim, u_ref - lat), min(lim, u_ref + lat)
    reach = vehicle.max_steer_rate_radps * first_step_s
    lo, hi = min(lo, last_u + reach), max(hi, last_u - reach)
    head = max(settings.max_heading_rad, abs(float(x0[1]) - psi_ref) + 1e-3)
    return lo, hi, head


def clip_command(u: float, last_u: float, vehicle: VehicleParams, dt: float,
                 lo: float = -math.inf, hi: float = math.inf) -> float:
    """``u`` within the steering limit, the rate limit over ``dt`` from ``last_u``, and
    [``lo``, ``hi``] (solvers meet constraints only to their tolerance; the car gets exact
    limits)."""
    rate = vehicle.max_steer_rate_radps * dt
    return min(max(u, lo, last_u - rate, -vehicle.max_steer_rad), hi, last_u + rate,
               vehicle.max_steer_rad)


class RecedingHorizon:
    """The life cycle the two MPCs share: delay compensation, solve, fall back, send.

    Subclasses provide ``solve(x0, speed, curvature, last_u) -> (commands, states, ok,
    seconds)`` and may reset solver state in ``_reset_solver``. A tick whose target is unknown
    or whose solve failed holds the next command of the last good plan (or the curve's
    feed-forward) and says so in the diagnostics (``status`` 1, ``fallback_reason``).

    Parameters
    ----------
    vehicle : VehicleParams
    control_dt_s : float
    settings : MPCSettings
    """

    name = "mpc"

    def __init__(self, vehicle: VehicleParams, control_dt_s: float,
                 settings: MPCSettings) -> None:
        self.settings = settings
        self.vehicle = vehicle
        self.model = self.prediction_model(vehicle, settings)
        self.in_flight = InFlight(vehicle.actuation_delay_s, control_dt_s)
        self.observer = DisturbanceObserver(self.model, control_dt_s, settings) \
            if settings.offset_free else None
        self.leaving = LeavingLane(settings.recovery_offset_m)
        self.leaving_lane = False

    @staticmethod
    def prediction_model(vehicle: VehicleParams, settings: MPCSettings) -> LateralModel:
        """The model the controller predicts with: the kinematic bicycle (with the car's
        understeer unless ``settings.model_understeer`` is False). The MPCs take
        :func:`~hybrid_drive.planners.single_track.prediction_model` instead, which also
        offers the dynamic single-track model."""
        return LateralModel.of(vehicle, settings.model_understeer)

    def reset(self, seed: int | None = None) -> None:
        """Forget the plan, the commands in flight, the disturbance and any warm start."""
        self._last_u: float | None = None
        self._plan_u: np.ndarray | None = None
        #: This tick's plan (commands (N,), states (N+1, n) in the target-lane frame from the
        #: delay-compensated state, [e_y, e_psi, delta] first); None after a tick without a
        #: successful solve.
        self.plan: tuple[np.ndarray, np.ndarray] | None = None
        #: This tick's disturbance estimate [d_y, d_psi] (zeros without offset-free tracking).
        self.disturbance = np.zeros(2)
        #: Whether this tick's car is leaving its lane (:class:`LeavingLane`): the comfort
        #: band is then ``recovery_lateral_accel_mps2`` wide.
        self.leaving_lane = False
        self.leaving.reset()
        if self.observer is not None:
            self.observer.reset()
        self._reset_solver()

    def _reset_solver(self) -> None:
        """Forget the solver's warm start (if it keeps one)."""

    def solve(self, x0: np.ndarray, speed: float, curvature: float, last_u: float,
              disturbance: np.ndarray | None = None):
        raise NotImplementedError

    def _observe(self, obs: ControlObservation) -> tuple[np.ndarray, float, float]:
        """The model's state of ``obs``, and this tick's disturbance estimate and
        :attr:`leaving_lane` from it."""
        x, speed, curvature = tracking_state(obs)
        planned = self.plan[1][:, 0] if self.plan is not None else ()
        self.leaving_lane = self.leaving.update(float(x[0]), planned, obs.cmap.o_l,
                                                obs.cmap.o_r)
        if self.observer is not None:
            self.disturbance = self.observer.update(x, speed, curvature)
        return self.model.state_of(obs, self.disturbance)

    def step(self, obs: ControlObservation) -> SteeringCommand:
        """The delay-compensated command of this tick."""
        x, speed, curvature = self._observe(obs)
        if self._last_u is None:
            self.in_flight.reset(obs.steer)
            self._last_u = obs.steer
        if not np.isfinite(x).all() or not math.isfinite(curvature):
            return self._fallback(obs, "no_target", 0.0)
        d = self.disturbance
        x0 = self.in_flight.predict(self.model, x, speed, curvature, d)
        u, states, ok, seconds = self.solve(x0, speed, curvature, self._last_u, d)
        if not ok or not math.isfinite(u[0]):
            return self._fallback(obs, "solver_failed", seconds)
        self._plan_u = u
        self.plan = (u, states)
        return self._send(float(u[0]), 0, seconds, states)

    def sent_instead(self, u: float) -> None:
        """``u``, not this tick's own command, went to the car (an arbiter chose another
        controller's): the delay compensation and the rate limit go on from what was sent."""
        if self._last_u is not None:
            self._last_u = u
            self.in_flight.replace_last(u)

    def idle(self, obs: ControlObservation, u: float) -> None:
        """A tick without a solve (an arbiter that needs no plan of this controller now): ``u``
        went to the car. The delay compensation goes on from it; the plan and the warm start
        are dropped, so the next solve starts cold (from a rollout that meets the dynamics).
        The disturbance estimate goes on too."""
        self._observe(obs)
        if self._last_u is None:
            self.in_flight.reset(obs.steer)
        self.in_flight.sent(u)
        self._last_u = u
        self._plan_u = None
        self.plan = None
        self._reset_solver()

    def hold_plan(self, obs: ControlObservation, reason: str) -> SteeringCommand:
        """The tick's command without a solve, as after a failed one (``status`` 1): the last
        good plan's next command, else the curve's feed-forward."""
        self._observe(obs)
        if self._last_u is None:
            self.in_flight.reset(obs.steer)
            self._last_u = obs.steer
        return self._fallback(obs, reason, 0.0)

    def _send(self, u: float, status: int, seconds: float, states) -> SteeringCommand:
        u = clip_command(u, self._last_u, self.vehicle, self.in_flight.dt)
        self.in_flight.sent(u)
        self._last_u = u
        diag = {"solve_time_s": seconds, "status": status,
                "disturbance_drift_mps": float(self.disturbance[0]),
                "disturbance_yaw_radps": float(self.disturbance[1]),
                "leaving_lane": int(self.leaving_lane)}
        if states is not None:
            diag["predicted_offset_m"] = states[:, 0].tolist()
            diag["predicted_offset_end_m"] = float(states[-1, 0])
        return SteeringCommand(u, self.name, diag)

    def _fallback(self, obs: ControlObservation, reason: str, seconds: float) -> SteeringCommand:
        """Hold a safe command: the plan's next step if there is one, else the curve's
        feed-forward (or the current angle when even the curvature is unknown)."""
        self.plan = None
        if self._plan_u is not None and len(self._plan_u) > 1:
            self._plan_u = self._plan_u[1:]
            u = float(self._plan_u[0])
        elif math.isfinite(obs.lane.curvature):
            u = self.model.feedforward(obs.lane.curvature, obs.speed, self.disturbance)[0]
        else:
            u = obs.steer
        cmd = self._send(u, 1, seconds, None)
        cmd.diagnostics["fallback_reason"] = reason
        return cmd
