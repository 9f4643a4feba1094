"""Vehicle models: kinematic bicycle and linear-tyre dynamic bicycle, with a steering actuator.

Both models are written at the centre of gravity (CG) with the state layout of
:mod:`hybrid_drive.types`. The steering actuator between command and wheels is, in order:
a pure actuation delay, the steering-angle limit, a first-order lag whose rate is clipped to the
steering-rate limit. Speed follows a speed command through a proportional law clipped to the
acceleration and braking limits.

The default geometry is that of a first-generation CHERY TIGGO (T11), the paper's car (sec. IV):
wheelbase 2.51 m, length 4.285 m, width 1.765 m, track 1.505 m, kerb mass about 1500 kg
(manufacturer's data sheet figures, recalled; the wheelbase matches REFERENCES.md's "about
2.5 m"). The tyre, inertia and actuator values are typical compact-SUV figures, not the TIGGO's
own, which are not published.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from .._checks import require_positive
from ..types import LAT_VEL, SPEED, STATE_SIZE, STEER, X, Y, YAW, YAW_RATE

VEHICLE_MODELS = ("kinematic", "dynamic")


@dataclass(frozen=True)
class VehicleParams:
    """Physical and actuator parameters of the car.

    Attributes
    ----------
    wheelbase_m : float
        Distance between the axles, L [m]. CHERY TIGGO: 2.51.
    cg_to_front_m : float
        Distance from the CG to the front axle, l_f [m]; l_r = L - l_f.
    length_m, width_m : float
        Footprint of the body [m], centred on the middle of the wheelbase.
    track_m : float
        Distance between the left and right wheels [m].
    max_steer_rad : float
        Road-wheel steering-angle limit [rad] (0.61 rad = 35 degrees).
    max_steer_rate_radps : float
        Road-wheel steering-rate limit [rad/s] (0.7 rad/s = 40 degrees/s, the low end of the
        40-60 degrees/s that production MPCs constrain to).
    steer_time_constant_s : float
        Time constant of the first-order steering lag [s]; 0 for none.
    actuation_delay_s : float
        Pure delay between a steering command and the actuator [s]; 0 for none.
    max_accel_mps2, max_decel_mps2 : float
        Acceleration and braking limits [m/s^2], both positive.
    speed_gain_per_s : float
        Gain of the proportional speed law [1/s].
    mass_kg : float
        Mass [kg] (dynamic model).
    yaw_inertia_kgm2 : float
        Yaw moment of inertia [kg m^2] (dynamic model).
    cornering_front_npr, cornering_rear_npr : float
        Cornering stiffness of the front and rear axle [N/rad] (dynamic model).
    steering_ratio : float
        Steering-wheel angle over road-wheel angle [-]; used for steering-wheel metrics.
    min_dynamic_speed_mps : float
        Below this speed the dynamic model falls back to the kinematic one (the linear tyre
        model is singular at standstill) [m/s].
    """

    wheelbase_m: float = 2.51
    cg_to_front_m: float = 1.10
    length_m: float = 4.285
    width_m: float = 1.765
    track_m: float = 1.505
    max_steer_rad: float = 0.61
    max_steer_rate_radps: float = 0.70
    steer_time_constant_s: float = 0.10
    actuation_delay_s: float = 0.05
    max_accel_mps2: float = 2.5
    max_decel_mps2: float = 7.0
    speed_gain_per_s: float = 1.0
    mass_kg: float = 1500.0
    yaw_inertia_kgm2: float = 2600.0
    cornering_front_npr: float = 85000.0
    cornering_rear_npr: float = 95000.0
    steering_ratio: float = 16.0
    min_dynamic_speed_mps: float = 3.0

    def __post_init__(self) -> None:
        positive = ("wheelbase_m", "cg_to_front_m", "length_m", "width_m", "track_m",
                    "max_steer_rad", "max_steer_rate_radps", "max_accel_mps2", "max_decel_mps2",
                    "speed_gain_per_s", "mass_kg", "yaw_inertia_kgm2", "cornering_front_npr",
                    "cornering_rear_npr", "steering_ratio", "min_dynamic_speed_mps")
        require_positive(self, positive, "vehicle ")
        for name in ("steer_time_constant_s", "actuation_delay_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0 <= value <= 2):
                raise ValueError(f"vehicle {name} must be in [0, 2] s, got {value!r}")
        if self.cg_to_front_m >= self.wheelbase_m:
            raise ValueError(f"vehicle cg_to_front_m ({self.cg_to_front_m}) must be less than "
                             f"wheelbase_m ({self.wheelbase_m})")
        if self.max_steer_rad >= 1.2:
            raise ValueError(f"vehicle max_steer_rad must be below 1.2 rad, "
                             f"got {self.max_steer_rad}")

    @property
    def cg_to_rear_m(self) -> float:
        """Distance from the CG to the rear axle, l_r [m]."""
        return self.wheelbase_m - self.cg_to_front_m

    @property
    def footprint_offset_m(self) -> float:
        """Distance from the CG forward to the centre of the footprint [m]."""
        return self.cg_to_front_m - 0.5 * self.wheelbase_m


class Vehicle:
    """A car with a steering actuator, integrated at a fixed physics step.

    Parameters
    ----------
    params : VehicleParams
    model : str
        ``"kinematic"`` (kinematic bicycle at the CG, slip angle beta = atan(l_r tan(delta) / L))
        or ``"dynamic"`` (linear-tyre single-track model).
    dt : float
        Physics step [s].
    state : numpy.ndarray
        Initial state in the layout of :mod:`hybrid_drive.types`.
    """

    def __init__(self, params: VehicleParams, model: str, dt: float, state: np.ndarray) -> None:
        if model not in VEHICLE_MODELS:
            raise ValueError(f"vehicle model must be one of {VEHICLE_MODELS}, got {model!r}")
        if not (math.isfinite(dt) and 0 < dt <= 0.05):
            raise ValueError(f"physics step must be in (0, 0.05] s, got {dt!r}")
        state = np.asarray(state, dtype=float)
        if state.shape != (STATE_SIZE,) or not np.all(np.isfinite(state)):
            raise ValueError(f"vehicle state must be {STATE_SIZE} finite numbers")
        self.params, self.model, self.dt = params, model, dt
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
        dynamic = self.model == "dynamic"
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
                self._dynamic_step(st, delta, v_mid, dt)
            else:
                self._kinematic_step(st, delta, v_mid, dt)
            st[SPEED] = v_new
            st[STEER] = delta
            if lat_accel_trace is not None:
                lat_accel_trace.append(self.lat_accel)

    def _kinematic_step(self, st: list, delta: float, v: float, dt: float) -> None:
        p = self.params
        tan_d = math.tan(delta)
        beta = math.atan(p.cg_to_rear_m * tan_d / p.wheelbase_m)
        r = v * math.cos(beta) * tan_d / p.wheelbase_m
        yaw_mid = st[YAW] + 0.5 * r * dt
        st[X] += v * dt * math.cos(yaw_mid + beta)
        st[Y] += v * dt * math.sin(yaw_mid + beta)
        st[YAW] += r * dt
        st[LAT_VEL] = v * math.sin(beta)
        st[YAW_RATE] = r
        self.lat_accel = v * r

    def _dynamic_step(self, st: list, delta: float, vx: float, dt: float) -> None:
        p = self.params
        lf, lr = p.cg_to_front_m, p.cg_to_rear_m
        vy, r = st[LAT_VEL], st[YAW_RATE]
        alpha_f = delta - (vy + lf * r) / vx
        alpha_r = -(vy - lr * r) / vx
        fyf = p.cornering_front_npr * alpha_f
        fyr = p.cornering_rear_npr * alpha_r
        cos_d = math.cos(delta)
        vy_dot = (fyf * cos_d + fyr) / p.mass_kg - vx * r
        r_dot = (lf * fyf * cos_d - lr * fyr) / p.yaw_inertia_kgm2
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
