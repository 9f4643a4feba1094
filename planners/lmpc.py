"""Linear MPC: the NMPC's problem linearised about the lane, a sparse QP solved with OSQP.

Decision vector z = [x_1 .. x_N, u_0 .. u_N-1] (x = [e_y, e_psi, delta], the zero-order-hold
model of :class:`~hybrid_drive.planners.lateral.LateralModel` at the current speed);
x_0 is the state predicted at the end of the actuation delay. Equalities
x_k+1 = Ad x_k + Bd u_k + Ed kappa; bounds |u| <= delta_max, |delta - u_ref| <= delta_lat(v),
|u_k - u_k-1| <= rate h (rate dt for the first, a control period after the last command
sent); cost as the NMPC's (speed-scheduled lateral weight, feed-forward
references, rate penalty). The QP is set up once; each tick only the numbers change
(``OSQP.update`` of q, l, u every tick, and of the values of P and A in their fixed sparsity
pattern when the speed has changed) and the solver is warm-started from its last primal and
dual solution.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
import osqp
from scipy import sparse

from hybrid_drive.types import ControlObservation, SteeringCommand

from .lateral import (InFlight, LateralModel, clip_command, lateral_steer_bound,
                      require_settings, speed_weight, tracking_state)


#: The QP's matrices (model and speed-scheduled weights) are updated when the speed has moved
#: by more than this since they were last set [m/s]; q, l and u are updated every tick.
_RELINEARISE_MPS = 0.01


@dataclass(frozen=True)
class LMPCSettings:
    """Settings of :class:`LinearMPC` (the same meaning as :class:`~.nmpc.NMPCSettings`)."""

    horizon_steps: int = 20
    step_s: float = 0.1
    weight_offset: float = 1.0
    weight_heading: float = 2.0
    weight_steer: float = 1.0
    weight_rate: float = 0.3
    reference_speed_mps: float = 11.0
    max_lateral_accel_mps2: float = 2.5

    def __post_init__(self) -> None:
        if not (isinstance(self.horizon_steps, int) and 2 <= self.horizon_steps <= 200):
            raise ValueError(f"LMPCSettings horizon_steps must be an integer in [2, 200], "
                             f"got {self.horizon_steps!r}")
        require_settings(self, ("step_s", "reference_speed_mps", "max_lateral_accel_mps2",
                                "weight_offset"),
                         ("weight_heading", "weight_steer", "weight_rate"))


class LinearMPC:
    """The OSQP linear MPC steering controller (``lmpc``).

    Parameters
    ----------
    vehicle : VehicleParams
    control_dt_s : float
    settings : LMPCSettings, optional
    """

    name = "lmpc"

    def __init__(self, vehicle, control_dt_s: float, settings: LMPCSettings | None = None):
        self.settings = settings or LMPCSettings()
        self.vehicle = vehicle
        self.model = LateralModel.of(vehicle)
        self.in_flight = InFlight(vehicle.actuation_delay_s, control_dt_s)
        N = self.settings.horizon_steps
        self._n = 4 * N
        self._structure()
        p_data, q, a_data, lo, hi = self._values(np.zeros(3), 11.0, 0.0, 0.0)
        P = sparse.csc_matrix((p_data, *self._p_csc), shape=(4 * N, 4 * N))
        A = sparse.csc_matrix((a_data, *self._a_csc), shape=(6 * N, 4 * N))
        self.qp = osqp.OSQP()
        self.qp.setup(P, q, A, lo, hi, verbose=False, warm_starting=True, polishing=False,
                      eps_abs=1e-5, eps_rel=1e-5, max_iter=4000)
        self._matrix_speed = 11.0
        self.reset()

    def reset(self, seed: int | None = None) -> None:
        """Forget the plan and the commands in flight."""
        self._last_u: float | None = None
        self._plan_u: np.ndarray | None = None

    def _structure(self) -> None:
        """The fixed sparsity of P (upper triangle) and A: COO entries in a fixed order and
        the permutation to CSC order, so that each tick only computes numbers."""
        N = self.settings.horizon_steps
        nx = 3 * N
        k = np.arange(N)
        # A: dynamics (-I; Ad on x_k for k >= 1; Bd on u_k), delta box, u box, rate
        self._ad = [(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)]  # Ad is upper triangular
        rows = [3 * k + i for i in range(3)]
        cols = [3 * k + i for i in range(3)]
        rows += [3 * k[1:] + r for r, _ in self._ad]
        cols += [3 * (k[1:] - 1) + c for _, c in self._ad]
        rows += [3 * k + i for i in range(3)]
        cols += [nx + k] * 3
        rows += [nx + k, 4 * N + k, 5 * N + k, 5 * N + k[1:]]
        cols += [3 * k + 2, nx + k, nx + k, nx + k[1:] - 1]
        self._a_perm, self._a_csc = _csc_pattern(np.concatenate(rows), np.concatenate(cols),
                                                 (6 * N, 4 * N))
        self._p_perm, self._p_csc = _csc_pattern(
            np.concatenate([np.arange(nx), nx + k, nx + k[:-1]]),
            np.concatenate([np.arange(nx), nx + k, nx + k[:-1] + 1]), (4 * N, 4 * N))

    def _values(self, x0: np.ndarray, speed: float, curvature: float, last_u: float):
        """(P data, q, A data, l, u) of the QP in the fixed pattern's CSC order."""
        s, vp = self.settings, self.vehicle
        N, h = s.horizon_steps, s.step_s
        Ad, Bd, Ed = self.model.discrete(speed, h)
        u_ref, psi_ref = self.model.feedforward(curvature)
        w_y = speed_weight(s.weight_offset, speed, s.reference_speed_mps)
        nx = 3 * N
        rate = s.weight_rate / h ** 2
        # OSQP minimises 1/2 z'Pz + q'z: P holds the weights, q the references (both halved)
        u_diag = np.full(N, s.weight_steer + 2 * rate)
        u_diag[-1] = s.weight_steer + rate
        p_vals = np.concatenate([np.tile([w_y, s.weight_heading, 1e-9], N), u_diag,
                                 np.full(N - 1, -rate)])
        q = np.concatenate([np.tile([0.0, -s.weight_heading * psi_ref, 0.0], N),
                            np.full(N, -s.weight_steer * u_ref)])
        q[nx] -= rate * last_u
        a_vals = np.concatenate([np.full(nx, -1.0)]
                                + [np.full(N - 1, Ad[r, c]) for r, c in self._ad]
                                + [np.full(N, Bd[i]) for i in range(3)]
                                + [np.ones(N), np.ones(N), np.ones(N), -np.ones(N - 1)])
        beq = np.tile(-Ed * curvature, N)
        beq[:3] -= Ad @ x0
        lat = lateral_steer_bound(s.max_lateral_accel_mps2, speed, vp.wheelbase_m)
        u_lo, u_hi = max(-vp.max_steer_rad, u_ref - lat), min(vp.max_steer_rad, u_ref + lat)
        du = vp.max_steer_rate_radps * h
        lo = np.concatenate([beq, np.full(N, -vp.max_steer_rad), np.full(N, u_lo),
                             np.full(N, -du)])
        hi = np.concatenate([beq, np.full(N, vp.max_steer_rad), np.full(N, u_hi),
                             np.full(N, du)])
        first = vp.max_steer_rate_radps * self.in_flight.dt  # a control period after last_u
        lo[5 * N], hi[5 * N] = last_u - first, last_u + first
        return p_vals[self._p_perm], q, a_vals[self._a_perm], lo, hi

    def solve(self, x0: np.ndarray, speed: float, curvature: float,
              last_u: float) -> tuple[np.ndarray, np.ndarray, bool, float]:
        """One QP from ``x0``: (commands (N,), states (N+1, 3), ok, seconds)."""
        N = self.settings.horizon_steps
        p_data, q, a_data, lo, hi = self._values(x0, speed, curvature, last_u)
        t0 = time.perf_counter()
        if abs(speed - self._matrix_speed) > _RELINEARISE_MPS:
            # new speed: new model and weights (refactorises OSQP's KKT system)
            self.qp.update(q=q, l=lo, u=hi, Px=p_data, Ax=a_data)
            self._matrix_speed = speed
        else:
            self.qp.update(q=q, l=lo, u=hi)
        res = self.qp.solve(raise_error=False)
        seconds = time.perf_counter() - t0
        ok = res.info.status_val in (1, 2) and res.x is not None and np.isfinite(res.x).all()
        z = res.x if ok else np.full(self._n, np.nan)
        states = np.vstack([x0, z[:3 * N].reshape(N, 3)])
        return z[3 * N:], states, ok, seconds

    def step(self, obs: ControlObservation) -> SteeringCommand:
        """Delay-compensated linear-MPC command for this tick."""
        x, speed, curvature = tracking_state(obs)
        if self._last_u is None:
            self.in_flight.reset(obs.steer)
            self._last_u = obs.steer
        if not np.isfinite(x).all() or not math.isfinite(curvature):
            return self._send(self._hold(obs), 1, 0.0, None, "no_target")
        x0 = self.in_flight.predict(self.model, x, speed, curvature)
        u, states, ok, seconds = self.solve(x0, speed, curvature, self._last_u)
        if not ok:
            return self._send(self._hold(obs), 1, seconds, None, "solver_failed")
        self._plan_u = u
        return self._send(float(u[0]), 0, seconds, states, None)

    def _hold(self, obs: ControlObservation) -> float:
        if self._plan_u is not None and len(self._plan_u) > 1:
            self._plan_u = self._plan_u[1:]
            return float(self._plan_u[0])
        if math.isfinite(obs.lane.curvature):
            return self.model.feedforward(obs.lane.curvature)[0]
        return obs.steer

    def _send(self, u: float, status: int, seconds: float, states, reason) -> SteeringCommand:
        u = clip_command(u, self._last_u, self.vehicle, self.in_flight.dt)
        self.in_flight.sent(u)
        self._last_u = u
        diag = {"solve_time_s": seconds, "status": status}
        if states is not None:
            diag["predicted_offset_m"] = states[:, 0].tolist()
            diag["predicted_offset_end_m"] = float(states[-1, 0])
        if reason:
            diag["fallback_reason"] = reason
        return SteeringCommand(u, self.name, diag)


def _csc_pattern(rows: np.ndarray, cols: np.ndarray, shape) -> tuple[np.ndarray, tuple]:
    """Permutation from COO order to CSC order, and the CSC (indices, indptr)."""
    marker = sparse.coo_matrix((np.arange(1, rows.size + 1, dtype=float), (rows, cols)),
                               shape=shape).tocsc()
    return marker.data.astype(int) - 1, (marker.indices, marker.indptr)
