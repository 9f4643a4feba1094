"""The dynamic single-track model in path coordinates: the NMPC's second prediction model
(``nmpc.model = "dynamic"``).

State (the first three as the kinematic model's, :mod:`~hybrid_drive.planners.lateral`, so a
plan's offset, heading and steering read alike)::

    x = [e_y, e_psi, delta, v_y, r]
        v_y  lateral velocity of the centre of gravity in the car's frame [m/s]
        r    yaw rate [rad/s]

Single-track (bicycle) model with linear tyres (Rajamani, *Vehicle Dynamics and Control*, 2nd
ed., sec. 2.3; the simulator's ``dynamic`` plant), at the speed v along the car's axis::

    alpha_f = delta - (v_y + l_f r) / v_t        alpha_r = -(v_y - l_r r) / v_t
    v_y'    = (C_f alpha_f cos(delta) + C_r alpha_r) / m - v r
    r'      = (l_f C_f alpha_f cos(delta) - l_r C_r alpha_r) / I_z
    e_y'    = v sin(e_psi) + v_y cos(e_psi) + d_y
    e_psi'  = r - kappa (v cos(e_psi) - v_y sin(e_psi)) / (1 - kappa e_y) + d_psi
    delta'  = (u - delta) / tau

with v_t = v. Below :data:`MIN_TYRE_SPEED_MPS` the slip angles of the linear tyre grow
singular and its modes stiff (their eigenvalues about -(C_f + C_r) / (m v)); there the tyres
are those of the car at v_t = :data:`MIN_TYRE_SPEED_MPS` (v_t in the slip angles and in
the -v_t r of v_y') and the path is driven at the true speed with v_y and r scaled by v / v_t: the
car then follows the path of the car at v_t, near the kinematic bicycle's at such speeds (the
understeer K_us v_t^2 is 8 % of L at 8 m/s for the default car; what is left the disturbance
estimate takes), and the yaw rate v delta / L of the kinematic plant, which the simulator's
``dynamic`` plant is below its ``min_dynamic_speed_mps``. The
disturbances d_y, d_psi are those of offset-free MPC (:mod:`~hybrid_drive.planners.
disturbance`), now of what this model does not say (a misalignment, a crosswind, tyres that
saturate).

An interval is integrated in RK4 steps of at most :data:`MAX_RK4_STEP_S` (RK4 is stable to
|lambda h| of about 2.8, the tyre modes are the fastest): the NMPC's 0.15 s step in one, whose
Jacobian is what the real-time iteration's linearisation costs (half that of two steps of
0.075 s with v_t at least 5 m/s, where one step of 0.15 s is unstable below about 6.5 m/s).
Over a 3 s steering manoeuvre one step of 0.15 s predicts the offset within 4 mm of a fine
integration at every speed.

The model is built from the same :class:`~hybrid_drive.vehicle_params.VehicleParams` as the
plant: above :data:`MIN_TYRE_SPEED_MPS` exact for the ``dynamic`` plant but for the actuation
delay (compensated separately), the linearisation of the ``nonlinear`` (Fiala) plant's tyres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hybrid_drive.types import ControlObservation
from hybrid_drive.vehicle_params import VehicleParams

from .lateral import (MIN_MODEL_SPEED_MPS, RecedingHorizon, math_of, rk4, tracking_state,
                      zero_order_hold)

#: Least speed the tyres are evaluated at [m/s] (module docstring).
MIN_TYRE_SPEED_MPS = 8.0
#: Longest RK4 step of the prediction [s]: stable for the tyre modes at MIN_TYRE_SPEED_MPS
#: (eigenvalues about -14.5 +- 3i / s there for the default car: |lambda h| 2.2).
MAX_RK4_STEP_S = 0.15


@dataclass(frozen=True)
class SingleTrackModel:
    """The dynamic single-track model of one car (module docstring), with the interface of
    :class:`~hybrid_drive.planners.lateral.LateralModel`.

    Attributes
    ----------
    wheelbase_m, cg_to_rear_m : float
        L and l_r [m] (l_f = L - l_r).
    steer_time_constant_s : float
        First-order steering lag tau [s] (> 0).
    mass_kg, yaw_inertia_kgm2 : float
        m [kg] and I_z [kg m^2].
    cornering_front_npr, cornering_rear_npr : float
        C_f and C_r [N/rad].
    min_tyre_speed_mps : float
        The least v_t [m/s] (module docstring).
    """

    #: Size of the state x = [e_y, e_psi, delta, v_y, r].
    n_states = 5

    wheelbase_m: float
    cg_to_rear_m: float
    steer_time_constant_s: float
    mass_kg: float
    yaw_inertia_kgm2: float
    cornering_front_npr: float
    cornering_rear_npr: float
    min_tyre_speed_mps: float = MIN_TYRE_SPEED_MPS

    @classmethod
    def of(cls, vehicle: VehicleParams) -> "SingleTrackModel":
        """The model of ``vehicle`` (a lag of 0 is taken as 10 ms, the model needs one)."""
        return cls(vehicle.wheelbase_m, vehicle.cg_to_rear_m,
                   max(vehicle.steer_time_constant_s, 0.01), vehicle.mass_kg,
                   vehicle.yaw_inertia_kgm2, vehicle.cornering_front_npr,
                   vehicle.cornering_rear_npr)

    @property
    def cg_to_front_m(self) -> float:
        """l_f [m]."""
        return self.wheelbase_m - self.cg_to_rear_m

    @property
    def understeer_gradient(self) -> float:
        """K_us = (m / L) (l_r / C_f - l_f / C_r) [rad/(m/s^2)]."""
        return self.mass_kg / self.wheelbase_m * (self.cg_to_rear_m / self.cornering_front_npr
                                                  - self.cg_to_front_m
                                                  / self.cornering_rear_npr)

    def yaw_wheelbase(self, speed: float) -> float:
        """L + K_us v^2 [m]: the steady-state steering per unit curvature at ``speed``."""
        return self.wheelbase_m + self.understeer_gradient * speed * speed

    def _tyre_speed(self, speed):
        """v_t of ``speed`` (a number or a CasADi symbol)."""
        op = math_of(speed)
        return max(speed, self.min_tyre_speed_mps) if op is math \
            else op.fmax(speed, self.min_tyre_speed_mps)

    def derivative(self, x, u, speed, curvature, disturbance=(0.0, 0.0)) -> list:
        """x' under the command ``u`` (module docstring), plus the ``disturbance`` [d_y,
        d_psi]; numbers or CasADi symbols."""
        op = math_of(x, speed)
        lf, lr = self.cg_to_front_m, self.cg_to_rear_m
        v_t = self._tyre_speed(speed)
        e_y, e_psi, delta, v_y, r = x[0], x[1], x[2], x[3], x[4]
        front = self.cornering_front_npr * (delta - (v_y + lf * r) / v_t) * op.cos(delta)
        rear = -self.cornering_rear_npr * (v_y - lr * r) / v_t
        return [*self._path_rates(e_y, e_psi, v_y, r, speed, curvature, disturbance, op),
                (u - delta) / self.steer_time_constant_s,
                (front + rear) / self.mass_kg - v_t * r,
                (lf * front - lr * rear) / self.yaw_inertia_kgm2]

    def _path_rates(self, e_y, e_psi, v_y, r, speed, curvature, disturbance, op) -> list:
        """[e_y', e_psi'] of the car at ``speed`` with the tyre states (v_y, r) (scaled by
        v / v_t below :data:`MIN_TYRE_SPEED_MPS`)."""
        scale = speed / self._tyre_speed(speed)
        lateral, yaw = scale * v_y, scale * r
        return [speed * op.sin(e_psi) + lateral * op.cos(e_psi) + disturbance[0],
                yaw - curvature * (speed * op.cos(e_psi) - lateral * op.sin(e_psi))
                / (1 - curvature * e_y) + disturbance[1]]

    def _slip_per_yaw_rate(self, speed: float) -> float:
        """v_y / r of the steady state [m]: l_r - m v_t^2 l_f / (L C_r) (the rear axle's slip
        angle carries the lateral force m v_t r l_f / L)."""
        v_t = self._tyre_speed(max(speed, 0.0))
        return self.cg_to_rear_m - (self.mass_kg * v_t * v_t * self.cg_to_front_m
                                    / (self.wheelbase_m * self.cornering_rear_npr))

    def steady_yaw_rate(self, delta: float, speed: float) -> float:
        """The yaw-rate state r [rad/s] the tyres settle at under the steering ``delta`` [rad]
        (from v_y' = r' = 0: r = delta / (L / v_t + (m v_t / L) (l_r / (C_f cos delta)
        - l_f / C_r)); v_t delta / (L + K_us v_t^2) for small angles)."""
        v_t = self._tyre_speed(max(speed, 0.0))
        m, L = self.mass_kg, self.wheelbase_m
        return delta / (L / v_t + m * v_t / L * (self.cg_to_rear_m
                                                  / (self.cornering_front_npr * math.cos(delta))
                                                  - self.cg_to_front_m
                                                  / self.cornering_rear_npr))

    def rates(self, z: np.ndarray, delta: float, speed: float, curvature: float,
              disturbance: np.ndarray | None = None) -> np.ndarray:
        """[e_y', e_psi'] at z = [e_y, e_psi] with the tyres in their steady state for the
        steering ``delta`` (what the disturbance estimate propagates: the tyre modes settle
        within the control period), plus the ``disturbance`` [d_y, d_psi]."""
        d = (0.0, 0.0) if disturbance is None else disturbance
        r = self.steady_yaw_rate(delta, speed)
        return np.array(self._path_rates(z[0], z[1], self._slip_per_yaw_rate(speed) * r, r,
                                         speed, curvature, d, math))

    def state_of(self, obs: ControlObservation, disturbance: np.ndarray | None = None
                 ) -> tuple[np.ndarray, float, float]:
        """(x, speed, curvature) of an observation: the tracking state of
        :func:`~hybrid_drive.planners.lateral.tracking_state`; r the measured yaw rate at
        and above :data:`MIN_TYRE_SPEED_MPS` (below, or where it is not finite, the steady
        state's for the steering); v_y that of the steady state at r (not measured; its
        transient is short).

        With the ``disturbance`` [d_y, d_psi] of offset-free MPC, r is the measured yaw rate
        less d_psi: the yaw rate of the model, which d_psi completes to the car's. The
        measured one would hold the disturbance twice (in r, and in d_psi beside it), and
        the model, taking it for a tyre transient about to settle at its own steady state,
        would plan a correction that never comes true: a steady offset of centimetres under a
        misaligned steering (``tests/planners/test_offset_free.py``)."""
        x3, speed, curvature = tracking_state(obs)
        r = float(obs.cmap.yaw_rate)
        if speed < self.min_tyre_speed_mps or not math.isfinite(r):
            r = self.steady_yaw_rate(float(x3[2]), speed)
        elif disturbance is not None:
            r -= float(disturbance[1])
        return np.array([*x3, self._slip_per_yaw_rate(speed) * r, r]), speed, curvature

    def continuous(self, speed: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The model linearised about the lane's centre line (e_psi, delta, v_y, r small;
        cos(delta) = 1, kappa e_y = 0): (A, B, E) of x' = A x + B u + E kappa at ``speed``
        [m/s], what the linear MPC predicts with."""
        v = max(speed, MIN_MODEL_SPEED_MPS)
        v_t = self._tyre_speed(v)
        scale = v / v_t
        m, iz, tau = self.mass_kg, self.yaw_inertia_kgm2, self.steer_time_constant_s
        lf, lr = self.cg_to_front_m, self.cg_to_rear_m
        cf, cr = self.cornering_front_npr, self.cornering_rear_npr
        A = np.zeros((5, 5))
        A[0, 1], A[0, 3] = v, scale          # e_y' = v e_psi + v_y (v / v_t)
        A[1, 4] = scale                      # e_psi' = r (v / v_t) - v kappa
        A[2, 2] = -1.0 / tau
        A[3, 2] = cf / m                     # v_y' = (F_f + F_r) / m - v_t r
        A[3, 3] = -(cf + cr) / (m * v_t)
        A[3, 4] = (lr * cr - lf * cf) / (m * v_t) - v_t
        A[4, 2] = lf * cf / iz               # r' = (l_f F_f - l_r F_r) / I_z
        A[4, 3] = (lr * cr - lf * cf) / (iz * v_t)
        A[4, 4] = -(lf * lf * cf + lr * lr * cr) / (iz * v_t)
        B = np.array([0.0, 0.0, 1.0 / tau, 0.0, 0.0])
        E = np.array([0.0, -v, 0.0, 0.0, 0.0])
        return A, B, E

    def discrete(self, speed: float, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Zero-order-hold discretisation (Ad, Bd, Ed) of :meth:`continuous` over ``dt`` [s]
        (exact, by expm)."""
        return zero_order_hold(*self.continuous(speed), dt)

    def substeps(self, dt: float) -> int:
        """RK4 steps of at most :data:`MAX_RK4_STEP_S` an interval of ``dt`` [s] takes."""
        return max(1, math.ceil(dt / MAX_RK4_STEP_S - 1e-9))

    def step(self, x: np.ndarray, u: float, speed: float, curvature: float,
             dt: float, disturbance: np.ndarray | None = None) -> np.ndarray:
        """The state ``dt`` [s] later (RK4 in :meth:`substeps` steps)."""
        return rk4(self, x, u, speed, curvature, dt, disturbance)

    def feedforward(self, curvature: float, speed: float = 0.0,
                    disturbance: np.ndarray | None = None) -> tuple[float, float]:
        """Steady-state (steering, heading) that holds the target's centre (e_y = 0) on
        ``curvature``, the ``disturbance`` [d_y, d_psi] compensated when given
        (:meth:`steady_state`)."""
        x = self.steady_state(curvature, speed, disturbance)
        return float(x[2]), float(x[1])

    def steady_state(self, curvature: float, speed: float = 0.0,
                     disturbance: np.ndarray | None = None) -> np.ndarray:
        """The state x = [0, e_psi, delta, v_y, r] that holds the target's centre (e_y = 0)
        on ``curvature``, the ``disturbance`` [d_y, d_psi] compensated when given.

        From x' = 0: the yaw rate kappa (v cos e_psi - v_y sin e_psi) - d_psi, the axle
        forces m v_t r l_r / L (front, along the car's axis: over cos delta) and
        m v_t r l_f / L (rear) give v_y and delta through the slip angles, and
        v sin e_psi + v_y cos e_psi = -d_y gives e_psi (v_y, r scaled as in the module
        docstring); solved by fixed-point iteration from the straight car (a few iterations
        to machine precision at a road's curvatures). At low curvature this is
        delta = (L + K_us v^2) kappa, e_psi = -v_y / v.
        """
        drift, yaw = (0.0, 0.0) if disturbance is None else (float(disturbance[0]),
                                                             float(disturbance[1]))
        v = max(speed, MIN_MODEL_SPEED_MPS)
        v_t = self._tyre_speed(v)
        scale = v / v_t
        m, L, lf, lr = self.mass_kg, self.wheelbase_m, self.cg_to_front_m, self.cg_to_rear_m
        e_psi = lateral = delta = 0.0
        for _ in range(8):
            r = (curvature * (v * math.cos(e_psi) - lateral * math.sin(e_psi)) - yaw) / scale
            force = m * v_t * r / L
            v_y = lr * r - v_t * force * lf / self.cornering_rear_npr
            delta = force * lr / (self.cornering_front_npr * math.cos(delta)) \
                + (v_y + lf * r) / v_t
            delta = min(max(delta, -1.0), 1.0)
            lateral = scale * v_y
            sin_angle = min(max(-drift / math.hypot(v, lateral), -0.5), 0.5)
            e_psi = math.asin(sin_angle) - math.atan2(lateral, v)
        return np.array([0.0, e_psi, delta, v_y, r])


def prediction_model(vehicle: VehicleParams, settings):
    """The model an MPC or the LQR predicts with (``settings.model``,
    :class:`~hybrid_drive.planners.settings.MPCSettings`, ``LQRSettings``): the kinematic
    bicycle of :mod:`~hybrid_drive.planners.lateral` (``kinematic``, with the car's understeer
    unless ``settings.model_understeer`` is False) or this module's single-track model
    (``dynamic``)."""
    if settings.model == "dynamic":
        return SingleTrackModel.of(vehicle)
    return RecedingHorizon.prediction_model(vehicle, settings)
