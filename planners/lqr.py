"""LQR (python-control ``dlqr``) on the linear lateral error model, tracking D_o.

u = u_ref - K (x - x_ref); on the kinematic bicycle (``model = "kinematic"``) x = [e_y, e_psi,
delta], x_ref = [0, psi_ref, u_ref] and
(u_ref, psi_ref) the model's steady state on the curve (the curvature feed-forward,
:meth:`~hybrid_drive.planners.lateral.LateralModel.feedforward`), K from ``control.dlqr`` on
the model discretised at the control period (zero-order hold), computed per speed (cached on a
0.25 m/s grid) with the lateral weight scheduled as the MPCs' (w_y (v_ref / v)^2). With
``model = "dynamic"``, the default, the gain is designed on the MPCs' single-track model with
linear tyres (:mod:`~hybrid_drive.planners.single_track`): x = [e_y, e_psi, delta, v_y, r]
with r the measured yaw rate less the disturbance estimate's d_psi, x_ref that model's steady
state on the curve (v_y and r unweighted in Q, so the gain is that of the same cost on a car
whose tyres take time to turn it). The command is delay-compensated like the MPCs' and
saturated at their limits (lateral acceleration beyond the curve's, steering angle and rate).

Offset-free (``offset_free``, on by default): the MPCs' disturbance estimate
(:mod:`~hybrid_drive.planners.disturbance`) enters the steady state and the delay
compensation, so a constant disturbance (a misalignment, a crosswind, the tyres' understeer)
leaves no steady offset; the estimate is frozen through a lane change, so it does not wind up
there.

Integral action (``weight_integral`` > 0, off by default): the state gains z = sum e_y dt,
z_k+1 = z_k + dt e_y,k, and ``control.dlqr`` on the augmented model gives
u = u_ref - K_x (x - x_ref) - k_z z, which drives a constant disturbance's steady offset to
zero too (anti-windup: z is frozen while the offset is beyond ``max_offset_m``, in a lane
change, and its share of u is clamped; on the tyre plants it still winds up across a lane
change's transient: docs/plants.md).

For notebooks: :func:`lateral_statespace` gives the model as a ``control.ss`` system and
:func:`loop_analysis` its closed-loop poles and the stability margins of the loop broken at
the steering command.
"""

from __future__ import annotations

import math

import control
import numpy as np

from hybrid_drive.types import ControlObservation, SteeringCommand

from .disturbance import DisturbanceObserver
from .lateral import (InFlight, LateralModel, clip_command, lateral_steer_bound, speed_weight,
                      tracking_state)
from .settings import LQRSettings
from .single_track import prediction_model

_SPEED_GRID_MPS = 0.25


def lateral_statespace(vehicle, speed: float, dt: float | None = None) -> control.StateSpace:
    """The linear lateral error model as ``control.ss`` (outputs e_y and e_psi).

    Parameters
    ----------
    vehicle : VehicleParams
    speed : float
        [m/s]
    dt : float, optional
        Sampling time [s] for the zero-order-hold discrete model; continuous if None.
    """
    model = LateralModel.of(vehicle)
    C = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    if dt is None:
        A, B, _ = model.continuous(speed)
        return control.ss(A, B.reshape(3, 1), C, np.zeros((2, 1)),
                          states=["e_y", "e_psi", "delta"], inputs=["u"], outputs=["e_y", "e_psi"])
    Ad, Bd, _ = model.discrete(speed, dt)
    return control.ss(Ad, Bd.reshape(3, 1), C, np.zeros((2, 1)), dt,
                      states=["e_y", "e_psi", "delta"], inputs=["u"], outputs=["e_y", "e_psi"])


