"""Vehicle models: kinematic bicycle, and the dynamic bicycle with linear or nonlinear (Fiala
brush) tyres, with a steering actuator and the plant's own disturbances.

Both models are written at the centre of gravity (CG) with the state layout of
:mod:`hybrid_drive.types`. The steering actuator between command and wheels is, in order:
a pure actuation delay, the steering-angle limit, a first-order lag whose rate is clipped to the
steering-rate limit. Speed follows a speed command through a proportional law clipped to the
acceleration and braking limits.

The car's parameters are :class:`~hybrid_drive.vehicle_params.VehicleParams` (in the core,
as the controllers read them too).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from ..types import LAT_VEL, SPEED, STATE_SIZE, STEER, X, Y, YAW, YAW_RATE
from ..vehicle_params import VehicleParams

__all__ = ["GRAVITY", "PlantSettings", "VEHICLE_MODELS", "Vehicle", "VehicleParams", "fiala_force"]

#: ``kinematic``: no tyres; ``dynamic``: single track, linear tyres; ``nonlinear``: single
#: track, Fiala brush tyres that saturate at the road's friction.
VEHICLE_MODELS = ("kinematic", "dynamic", "nonlinear")
#: Standard gravity [m/s^2].
GRAVITY = 9.80665
#: Newton iterations of :meth:`Vehicle.trim` on the single track's force balance.
TRIM_ITERATIONS = 30


@dataclass(frozen=True)
class PlantSettings:
    """What the simulated car has that the controllers' model does not (the ``plant`` section
    of the run configuration): these never reach a controller.

    Attributes
    ----------
    model : str or None
        The plant, one of :data:`VEHICLE_MODELS`; None: the scenario's ``vehicle_model``.
    friction : float or None
        Tyre-road friction coefficient mu of the ``nonlinear`` plant [-] (dry asphalt about
        1.0, wet about 0.6, snow about 0.3); None: the scenario's ``road_friction``.
    steer_offset_rad : float
        Steering misalignment: the road wheels stand this much left of what the steering
        angle sensor reports [rad] (0.5 degree is 0.0087 rad).
    crosswind_n : float
        A constant lateral force on the body at the centre of gravity, positive to the left
        [N] (crosswind, or the downhill pull of a banked road); dynamic plants only.
    kinematic_understeer : bool
        The ``kinematic`` plant turns with the car's steady-state, speed-dependent understeer
        (yaw rate v cos(beta) tan(delta) / (L + K_us v^2), :attr:`VehicleParams.
        understeer_gradient`), as the tyre models do in a steady curve; False: the pure
        kinematic bicycle, which turns a third harder at 80 km/h than the car it stands for.
    start_trimmed : bool
        The run begins as if the car had been driven before it (:meth:`Vehicle.trim`): the
        wheel at the angle, and the side slip and yaw rate, of steady driving along the start
        lane under the plant's misalignment and crosswind, the equilibrium a vehicle simulation
        starts from. False: the wheel at 0 with no slip or yaw rate, a car let go at the start
        (under a misalignment it turns at once, before any controller has seen it). Identical
        on a plant without disturbances and a straight start.
    """

    model: str | None = None
    friction: float | None = None
    steer_offset_rad: float = 0.0
    crosswind_n: float = 0.0
    kinematic_understeer: bool = False
    start_trimmed: bool = True

    def __post_init__(self) -> None:
        if self.model is not None and self.model not in VEHICLE_MODELS:
            raise ValueError(f"plant model must be one of {', '.join(VEHICLE_MODELS)}, "
                             f"got {self.model!r}")
        if self.friction is not None and not (math.isfinite(self.friction)
                                              and 0 < self.friction <= 1.5):
            raise ValueError(f"plant friction must be in (0, 1.5], got {self.friction!r}")
        if not (math.isfinite(self.steer_offset_rad) and abs(self.steer_offset_rad) <= 0.1):
            raise ValueError(f"plant steer_offset_rad must be within +-0.1 rad, "
                             f"got {self.steer_offset_rad!r}")
        if not (math.isfinite(self.crosswind_n) and abs(self.crosswind_n) <= 20000):
            raise ValueError(f"plant crosswind_n must be within +-20000 N, "
                             f"got {self.crosswind_n!r}")


def fiala_force(alpha: float, stiffness: float, mu_fz: float) -> float:
    """Lateral force of an axle by Fiala's brush model with a parabolic contact pressure [N].

    F = C t - C^2 |t| t / (3 mu Fz) + C^3 t^3 / (27 mu^2 Fz^2), t = tan(alpha), up to the
    sliding slip tan(alpha_sl) = 3 mu Fz / C, then mu Fz (Pacejka, *Tire and Vehicle
    Dynamics*, 3rd ed., sec. 3.2.2). Its slope at zero slip is the cornering stiffness C, so
    at small slip it is the linear tyre.

    Parameters
    ----------
    alpha : float
        Slip angle [rad], positive for a force to the left.
    stiffness : float
        Cornering stiffness C [N/rad].
    mu_fz : float
        Friction coefficient times the axle's normal load [N].
    """
    t = math.tan(alpha)
    if abs(t) >= 3.0 * mu_fz / stiffness:
        return math.copysign(mu_fz, t)
    c = stiffness
    return c * t - c * c * abs(t) * t / (3.0 * mu_fz) + c ** 3 * t ** 3 / (27.0 * mu_fz ** 2)


class Vehicle:
    """A car with a steering actuator, integrated at a fixed physics step.

    Parameters
    ----------
    params : VehicleParams
    model : str
        ``"kinematic"`` (kinematic bicycle at the CG, slip angle beta = atan(l_r tan(delta) / L)),
        ``"dynamic"`` (linear-tyre single-track model) or ``"nonlinear"`` (the same with Fiala
        brush tyres, :func:`fiala_force`).
    dt : float
        Physics step [s].
    state : numpy.ndarray
        Initial state in the layout of :mod:`hybrid_drive.types`.
    friction : float
        Tyre-road friction coefficient mu (the ``nonlinear`` model's saturation) [-].
    steer_offset_rad : float
        Road wheels this much left of the reported steering angle [rad].
    crosswind_n : float
        Constant lateral force at the centre of gravity, positive left [N] (dynamic models).
    kinematic_understeer : bool
        The kinematic model turns with the car's understeer gradient (``PlantSettings``).
    """

    def __init__(self, params: VehicleParams, model: str, dt: float, state: np.ndarray,
                 friction: float = 1.0, steer_offset_rad: float = 0.0,
                 crosswind_n: float = 0.0, kinematic_understeer: bool = False) -> None:
        if model not in VEHICLE_MODELS:
            raise ValueError(f"vehicle model must be one of {VEHICLE_MODELS}, got {model!r}")
        if not (math.isfinite(dt) and 0 < dt <= 0.05):
            raise ValueError(f"physics step must be in (0, 0.05] s, got {dt!r}")
        state = np.asarray(state, dtype=float)
        if state.shape != (STATE_SIZE,) or not np.all(np.isfinite(state)):
            raise ValueError(f"vehicle state must be {STATE_SIZE} finite numbers")
        if not (math.isfinite(friction) and friction > 0):
            raise ValueError(f"friction must be a positive number, got {friction!r}")
        if crosswind_n and model == "kinematic":
            raise ValueError("a crosswind needs a dynamic plant (dynamic or nonlinear); the "
                             "kinematic bicycle has no tyre forces to balance it")
        self.params, self.model, self.dt = params, model, dt
        self.steer_offset, self.crosswind = steer_offset_rad, crosswind_n
        self._understeer = params.understeer_gradient if kinematic_understeer else 0.0
        g = GRAVITY * params.mass_kg / params.wheelbase_m
        # static axle loads times mu (the single track has no lateral load transfer)
        self._mu_fz = (friction * g * params.cg_to_rear_m, friction * g * params.cg_to_front_m)
        self.state = state.tolist()
        self.lat_accel = 0.0
        steps = int(round(params.actuation_delay_s / dt))
        self._in_flight: deque[float] = deque([self.state[STEER]] * steps)
        self._lag = (1.0 - math.exp(-dt / params.steer_time_constant_s)
                     if params.steer_time_constant_s > 0 else 1.0)

    def advance(self, steer_cmd: float, speed_cmd: float, steps: int,
                lat_accel_trace: list | None = None) -> None:
        """Integrate ``steps`` physics steps under constant commands.

        Parameters
        ----------
        steer_cmd : float
            Commanded road-wheel angle [rad]; clipped to the steering limit.
        speed_cmd : float
            Commanded speed [m/s].
        steps : int
            Number of physics steps.
        lat_accel_trace : list, optional
            Gets the lateral acceleration after each physics step [m/s^2] (the physics-rate
            signal that UN R79's lane-change test measures at 100 Hz or more).
        """
        p, dt = self.params, self.dt
        lim, rate = p.max_steer_rad, p.max_steer_rate_radps * dt
        steer_cmd = min(max(steer_cmd, -lim), lim)
        dynamic = self.model != "kinematic"
        offset = self.steer_offset
        st = self.state
        for _ in range(steps):
            if self._in_flight:
                self._in_flight.append(steer_cmd)
                u = self._in_flight.popleft()
            else:
                u = steer_cmd
            delta = st[STEER]
            move = min(max(self._lag * (u - delta), -rate), rate)
            delta = min(max(delta + move, -lim), lim)
            v = st[SPEED]
            accel = min(max(p.speed_gain_per_s * (speed_cmd - v), -p.max_decel_mps2),
                        p.max_accel_mps2)
            v_new = max(0.0, v + accel * dt)
            v_mid = 0.5 * (v + v_new)
            if dynamic and v_mid >= p.min_dynamic_speed_mps:
                self._dynamic_step(st, delta + offset, v_mid, dt)
            else:
                self._kinematic_step(st, delta + offset, v_mid, dt)
            st[SPEED] = v_new
            st[STEER] = delta
            if lat_accel_trace is not None:
                lat_accel_trace.append(self.lat_accel)

    def trim(self, curvature: float) -> None:
        """Put the car in steady driving along a path of constant ``curvature`` [1/m] at its
        present speed and course: the steady-state wheel angle (what the steering sensor reads,
        the misalignment taken off), side slip and yaw rate, and the yaw turned by the side-slip
        angle so that the centre of gravity keeps the course it had.

        The dynamic models solve lateral-force and yaw-moment balance with the plant's tyres
        and crosswind (Newton's method); the kinematic one inverts its yaw rate
        v cos(beta) tan(delta) / (L + K_us v^2) in closed form. The actuator's delay line is
        filled with the trimmed angle.

        Raises
        ------
        ValueError
            No steady state within the steering limit (the tyres cannot hold the curve, the
            crosswind or the misalignment).
        """
        p, st = self.params, self.state
        vx = st[SPEED]
        if self.model != "kinematic" and vx >= p.min_dynamic_speed_mps:
            def balance(z: np.ndarray) -> list[float]:
                delta, vy = float(z[0]), float(z[1])
                r = curvature * math.hypot(vx, vy)
                vy_dot, r_dot = self._accelerations(delta, vx, vy, r)
                return [vy_dot * p.mass_kg / p.cornering_front_npr,
                        r_dot * p.yaw_inertia_kgm2 / (p.cg_to_front_m * p.cornering_front_npr)]

            def jacobian(z: np.ndarray, h: float = 1e-7) -> np.ndarray:
                cols = [(np.subtract(balance(z + e), balance(z - e))) / (2 * h)
                        for e in (np.array([h, 0.0]), np.array([0.0, h]))]
                return np.column_stack(cols)

            # Newton from straight: the first step is the linear tyres' answer. (MINPACK's
            # hybrid method, scipy's root, stalls here: its steps scale with |z|, which a
            # nearly straight trim makes vanish.)
            z = np.zeros(2)
            for _ in range(TRIM_ITERATIONS):
                residual = balance(z)
                if max(abs(v) for v in residual) <= 1e-12:
                    break
                try:
                    z = z - np.linalg.solve(jacobian(z), residual)
                except np.linalg.LinAlgError:
                    break
            if not (np.all(np.isfinite(z)) and max(abs(v) for v in balance(z)) <= 1e-12):
                raise ValueError(f"no steady state of the {self.model} plant at curvature "
                                 f"{curvature:g} 1/m and {vx:g} m/s (beyond the tyres' "
                                 f"friction)")
            wheel, vy = float(z[0]), float(z[1])
            r, beta = curvature * math.hypot(vx, vy), math.atan2(vy, vx)
        else:
            c = curvature * (p.wheelbase_m + self._understeer * vx * vx) / p.wheelbase_m
            if abs(c * p.cg_to_rear_m) >= 1.0:
                raise ValueError(f"no steady state of the kinematic plant at curvature "
                                 f"{curvature:g} 1/m")
            tan_d = c * p.wheelbase_m / math.sqrt(1.0 - (c * p.cg_to_rear_m) ** 2)
            wheel = math.atan(tan_d)
            beta = math.atan(p.cg_to_rear_m * tan_d / p.wheelbase_m)
            vy, r = vx * math.sin(beta), curvature * vx
        steer = wheel - self.steer_offset
        if abs(steer) > p.max_steer_rad:
            raise ValueError(f"the steady state needs {steer:.3g} rad of steering, beyond the "
                             f"limit {p.max_steer_rad:g} rad")
        st[STEER], st[LAT_VEL], st[YAW_RATE] = steer, vy, r
        st[YAW] -= beta
        self.lat_accel = vx * r
        self._in_flight = deque([steer] * len(self._in_flight))

    def _kinematic_step(self, st: list, delta: float, v: float, dt: float) -> None:
        p = self.params
        tan_d = math.tan(delta)
        beta = math.atan(p.cg_to_rear_m * tan_d / p.wheelbase_m)
        r = v * math.cos(beta) * tan_d / (p.wheelbase_m + self._understeer * v * v)
        yaw_mid = st[YAW] + 0.5 * r * dt
        st[X] += v * dt * math.cos(yaw_mid + beta)
        st[Y] += v * dt * math.sin(yaw_mid + beta)
        st[YAW] += r * dt
        st[LAT_VEL] = v * math.sin(beta)
        st[YAW_RATE] = r
        self.lat_accel = v * r

    def _accelerations(self, delta: float, vx: float, vy: float, r: float
                       ) -> tuple[float, float]:
        """The single track's lateral and yaw accelerations [m/s^2, rad/s^2] at road-wheel
        angle ``delta`` [rad], speeds ``vx``, ``vy`` [m/s] and yaw rate ``r`` [rad/s]."""
        p = self.params
        lf, lr = p.cg_to_front_m, p.cg_to_rear_m
        alpha_f = delta - (vy + lf * r) / vx
        alpha_r = -(vy - lr * r) / vx
        if self.model == "nonlinear":
            fyf = fiala_force(alpha_f, p.cornering_front_npr, self._mu_fz[0])
            fyr = fiala_force(alpha_r, p.cornering_rear_npr, self._mu_fz[1])
        else:
            fyf = p.cornering_front_npr * alpha_f
            fyr = p.cornering_rear_npr * alpha_r
        cos_d = math.cos(delta)
        vy_dot = (fyf * cos_d + fyr + self.crosswind) / p.mass_kg - vx * r
        r_dot = (lf * fyf * cos_d - lr * fyr) / p.yaw_inertia_kgm2
        return vy_dot, r_dot

    def _dynamic_step(self, st: list, delta: float, vx: float, dt: float) -> None:
        vy, r = st[LAT_VEL], st[YAW_RATE]
        vy_dot, r_dot = self._accelerations(delta, vx, vy, r)
        # Semi-implicit Euler: velocities first, then the pose with the new velocities.
        vy += vy_dot * dt
        r += r_dot * dt
        yaw_mid = st[YAW] + 0.5 * r * dt
        c, s = math.cos(yaw_mid), math.sin(yaw_mid)
        st[X] += (vx * c - vy * s) * dt
        st[Y] += (vx * s + vy * c) * dt
        st[YAW] += r * dt
        st[LAT_VEL], st[YAW_RATE] = vy, r
        self.lat_accel = vy_dot + vx * r
