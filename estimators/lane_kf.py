"""Kalman lane-state filter between perception and control (filterpy).

State (lane frame of the lane the car is in, SI units)::

    x = [e_y, e_psi, w, kappa, b]
        e_y    lateral offset of the centre of gravity from the lane centre, left positive [m]
        e_psi  heading of the car relative to the lane, positive left [rad]
        w      lane width [m]
        kappa  road curvature, positive turning left [1/m]
        b      side-slip correction: the car's side slip beyond the model's beta [rad]

Process model (bicycle at the centre of gravity, control period dt, speed v, yaw rate r and
side slip beta from the vehicle states of the cognitive map, each the mean of its values at the
two ends of the tick)::

    e_y'   = e_y + v dt (e_psi + beta + b) + v dt^2 / 2 (r - v kappa)
    e_psi' = e_psi + dt (r - v kappa)
    w'     = w,  kappa' = kappa,  b' = b  (random walks)

i.e. ``x' = F x + B u`` with u = [r, beta]; Q is diagonal per tick (documented in
:class:`LaneFilterSettings`). Curvature is in the state because on curves the heading would
otherwise carry a bias of v kappa / (dt gain); docs/lane-filter.md quotes the measured
difference. The side slip beta is the kinematic bicycle's, atan(l_r tan(delta) / L)
(``side_slip = "kinematic"``), or the steady-state side slip of the single-track model with
linear tyres, beta = l_r r / v - k_beta v r with the sideslip gradient k_beta = m l_f / (L C_r)
(``"tyre"``; Milliken & Milliken, *Race Car Vehicle Dynamics*, ch. 5). The lines measure the
car's heading, not the direction it moves in, so an unmodelled slip moves the offset estimate
away from the lines' for as long as it lasts: 0.01 rad at 25 m/s is 0.25 m/s. The state b
takes up what the model leaves out (tyres that are not the model's, transients), as the
disturbance observer of the MPCs does for the steering (``q_slip_rad = 0`` turns it off).

Measurements: every boundary line a camera reports (the paper's p_lt, p_lb or p_rt, p_rb) gives
its distance d (eq. 4, signed) and the heading V_a it implies (eq. 5), in the vehicle frame:

    d_k = (k - 1/2) w - e_y,   V_a = e_psi

for the boundary k lanes to the left of the ego lane's right boundary (the middle camera sees
k = 0, 1, the left camera k = 1, 2, the right camera k = -1, 0). The 2x2 noise R of a line is
the pixel noise pushed through eq. 2-5: R = J J^T sigma_px^2 with J the derivative of (d, V_a)
by the line's two pixel coordinates (numerical), so that far lines of the side cameras count for
less. Each line is gated on its own: its Mahalanobis distance nu^T S^-1 nu with S = H P H^T + R
must stay below the chi-square 1 % quantile for 2 degrees of freedom (9.21, Autoware's value);
accepted lines are fused in one update. A camera that delivers nothing contributes nothing: the
filter predicts and P grows by Q.

Lane crossings. Perception's "ego lane" switches when the car's centre crosses a boundary; the
filter keeps its own lane and associates each line with the boundary index shift (-1, 0, +1)
that best explains the lines, and re-anchors itself (e_y -/+ w, P transformed with it) when its
own e_y passes +-w/2, so the estimate of the car's position never jumps.

Health: unhealthy while the offset or heading standard deviation exceeds its limit, while more
than a share of recent lines is rejected, or when no line was accepted for longer than a stale
time. The filter starts again from the measurements when no line was accepted for the stale
time, or when a whole window of ticks rejected more than that share (an estimate locked out of
its measurements, as after a fault fed it wrong ones), but only once the measurements agree
with themselves: the state they give (as at the first tick) must stay within
``relock_offset_m`` and ``relock_heading_rad`` of the previous tick's, moved on by the motion
model, for ``relock_ticks`` ticks in a row. Until then the filter dead-reckons with the vehicle
states (P grows, the estimate is unhealthy): a camera delivering garbage cannot restart it onto
garbage, and a lane change in progress keeps a target that moves with the car.
A restart keeps the curvature estimate (the lines give none; the road bends on as it did,
and a curvature of 0 would hand a car in a curve a straight road).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from filterpy.kalman import KalmanFilter

from hybrid_drive.camera import CameraRig
from hybrid_drive.geometry import P_LB, P_LT, P_RB, P_RT, Percept, boundary_line

from .settings import CHI2_GATE_2DOF, LaneFilterSettings

#: Boundary index (k, see the module docstring) of each view's left and right line.
_LINE_BOUNDARY = {0: (2, 1), 1: (1, 0), 2: (0, -1)}



@dataclass(frozen=True)
class LaneEstimate:
    """The filter's output for one tick.

    Attributes
    ----------
    offset, heading, lane_width, curvature : float
        The state (see the module docstring) [m, rad, m, 1/m].
    covariance : numpy.ndarray
        5x5 covariance of the state.
    healthy : bool
    lane_shift : int
        +1 / -1 when the car crossed into the lane to its left / right this tick, else 0.
    perception_lane : int
        Perception's ego lane relative to the filter's lane after this tick (0 but for a tick
        at a crossing when the two switch lanes at different ticks).
    accepted, rejected, missing : int
        Lines fused, rejected by the gate (or non-finite), and not delivered this tick.
    nis : float
        Normalised innovation squared of the fused lines (NaN if none).
    nis_dof : int
        Its degrees of freedom (2 per fused line).
    views_consistent : tuple of bool
        Per camera (left, middle, right): it delivered at least one line this tick and the
        gate accepted every line it delivered. The same image gave the camera's obstacle
        reading, so :class:`hybrid_drive.tracking.ObstacleTracker` trusts a new obstacle only
        from a consistent view (a camera reporting implausible lanes reports implausible
        obstacles too).
    slip : float
        The side-slip correction b [rad].
    """

    offset: float
    heading: float
    lane_width: float
    curvature: float
    covariance: np.ndarray
    healthy: bool
    lane_shift: int
    perception_lane: int
    accepted: int
    rejected: int
    missing: int
    nis: float
    nis_dof: int
    views_consistent: tuple[bool, bool, bool] = (False, False, False)
    slip: float = 0.0


@dataclass
class _Line:
    view: int
    boundary: int
    z: np.ndarray
    R: np.ndarray


class LaneKalmanFilter:
    """The lane-state Kalman filter (see the module docstring).

    Parameters
    ----------
    rig : CameraRig
        Calibration of the cameras whose labels are fused.
    wheelbase_m, cg_to_rear_m : float
        The car's geometry, for the side-slip angle [m].
    settings : LaneFilterSettings, optional
    sideslip_gradient : float, optional
        k_beta of the ``tyre`` side-slip model [rad/(m/s^2)]
        (:attr:`~hybrid_drive.vehicle_params.VehicleParams.sideslip_gradient`); 0 makes it the
        kinematic side slip written with the yaw rate.
    """

    name = "kf"

    def __init__(self, rig: CameraRig, wheelbase_m: float, cg_to_rear_m: float,
                 settings: LaneFilterSettings | None = None,
                 sideslip_gradient: float = 0.0) -> None:
        if not (math.isfinite(wheelbase_m) and wheelbase_m > 0 and 0 < cg_to_rear_m
                < wheelbase_m):
            raise ValueError(f"estimator needs 0 < cg_to_rear_m < wheelbase_m, got "
                             f"{cg_to_rear_m!r} and {wheelbase_m!r}")
        if not (math.isfinite(sideslip_gradient) and 0 <= sideslip_gradient < 0.1):
            raise ValueError(f"estimator sideslip_gradient must be in [0, 0.1) rad/(m/s^2), "
                             f"got {sideslip_gradient!r}")
        self.rig = rig
        self.settings = settings or LaneFilterSettings()
        self.wheelbase_m, self.cg_to_rear_m = wheelbase_m, cg_to_rear_m
        self.sideslip_gradient = sideslip_gradient
        s = self.settings
        self._q = np.diag(np.square([s.q_offset_m, s.q_heading_rad, s.q_width_m,
                                     s.q_curvature_per_m if s.curvature else 0.0,
                                     s.q_slip_rad]))
        self.reset()

    @classmethod
    def of(cls, rig: CameraRig, vehicle, settings: LaneFilterSettings | None = None
           ) -> "LaneKalmanFilter":
        """The filter for ``vehicle`` (:class:`~hybrid_drive.vehicle_params.VehicleParams`):
        its geometry and sideslip gradient."""
        return cls(rig, vehicle.wheelbase_m, vehicle.cg_to_rear_m, settings,
                   vehicle.sideslip_gradient)

    # --- life cycle --------------------------------------------------------------------------
    def reset(self, seed: int | None = None) -> None:
        """Forget everything; the next tick with lines initialises the state."""
        self.kf = KalmanFilter(dim_x=5, dim_z=2)
        self.kf.Q = self._q.copy()       # process noise per tick
        self.kf.R = np.eye(2)            # overridden per line
        self._initialised = False
        self._last_input: tuple[float, float, float] | None = None
        self.restarts = 0
        self._kept = (0.0, 0.0)  # curvature and slip, carried through a restart
        self._since_accept_s = math.inf
        self._relock: tuple[np.ndarray, int] | None = None  # (last candidate state, ticks)
        self._window: deque[tuple[int, int]] = deque(maxlen=self.settings.window_ticks)

    # --- models ------------------------------------------------------------------------------
    def transition(self, speed: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """State transition F and input matrix B (u = [yaw rate, side slip]) for one tick."""
        v = speed
        F = np.array([[1.0, v * dt, 0.0, -0.5 * v * v * dt * dt, v * dt],
                      [0.0, 1.0, 0.0, -v * dt, 0.0],
                      [0.0, 0.0, 1.0, 0.0, 0.0],
                      [0.0, 0.0, 0.0, 1.0, 0.0],
                      [0.0, 0.0, 0.0, 0.0, 1.0]])
        if not self.settings.curvature:
            F[:, 3] = 0.0
            F[3, 3] = 1.0
        if self.settings.q_slip_rad == 0.0:
            F[0, 4] = 0.0
        B = np.array([[0.5 * v * dt * dt, v * dt], [dt, 0.0], [0.0, 0.0], [0.0, 0.0],
                      [0.0, 0.0]])
        return F, B

    def side_slip(self, speed: float, yaw_rate: float, steer: float) -> float:
        """The model's side slip beta at the centre of gravity [rad] (module docstring); the
        ``tyre`` model below 1 m/s, where r / v is noise, is the kinematic one."""
        if self.settings.side_slip == "tyre" and speed >= 1.0:
            return (self.cg_to_rear_m / speed - self.sideslip_gradient * speed) * yaw_rate
        return math.atan(self.cg_to_rear_m * math.tan(steer) / self.wheelbase_m)

    @staticmethod
    def line_H(boundary: int) -> np.ndarray:
        """Measurement matrix of one line: rows d_k = (k - 1/2) w - e_y and V_a = e_psi."""
        return np.array([[-1.0, 0.0, boundary - 0.5, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0, 0.0]])

    def line_measurement(self, view: int, top_x: float, bottom_x: float):
        """(z = [d, V_a], R) of one line: eq. 2-5 and its pixel noise pushed through them."""
        camera = self.rig.cameras[view]
        d, heading, points = boundary_line(camera, top_x, bottom_x)
        J = _line_jacobian(camera, heading, points) if camera.extrinsics.pitch_rad == 0.0 \
            else _numerical_line_jacobian(camera, top_x, bottom_x, d, heading)
        return np.array([d, heading]), J @ J.T * self.settings.pixel_sigma_px ** 2

    def measurement_model(self, percept: Percept) -> tuple[np.ndarray, np.ndarray]:
        """(H, R) of the finite lines of ``percept`` stacked as an update fuses them (before
        the gate): for a steady-state analysis of the filter against ``control.dlqe``."""
        lines, _, _, _ = self._lines(percept.x, percept.lane)
        H = np.vstack([self.line_H(line.boundary) for line in lines])
        R = np.zeros((2 * len(lines), 2 * len(lines)))
        for i, line in enumerate(lines):
            R[2 * i:2 * i + 2, 2 * i:2 * i + 2] = line.R
        return H, R

    # --- one tick ----------------------------------------------------------------------------
    def step(self, percept: Percept, speed: float, yaw_rate: float, steer: float,
             dt: float) -> LaneEstimate:
        """Predict with the vehicle states, then fuse the lines of ``percept``.

        Parameters
        ----------
        percept : Percept
            The raw perception output of the tick (no sample-and-hold): missing lines are NaN.
        speed, yaw_rate, steer : float
            Vehicle states of the cognitive map [m/s, rad/s, rad].
        dt : float
            Time since the previous tick [s].

        Raises
        ------
        ValueError
            For non-finite vehicle states or a time step <= 0, or a percept of the wrong shape.
        """
        for name, value in (("speed", speed), ("yaw_rate", yaw_rate), ("steer", steer),
                            ("dt", dt)):
            if not math.isfinite(value):
                raise ValueError(f"estimator input {name} is not finite: {value!r}")
        if dt <= 0:
            raise ValueError(f"estimator time step must be > 0, got {dt!r}")
        x = np.asarray(percept.x, dtype=float)
        if x.shape != (3, 5) or np.shape(percept.lane) != (3,):
            raise ValueError(f"percept must hold (3, 5) labels and 3 lane flags, got "
                             f"{x.shape} and {np.shape(percept.lane)}")
        lines, missing, invalid, bad_views = self._lines(x, np.asarray(percept.lane, dtype=bool))
        kf = self.kf
        if self._initialised and lines and (self._since_accept_s > self.settings.stale_s
                                            or self._rejecting()):
            if self._relocks(lines, speed, dt):
                self._initialised = False  # stale or locked out: start again from them
                self._kept = (float(kf.x[3]), float(kf.x[4]))
                self._window.clear()
                self.restarts += 1
        else:
            self._relock = None
        if not self._initialised and not lines:
            self._last_input = None
            return self._estimate(0, 0, 0, invalid, missing, math.nan, 0, (False,) * 3)
        beta = self.side_slip(speed, yaw_rate, steer)
        if self._initialised and self._last_input is not None:
            # trapezoidal rule: the mean of the vehicle states at both ends of the tick
            v0, r0, b0 = self._last_input
            F, B = self.transition(0.5 * (v0 + speed), dt)
            kf.predict(u=np.array([0.5 * (r0 + yaw_rate), 0.5 * (b0 + beta)]), B=B, F=F)
        self._last_input = (speed, yaw_rate, beta)
        if not self._initialised:
            self._initialise(self._initial_state(lines))
        shift = self._association(lines)
        accepted, rejected = [], invalid
        # per-line gate with the prior; H = [[-1, 0, c, 0], [0, 1, 0, 0]], written out
        (e_y, e_psi, w, _, _), P = kf.x.tolist(), kf.P
        p00, p01, p02, p11, p12, p22 = P[0, 0], P[0, 1], P[0, 2], P[1, 1], P[1, 2], P[2, 2]
        for line in lines:
            c = line.boundary + shift - 0.5
            nu = (line.z[0] - (c * w - e_y), line.z[1] - e_psi)
            r = line.R
            s00 = p00 - 2.0 * c * p02 + c * c * p22 + r[0, 0]
            s01 = -p01 + c * p12 + r[0, 1]
            s11 = p11 + r[1, 1]
            if _mahalanobis_2(nu, s00, s01, s11) <= self.settings.gate:
                accepted.append((self.line_H(line.boundary + shift), line))
            else:
                rejected += 1
                bad_views.add(line.view)
        nis, dof = math.nan, 0
        if accepted:
            H = np.vstack([h for h, _ in accepted])
            z = np.concatenate([line.z for _, line in accepted])
            R = _block_diagonal([line.R for _, line in accepted])
            nu = z - H @ kf.x
            S = H @ kf.P @ H.T + R
            nis, dof = float(nu @ np.linalg.solve(S, nu)), 2 * len(accepted)
            kf.update(z, R=R, H=H)
            self._since_accept_s = 0.0
        else:
            self._since_accept_s += dt
        self._window.append((len(accepted), rejected))
        moved = self._reanchor()
        seen = {line.view for line in lines}
        consistent = tuple(v in seen and v not in bad_views for v in range(3))
        return self._estimate(len(accepted), moved, shift - moved, rejected, missing, nis, dof,
                              consistent)

    def _lines(self, x: np.ndarray, lane: np.ndarray) -> tuple[list[_Line], int, int, set]:
        """(the finite lines, lines missing, lines malformed, views with a malformed line)."""
        lines, missing, invalid, bad_views = [], 0, 0, set()
        for view in range(3):
            if not lane[view]:
                continue
            for (top, bottom), k in zip(((P_LT, P_LB), (P_RT, P_RB)), _LINE_BOUNDARY[view]):
                a, b = x[view, top], x[view, bottom]
                if np.isnan(a) and np.isnan(b):
                    missing += 1
                    continue
                if not (math.isfinite(a) and math.isfinite(b)):
                    invalid += 1  # one end NaN or infinite: malformed, counted, not fused
                    bad_views.add(view)
                    continue
                z, R = self.line_measurement(view, a, b)
                if not (np.isfinite(z).all() and np.isfinite(R).all()):
                    invalid += 1
                    bad_views.add(view)
                    continue
                lines.append(_Line(view, k, z, R))
        return lines, missing, invalid, bad_views

    def _initial_state(self, lines: list[_Line]) -> np.ndarray:
        """The state the lines alone give: width from a pair of the middle camera, else
        assumed; offset and heading their medians; curvature and slip the estimates before a
        restart (the road bends on as before: lines give none, and 0 would steer a car in a
        curve straight), else 0."""
        s = self.settings
        by_k = {line.boundary: line.z for line in lines}
        width = by_k[1][0] - by_k[0][0] if 0 in by_k and 1 in by_k else s.initial_width_m
        if not 2.0 <= width <= 6.0:
            width = s.initial_width_m
        offsets = [(k - 0.5) * width - z[0] for k, z in by_k.items()]
        curvature, slip = self._kept
        return np.array([_median(offsets), _median([z[1] for z in by_k.values()]), width,
                         curvature if s.curvature else 0.0, slip if s.q_slip_rad else 0.0])

    def _relocks(self, lines: list[_Line], speed: float, dt: float) -> bool:
        """Whether the lines have agreed with themselves for ``relock_ticks`` ticks (the
        restart condition of the module docstring); counts this tick."""
        s = self.settings
        x = self._initial_state(lines)
        ticks = 1
        if self._relock is not None:
            last, n = self._relock
            moved = last[0] + speed * dt * last[1]  # e_y' = e_y + v dt e_psi
            if abs(x[0] - moved) <= s.relock_offset_m \
                    and abs(x[1] - last[1]) <= s.relock_heading_rad:
                ticks = n + 1
        self._relock = (x, ticks)
        if ticks < s.relock_ticks:
            return False
        self._relock = None
        return True

    def _initialise(self, x: np.ndarray) -> None:
        """Start from the state ``x`` with the initial uncertainty."""
        s, kf = self.settings, self.kf
        kf.x = x
        kf.P = np.diag([0.5 ** 2, 0.05 ** 2, 0.3 ** 2, (1e-3 if s.curvature else 1e-12) ** 2,
                        (s.initial_slip_std_rad if s.q_slip_rad else 1e-12) ** 2])
        self._initialised = True

    def _association(self, lines: list[_Line]) -> int:
        """Boundary-index shift (-1, 0, +1) from perception's lanes to the filter's lane."""
        if not lines:
            return 0
        e_y, w = self.kf.x[0], self.kf.x[2]
        best, cost = 0, math.inf
        for shift in (0, -1, 1):
            c = _median([abs((line.boundary + shift - 0.5) * w - line.z[0] - e_y)
                         for line in lines])
            if c < cost - 1e-9:
                best, cost = shift, c
        return best

    def _reanchor(self) -> int:
        """Move the filter's lane with the car when its centre has crossed a boundary."""
        kf = self.kf
        e_y, w = kf.x[0], kf.x[2]
        if abs(e_y) <= 0.5 * w:
            return 0
        shift = 1 if e_y > 0 else -1
        T = np.eye(5)
        T[0, 2] = -shift  # e_y' = e_y - shift * w
        kf.x = T @ kf.x
        kf.P = T @ kf.P @ T.T
        return shift

    def _rejecting(self) -> bool:
        """A whole window of ticks with more lines rejected than the health limit allows: the
        estimate is locked out of its measurements (after a fault fed it wrong ones)."""
        window = self._window
        if len(window) < window.maxlen:
            return False
        done, bad = sum(a for a, _ in window), sum(r for _, r in window)
        return done + bad > 0 and bad / (done + bad) > self.settings.max_rejected_fraction

    def _estimate(self, accepted: int, shift: int, perception_lane: int, rejected: int,
                  missing: int, nis: float, dof: int,
                  consistent: tuple[bool, bool, bool]) -> LaneEstimate:
        s, kf = self.settings, self.kf
        P = kf.P.copy()
        done = sum(a for a, _ in self._window)
        bad = sum(r for _, r in self._window)
        healthy = (self._initialised
                   and math.sqrt(P[0, 0]) <= s.max_offset_std_m
                   and math.sqrt(P[1, 1]) <= s.max_heading_std_rad
                   and (done + bad == 0 or bad / (done + bad) <= s.max_rejected_fraction)
                   and self._since_accept_s <= s.stale_s)
        x = kf.x if self._initialised else np.array([math.nan, math.nan, s.initial_width_m,
                                                     0.0, 0.0])
        return LaneEstimate(float(x[0]), float(x[1]), float(x[2]), float(x[3]), P, healthy,
                            shift, perception_lane, accepted, rejected, missing, nis, dof,
                            consistent, float(x[4]))


