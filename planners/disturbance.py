"""The disturbance estimate of offset-free MPC: what the car does that the controllers' model
does not say.

The model-based controllers predict with the kinematic bicycle (:mod:`~hybrid_drive.planners.
lateral`). A real car differs by a steering misalignment, understeer (its yaw rate falls short
of the kinematic one, more so the harder it corners), a crosswind or a banked road. Offset-free
MPC (Pannocchia & Rawlings, AIChE J. 49(2), 2003; Maeder, Borrelli & Morari, Automatica 45(10),
2009) augments the model with constant disturbances, one per measured output, estimates them
from the measured error, and plans with them; then, once the estimate has settled, the
measured error has no steady offset whatever the constant mismatch is.

Here the disturbances add to the rates of the two measured error states::

    e_y'   = v sin(e_psi + beta) + d_y          d_y   lateral drift [m/s]
    e_psi' = (kinematic yaw rate) - ... + d_psi  d_psi yaw-rate deficit or excess [rad/s]

(a misalignment or understeer is mostly d_psi, a crosswind mostly d_y), and the steering
angle delta, measured, is the input. A Kalman filter (filterpy's update) on z = [e_y, e_psi,
d_y, d_psi], with the disturbances as random walks and the measured e_y and e_psi as its
measurements, estimates them: its mean is propagated with the nonlinear model over the control
period (RK4, delta moving linearly from the last measured angle to this one), its covariance
with the model linearised about the lane.

A target that jumps (a lane change moves D_o by a lane width) is not a disturbance: an
innovation beyond :data:`JUMP_OFFSET_M` or :data:`JUMP_HEADING_RAD` re-seeds the error states
at the measurement and keeps the disturbance. Nor is a manoeuvre: from such a jump until the
offset error first comes within :data:`FREEZE_OFFSET_M` (a lane change under way) the kinematic
model's transient mismatch (the real car's yaw and side-slip dynamics) would swing the
estimate, which then feeds back; there the estimate is frozen and the error states follow the
measurement (conditional integration, the anti-windup of integral action). An error that grows
beyond it afterwards is no manoeuvre but a drift (another controller drives, or the car does
what the model does not say): the estimate goes on, since that is when the NMPC needs it (a
frozen estimate from before a curve's change of direction centred the comfort band on the wrong
steering, and the band then blocked the correction: docs/plants.md). The estimate is held within
:data:`MAX_DRIFT_MPS` and :data:`MAX_YAW_RATE_RADPS` (a corrupted map must not move the
steady state far).
"""

from __future__ import annotations

import math

import numpy as np
from filterpy.kalman import update

#: An offset innovation beyond this is a new target, not a disturbance [m].
JUMP_OFFSET_M = 0.5
#: A heading innovation beyond this is a new target frame [rad].
JUMP_HEADING_RAD = 0.1
#: Beyond this offset error after a target jump the estimate is frozen (a manoeuvre, not a
#: disturbance), until the error first comes within it [m].
FREEZE_OFFSET_M = 0.5
#: Bound on the estimated lateral drift d_y [m/s].
MAX_DRIFT_MPS = 1.0
#: Bound on the estimated yaw-rate disturbance d_psi [rad/s].
MAX_YAW_RATE_RADPS = 0.2
#: Process noise of the error states themselves (model error not of constant kind)
#: [m^2/s, rad^2/s].
_STATE_NOISE = (1e-5, 1e-6)
_H = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]])


