"""Vehicle models: kinematic bicycle and linear-tyre dynamic bicycle, with a steering actuator.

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

import numpy as np

from ..types import LAT_VEL, SPEED, STATE_SIZE, STEER, X, Y, YAW, YAW_RATE
from ..vehicle_params import VehicleParams

__all__ = ["VEHICLE_MODELS", "Vehicle", "VehicleParams"]

VEHICLE_MODELS = ("kinematic", "dynamic")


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
