"""Linear MPC: the NMPC's problem linearised about the lane, a sparse QP solved with OSQP.

Decision vector z = [x_1 .. x_N, u_0 .. u_N-1] (x = [e_y, e_psi, delta], the zero-order-hold
model of :class:`~hybrid_drive.planners.lateral.LateralModel` at the current speed);
x_0 is the state predicted at the end of the actuation delay. Equalities
x_k+1 = Ad x_k + Bd u_k + Ed kappa + (the disturbance estimate of offset-free MPC,
:mod:`~hybrid_drive.planners.disturbance`, over a step); bounds |u| <= delta_max,
|u - u_ref| <= delta_lat(v),
|u_k - u_k-1| <= rate h (rate dt for the first, a control period after the last command
sent), |e_psi,k - e_psi_ref| <= max_heading_rad (the comfort limits widened where they
cannot be met, :func:`~hybrid_drive.planners.lateral.comfort_limits`); cost as the
NMPC's (speed-scheduled lateral weight, feed-forward references, rate penalty). The QP is
set up once; each tick only the numbers change
(``OSQP.update`` of q, l, u every tick, and of the values of P and A in their fixed sparsity
pattern when the speed has changed) and the solver is warm-started from its last primal and
dual solution.
"""

from __future__ import annotations

import time

import numpy as np
import osqp
from scipy import sparse

from .lateral import MIN_MODEL_SPEED_MPS, RecedingHorizon, comfort_limits, speed_weight
from .settings import LMPCSettings


#: The QP's matrices (model and speed-scheduled weights) are updated when the speed has moved
#: by more than this since they were last set [m/s]; q, l and u are updated every tick.
_RELINEARISE_MPS = 0.01


class LinearMPC(RecedingHorizon):
    """The OSQP linear MPC steering controller (``lmpc``).

    Parameters
    ----------
    vehicle : VehicleParams
    control_dt_s : float
    settings : LMPCSettings, optional
    """

    name = "lmpc"

    def __init__(self, vehicle, control_dt_s: float, settings: LMPCSettings | None = None):
        super().__init__(vehicle, control_dt_s, settings or LMPCSettings())
        N = self.settings.horizon_steps
        self._n = 4 * N
        self._structure()
        p_data, q, a_data, lo, hi = self._values(np.zeros(3), 11.0, 0.0, 0.0, np.zeros(2))
        P = sparse.csc_matrix((p_data, *self._p_csc), shape=(4 * N, 4 * N))
        A = sparse.csc_matrix((a_data, *self._a_csc), shape=(7 * N, 4 * N))
        self.qp = osqp.OSQP()
        self.qp.setup(P, q, A, lo, hi, verbose=False, warm_starting=True, polishing=False,
                      eps_abs=1e-4, eps_rel=1e-4, max_iter=10000)
        self._matrix_speed = 11.0
        self.reset()

    def _structure(self) -> None:
        """The fixed sparsity of P (upper triangle) and A: COO entries in a fixed order and
        the permutation to CSC order, so that each tick only computes numbers."""
        N = self.settings.horizon_steps
        nx = 3 * N
        k = np.arange(N)
        # A: dynamics (-I; Ad on x_k for k >= 1; Bd on u_k), delta box, u box, rate, heading
        self._ad = [(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)]  # Ad is upper triangular
        rows = [3 * k + i for i in range(3)]
        cols = [3 * k + i for i in range(3)]
        rows += [3 * k[1:] + r for r, _ in self._ad]
        cols += [3 * (k[1:] - 1) + c for _, c in self._ad]
        rows += [3 * k + i for i in range(3)]
        cols += [nx + k] * 3
        rows += [nx + k, 4 * N + k, 5 * N + k, 5 * N + k[1:], 6 * N + k]
        cols += [3 * k + 2, nx + k, nx + k, nx + k[1:] - 1, 3 * k + 1]
        self._a_perm, self._a_csc = _csc_pattern(np.concatenate(rows), np.concatenate(cols),
                                                 (7 * N, 4 * N))
        self._p_perm, self._p_csc = _csc_pattern(
            np.concatenate([np.arange(nx), nx + k, nx + k[:-1]]),
            np.concatenate([np.arange(nx), nx + k, nx + k[:-1] + 1]), (4 * N, 4 * N))

    def _values(self, x0: np.ndarray, speed: float, curvature: float, last_u: float,
                disturbance: np.ndarray):
        """(P data, q, A data, l, u) of the QP in the fixed pattern's CSC order."""
        s, vp = self.settings, self.vehicle
        N, h = s.horizon_steps, s.step_s
        Ad, Bd, Ed = self.model.discrete(speed, h)
        u_ref, psi_ref = self.model.feedforward(curvature, speed, disturbance)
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
                                + [np.ones(N), np.ones(N), np.ones(N), -np.ones(N - 1),
                                   np.ones(N)])
        # the disturbance over a step: d_psi acts as a curvature of -d_psi / v (E = [0, -v, 0]),
        # d_y as [h, 0, 0] (nothing in A feeds back into e_y)
        drift, yaw = disturbance
        forcing = Ed * (curvature - yaw / max(speed, MIN_MODEL_SPEED_MPS))
        forcing[0] += h * drift
        beq = np.tile(-forcing, N)
        beq[:3] -= Ad @ x0
        u_lo, u_hi, head = comfort_limits(self.model, s, vp, x0, speed, u_ref, psi_ref, last_u,
                                          self.in_flight.dt)
        du = vp.max_steer_rate_radps * h
        lo = np.concatenate([beq, np.full(N, -vp.max_steer_rad), np.full(N, u_lo),
                             np.full(N, -du), np.full(N, psi_ref - head)])
        hi = np.concatenate([beq, np.full(N, vp.max_steer_rad), np.full(N, u_hi),
                             np.full(N, du), np.full(N, psi_ref + head)])
        first = vp.max_steer_rate_radps * self.in_flight.dt  # a control period after last_u
        lo[5 * N], hi[5 * N] = last_u - first, last_u + first
        return p_vals[self._p_perm], q, a_vals[self._a_perm], lo, hi

    def solve(self, x0: np.ndarray, speed: float, curvature: float, last_u: float,
              disturbance: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, bool, float]:
        """One QP from ``x0``: (commands (N,), states (N+1, 3), ok, seconds), with the
        constant ``disturbance`` [d_y, d_psi] in the model and the feed-forward."""
        N = self.settings.horizon_steps
        d = np.zeros(2) if disturbance is None else np.asarray(disturbance, dtype=float)
        p_data, q, a_data, lo, hi = self._values(x0, speed, curvature, last_u, d)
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


def _csc_pattern(rows: np.ndarray, cols: np.ndarray, shape) -> tuple[np.ndarray, tuple]:
    """Permutation from COO order to CSC order, and the CSC (indices, indptr)."""
    marker = sparse.coo_matrix((np.arange(1, rows.size + 1, dtype=float), (rows, cols)),
                               shape=shape).tocsc()
    return marker.data.astype(int) - 1, (marker.indices, marker.indptr)