class DisturbanceObserver:
    """Kalman estimate of d = [d_y, d_psi] (module docstring).

    Parameters
    ----------
    model : LateralModel
        The controllers' error model.
    dt : float
        Control period [s]: one update a tick.
    settings : MPCSettings
        ``disturbance_walk_lateral_mps`` and ``disturbance_walk_yaw_radps`` (the random walks'
        densities [m/s/sqrt(s)], [rad/s/sqrt(s)]) set how fast the estimate follows a change;
        ``estimate_offset_std_m`` and ``estimate_heading_std_rad`` are the measurements' noise.
    """

    def __init__(self, model, dt: float, settings) -> None:
        self.model = model
        self.dt = dt
        s = settings
        self._Q = np.diag([_STATE_NOISE[0] * dt, _STATE_NOISE[1] * dt,
                           s.disturbance_walk_lateral_mps ** 2 * dt,
                           s.disturbance_walk_yaw_radps ** 2 * dt])
        self._R = np.diag([s.estimate_offset_std_m ** 2, s.estimate_heading_std_rad ** 2])
        self._P0 = np.diag([s.estimate_offset_std_m ** 2, s.estimate_heading_std_rad ** 2,
                            0.0, 0.0])
        self.reset()

    def reset(self) -> None:
        """No disturbance, and no measurement yet."""
        self._z = np.zeros(4)
        self._P = np.diag([0.0, 0.0, (0.1 * MAX_DRIFT_MPS) ** 2, (0.1 * MAX_YAW_RATE_RADPS) ** 2])
        self._last: tuple[float, float] | None = None  # (delta, speed) of the last update
        self._manoeuvre = False  # since a target jump, the error not yet within FREEZE_OFFSET_M

    @property
    def estimate(self) -> np.ndarray:
        """[d_y [m/s], d_psi [rad/s]]."""
        return self._z[2:].copy()

    def update(self, x: np.ndarray, speed: float, curvature: float) -> np.ndarray:
        """Take this tick's measured error state ``x`` = [e_y, e_psi, delta]; the estimate.

        A tick without a finite measurement leaves the estimate, and the next one re-seeds
        the error states."""
        if not (np.isfinite(x).all() and math.isfinite(curvature) and math.isfinite(speed)):
            self._last = None
            return self.estimate
        delta = float(x[2])
        if self._last is None:
            self._seed(x)
        else:
            self._predict(*self._last, delta, curvature)
            innovation = x[:2] - self._z[:2]
            jump = abs(innovation[0]) > JUMP_OFFSET_M or abs(innovation[1]) > JUMP_HEADING_RAD
            if jump or (self._manoeuvre and abs(x[0]) > FREEZE_OFFSET_M):
                self._seed(x)
            else:
                self._manoeuvre = False
                self._z, self._P = update(self._z, self._P, x[:2], self._R, _H)
                self._z[2] = min(max(self._z[2], -MAX_DRIFT_MPS), MAX_DRIFT_MPS)
                self._z[3] = min(max(self._z[3], -MAX_YAW_RATE_RADPS), MAX_YAW_RATE_RADPS)
        self._last = (delta, max(speed, 0.0))
        return self.estimate

    def _seed(self, x: np.ndarray) -> None:
        """The error states at the measurement, the disturbance kept; a manoeuvre while the
        offset error is beyond :data:`FREEZE_OFFSET_M`."""
        self._manoeuvre = abs(x[0]) > FREEZE_OFFSET_M
        self._z[:2] = x[:2]
        self._P[:2, :] = 0.0
        self._P[:, :2] = 0.0
        self._P[:2, :2] = self._P0[:2, :2]

    def _predict(self, delta0: float, speed: float, delta1: float, curvature: float) -> None:
        dt, v = self.dt, speed
        d = self._z[2:]
        rates = self.model.rates
        z = self._z[:2]
        mid = 0.5 * (delta0 + delta1)
        k1 = rates(z, delta0, v, curvature, d)
        k2 = rates(z + 0.5 * dt * k1, mid, v, curvature, d)
        k3 = rates(z + 0.5 * dt * k2, mid, v, curvature, d)
        k4 = rates(z + dt * k3, delta1, v, curvature, d)
        self._z[:2] = z + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        F = np.eye(4)
        F[0, 1], F[0, 2], F[0, 3], F[1, 3] = v * dt, dt, 0.5 * v * dt * dt, dt
        self._P = F @ self._P @ F.T + self._Q