class LQR:
    """The LQR steering controller (``lqr``).

    Parameters
    ----------
    vehicle : VehicleParams
    control_dt_s : float
    settings : LQRSettings, optional
    """

    name = "lqr"

    def __init__(self, vehicle, control_dt_s: float, settings: LQRSettings | None = None):
        self.settings = settings or LQRSettings()
        self.vehicle = vehicle
        self.dt = control_dt_s
        self.model = prediction_model(vehicle, self.settings)
        self.in_flight = InFlight(vehicle.actuation_delay_s, control_dt_s)
        self.observer = DisturbanceObserver(self.model, control_dt_s, self.settings) \
            if self.settings.offset_free else None
        self._gains: dict[tuple[float, bool], np.ndarray] = {}
        self.reset()

    def reset(self, seed: int | None = None) -> None:
        """Forget the commands in flight, the disturbance and the integral."""
        self._last_u: float | None = None
        self._z = 0.0
        #: This tick's disturbance estimate [d_y, d_psi] (zeros unless offset-free).
        self.disturbance = np.zeros(2)
        if self.observer is not None:
            self.observer.reset()

    def weights(self, speed: float) -> tuple[np.ndarray, np.ndarray]:
        """(Q, R) at ``speed`` (the dynamic model's v_y and r unweighted)."""
        s = self.settings
        Q = np.zeros((self.model.n_states, self.model.n_states))
        Q[:3, :3] = np.diag([speed_weight(s.weight_offset, speed, s.reference_speed_mps),
                             s.weight_heading, s.weight_delta])
        return Q, np.array([[s.weight_steer]])

    def gain(self, speed: float) -> np.ndarray:
        """The (1, n) LQR gain at ``speed`` (on the 0.25 m/s grid; n = 3 for the kinematic
        model, 5 for the dynamic one)."""
        return self._gain(speed, integral=False)

    def integral_gain(self, speed: float) -> np.ndarray:
        """The (1, n + 1) gain [K_x, k_z] of the model augmented with the integral of e_y."""
        return self._gain(speed, integral=True)

    def _gain(self, speed: float, integral: bool) -> np.ndarray:
        """``control.dlqr`` on the model at ``speed`` rounded to the grid, cached."""
        v = max(round(speed / _SPEED_GRID_MPS) * _SPEED_GRID_MPS, _SPEED_GRID_MPS)
        if (v, integral) not in self._gains:
            n = self.model.n_states
            Ad, Bd, _ = self.model.discrete(v, self.dt)
            A, B = Ad, Bd.reshape(n, 1)
            Q, R = self.weights(v)
            if integral:  # z_k+1 = z_k + dt e_y,k
                A, B, Qz = np.zeros((n + 1, n + 1)), np.vstack([B, [[0.0]]]), \
                    np.zeros((n + 1, n + 1))
                A[:n, :n], A[n, 0], A[n, n] = Ad, self.dt, 1.0
                Qz[:n, :n], Qz[n, n] = Q, self.settings.weight_integral
                Q = Qz
            K, _, _ = control.dlqr(A, B, Q, R)
            self._gains[(v, integral)] = np.asarray(K)
        return self._gains[(v, integral)]

    def step(self, obs: ControlObservation) -> SteeringCommand:
        """Delay-compensated LQR command for this tick."""
        x, speed, curvature = tracking_state(obs)
        if self.observer is not None:
            self.disturbance = self.observer.update(x, speed, curvature)
        d, vp = self.disturbance, self.vehicle
        x = self.model.state_of(obs, d)[0]
        # the curve's steady state: the gain's reference and the saturation band's centre
        x_ref = self.model.steady_state(curvature, speed, d) if math.isfinite(curvature) \
            else np.zeros(self.model.n_states)
        u_ref = float(x_ref[2])
        if self._last_u is None:
            self.in_flight.reset(obs.steer)
            self._last_u = obs.steer
        if not np.isfinite(x).all() or not math.isfinite(curvature):
            u, status = self._last_u, 1
        else:
            x0 = self.in_flight.predict(self.model, x, speed, curvature, d)
            # a lane change is a 3-4 m step: limited, it is driven at a bounded approach
            # angle instead of winding up the saturation below (and overshooting)
            s = self.settings
            tracking = abs(x0[0]) < s.max_offset_m
            x0[0] = min(max(x0[0], -s.max_offset_m), s.max_offset_m)
            error = x0 - x_ref
            if s.weight_integral > 0:
                k, n = self.integral_gain(speed)[0], self.model.n_states
                if tracking:  # the measured offset: the prediction carries the model's bias
                    self._z += self.dt * float(x[0])
                limit = s.max_integral_steer_rad / max(abs(float(k[n])), 1e-12)
                self._z = min(max(self._z, -limit), limit)
                u = u_ref - float(k[:n] @ error) - float(k[n]) * self._z
            else:
                u = u_ref - float((self.gain(speed) @ error)[0])
            status = 0
        # the MPCs' limits as saturation: lateral acceleration beyond the curve's, angle, rate
        lat = lateral_steer_bound(self.settings.max_lateral_accel_mps2, speed, vp.wheelbase_m)
        u = clip_command(u, self._last_u, vp, self.dt, u_ref - lat, u_ref + lat)
        self.in_flight.sent(u)
        self._last_u = u
        return SteeringCommand(u, self.name, {"status": status, "integral": self._z,
                                              "disturbance_drift_mps": float(d[0]),
                                              "disturbance_yaw_radps": float(d[1])})


def loop_analysis(vehicle, speed: float, dt: float, settings: LQRSettings | None = None) -> dict:
    """Closed-loop poles and margins of the LQR at ``speed`` (for notebooks and tests).

    Returns
    -------
    dict
        ``gain`` (1, 3), ``poles`` (closed loop, discrete), ``phase_margin_deg`` and
        ``gain_crossover_radps`` of the loop K (zI - A)^-1 B broken at u, and
        ``upper_gain_margin``: the smallest gain margin at a phase crossover above the gain
        crossover (``inf`` if none; the plant's double integrator puts a phase crossover near
        0 rad/s, below the gain crossover, which bounds only gain reductions to 0).
    """
    lqr = LQR(vehicle, dt, settings)
    K = lqr.gain(speed)
    Ad, Bd, _ = lqr.model.discrete(speed, dt)
    loop = control.ss(Ad, Bd.reshape(-1, 1), K, np.zeros((1, 1)), dt)
    gm, pm, _, wpc, wgc, _ = control.stability_margins(loop, returnall=True)
    i = int(np.argmin(np.abs(np.asarray(pm))))
    w_gain = float(np.asarray(wgc)[i])
    upper = [g for g, w in zip(np.atleast_1d(gm), np.atleast_1d(wpc)) if w > w_gain]
    return {"gain": K, "poles": np.linalg.eigvals(Ad - np.outer(Bd, K)),
            "phase_margin_deg": float(np.asarray(pm)[i]), "gain_crossover_radps": w_gain,
            "upper_gain_margin": float(min(upper)) if upper else math.inf}