def _mahalanobis_2(nu: tuple[float, float], s00: float, s01: float, s11: float) -> float:
    """nu^T S^-1 nu for a 2-vector and the symmetric 2x2 S (inf if S is not positive)."""
    det = s00 * s11 - s01 * s01
    if not (det > 0 and s00 > 0):
        return math.inf
    x, y = nu
    return (s11 * x * x - 2.0 * s01 * x * y + s00 * y * y) / det


def _line_jacobian(camera, heading: float, points: tuple) -> np.ndarray:
    """d(D, V_a) / d(x_top, x_bottom) of :func:`boundary_line` for a camera with pitch 0.

    With the rows fixed, eq. 2 gives X_m = (x_top - c_x) a_t and X_b = (x_bottom - c_x) a_b
    with a = H / (y - c_y) and Z constant; eq. 4-5 are then differentiated by hand (a test
    compares this with finite differences).
    """
    k, e = camera.intrinsics, camera.extrinsics
    a_t = e.height_m / (0.0 - k.cy)
    a_b = e.height_m / (k.height - 1.0 - k.cy)
    xm, zm, xb, zb = points
    if zb < zm:  # line_distance_angle orders the points along +Z
        xm, zm, xb, zb, a_t, a_b = xb, zb, xm, zm, a_b, a_t
        swap = True
    else:
        swap = False
    dx, dz = xb - xm, zb - zm
    l2 = dx * dx + dz * dz
    length = math.sqrt(l2)
    d_cam = (xb * zm - xm * zb) / length
    dh_dxb, dh_dxm = dz / l2, -dz / l2
    dd_dxb = zm / length - d_cam * dx / l2
    dd_dxm = -zb / length + d_cam * dx / l2
    lever = e.x_m * math.cos(heading) - e.y_m * math.sin(heading)
    J = np.array([[(dd_dxm + lever * dh_dxm) * a_t, (dd_dxb + lever * dh_dxb) * a_b],
                  [dh_dxm * a_t, dh_dxb * a_b]])
    return J[:, ::-1] if swap else J


def _numerical_line_jacobian(camera, top_x: float, bottom_x: float, d: float,
                             heading: float) -> np.ndarray:
    step = 0.5  # px; the map is smooth on this scale
    J = np.empty((2, 2))
    for j, (a, b) in enumerate(((top_x + step, bottom_x), (top_x, bottom_x + step))):
        d2, h2, _ = boundary_line(camera, a, b)
        J[:, j] = ((d2 - d) / step, (h2 - heading) / step)
    return J


def _block_diagonal(blocks: list[np.ndarray]) -> np.ndarray:
    """Block-diagonal matrix of 2x2 blocks (scipy.linalg.block_diag costs 0.2 ms here)."""
    n = 2 * len(blocks)
    out = np.zeros((n, n))
    for i, block in enumerate(blocks):
        out[2 * i:2 * i + 2, 2 * i:2 * i + 2] = block
    return out


def _median(values: list[float]) -> float:
    ordered = sorted(values)
    mid = len(ordered) // 2
    return float(ordered[mid] if len(ordered) % 2 else 0.5 * (ordered[mid - 1] + ordered[mid]))


__all__ = ["CHI2_GATE_2DOF", "LaneEstimate", "LaneFilterSettings", "LaneKalmanFilter"]
