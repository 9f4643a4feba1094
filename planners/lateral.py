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
/ L) and the vehicle's first-order steering lag tau::

    e_y'   = v sin(e_psi + beta)
    e_psi' = v cos(beta) tan(delta) / L - v kappa cos(e_psi + beta) / (1 - kappa e_y)
    delta' = (u - delta) / tau

Linearised about the lane (e_psi, delta, beta small)::

    e_y'   = v e_psi + v (l_r / L) delta
    e_psi' = (v / L) delta - v kappa
    delta' = (u - delta) / tau

Steady state on a curve (curvature feed-forward): delta = atan(L kappa), e_psi = -beta.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

from hybrid_drive.types import ControlObservation, SteeringCommand
from hybrid_drive.vehicle_params import VehicleParams

from .settings import MPCSettings

#: Lowest speed the models are evaluated at [m/s] (the linear model degenerates at 0).
MIN_MODEL_SPEED_MPS = 0.5
#: Speed below which the lateral weight stops growing [m/s] (see :func:`speed_weight`).
MIN_SCHEDULE_SPEED_MPS = 5.0


@dataclass(frozen=True)
class LateralModel:
    """The lateral error model of one car.

    Attributes
    ----------
    wheelbase_m, cg_to_rear_m : float
        L and l_r [m].
    steer_time_constant_s : float
        First-order steering lag tau [s] (> 0).
    """

    wheelbase_m: float
    cg_to_rear_m: float
    steer_time_constant_s: float

    @classmethod
    def of(cls, vehicle: VehicleParams) -> "LateralModel":
        """The model of ``vehicle`` (a lag of 0 is taken as 10 ms, the model needs one)."""
        return cls(vehicle.wheelbase_m, vehicle.cg_to_rear_m,
                   max(vehicle.steer_time_constant_s, 0.01))

    def continuous(self, speed: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Linear model (A, B, E): x' = A x + B u + E kappa, at ``speed`` [m/s]."""
        v = max(speed, MIN_MODEL_SPEED_MPS)
        L, lr, tau = self.wheelbase_m, self.cg_to_rear_m, self.steer_time_constant_s
        A = np.array([[0.0, v, v * lr / L], [0.0, 0.0, v / L], [0.0, 0.0, -1.0 / tau]])
        B = np.array([0.0, 0.0, 1.0 / tau])
        E = np.array([0.0, -v, 0.0])
        return A, B, E

    def discrete(self, speed: float, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Zero-order-hold discretisation (Ad, Bd, Ed) over ``dt`` [s] (exact, by expm)."""
        A, B, E = self.continuous(speed)
        M = np.zeros((5, 5))
        M[:3, :3], M[:3, 3], M[:3, 4] = A, B, E
        Md = expm(M * dt)
        return Md[:3, :3], Md[:3, 3], Md[:3, 4]

    def feedforward(self, curvature: float) -> tuple[float, float]:
        """Steady-state (steering, heading) that holds the lane centre on ``curvature``."""
        delta = math.atan(self.wheelbase_m * curvature)
        beta = math.atan(self.cg_to_rear_m * math.tan(delta) / self.wheelbase_m)
        return delta, -beta

    def step(self, x: np.ndarray, u: float, speed: float, curvature: float,
             dt: float) -> np.ndarray:
        """One RK4 step of the nonlinear model [SI]."""
        L, lr, tau = self.wheelbase_m, self.cg_to_rear_m, self.steer_time_constant_s
        v = speed

        def f(s):
            e_y, e_psi, delta = s
            beta = math.atan(lr * math.tan(delta) / L)
            return np.array([v * math.sin(e_psi + beta),
                             v * math.cos(beta) * math.tan(delta) / L
                             - v * curvature * math.cos(e_psi + beta) / (1.0 - curvature * e_y),
                             (u - delta) / tau])

        k1 = f(x)
        k2 = f(x + 0.5 * dt * k1)
        k3 = f(x + 0.5 * dt * k2)
        k4 = f(x + dt * k3)
        return x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)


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
                curvature: float) -> np.ndarray:
        """The state when the next command starts to act: ``x`` driven by the commands in
        flight, each for one control period."""
        for u in list(self._queue)[-self.ticks:] if self.ticks else ():
            x = model.step(x, u, speed, curvature, self.dt)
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
    """Steering angle beyond which the car's lateral acceleration exceeds the limit [rad]."""
    v = max(speed, MIN_MODEL_SPEED_MPS)
    return math.atan(max_lateral_accel * wheelbase / (v * v))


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
        self.model = LateralModel.of(vehicle)
        self.in_flight = InFlight(vehicle.actuation_delay_s, control_dt_s)

    def reset(self, seed: int | None = None) -> None:
        """Forget the plan, the commands in flight and any warm start."""
        self._last_u: float | None = None
        self._plan_u: np.ndarray | None = None
        #: This tick's plan (commands (N,), states (N+1, 3) in the target-lane frame from the
        #: delay-compensated state); None after a tick without a successful solve.
        self.plan: tuple[np.ndarray, np.ndarray] | None = None
        self._reset_solver()

    def _reset_solver(self) -> None:
        """Forget the solver's warm start (if it keeps one)."""

    def solve(self, x0: np.ndarray, speed: float, curvature: float, last_u: float):
        raise NotImplementedError

    def step(self, obs: ControlObservation) -> SteeringCommand:
        """The delay-compensated command of this tick."""
        x, speed, curvature = tracking_state(obs)
        if self._last_u is None:
            self.in_flight.reset(obs.steer)
            self._last_u = obs.steer
        if not np.isfinite(x).all() or not math.isfinite(curvature):
            return self._fallback(obs, "no_target", 0.0)
        x0 = self.in_flight.predict(self.model, x, speed, curvature)
        u, states, ok, seconds = self.solve(x0, speed, curvature, self._last_u)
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
        are dropped, so the next solve starts cold (from a rollout that meets the dynamics)."""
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
        if self._last_u is None:
            self.in_flight.reset(obs.steer)
            self._last_u = obs.steer
        return self._fallback(obs, reason, 0.0)

    def _send(self, u: float, status: int, seconds: float, states) -> SteeringCommand:
        u = clip_command(u, self._last_u, self.vehicle, self.in_flight.dt)
        self.in_flight.sent(u)
        self._last_u = u
        diag = {"solve_time_s": seconds, "status": status}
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
            u = self.model.feedforward(obs.lane.curvature)[0]
        else:
            u = obs.steer
        cmd = self._send(u, 1, seconds, None)
        cmd.diagnostics["fallback_reason"] = reason
        return cmd
