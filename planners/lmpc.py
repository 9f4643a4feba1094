"""Linear MPC: the NMPC's problem linearised about the lane, a sparse QP solved with OSQP.

Decision vector z = [x_1 .. x_N, u_0 .. u_N-1] (x = [e_y, e_psi, delta], the zero-order-hold
model of :class:`~hybrid_drive.planners.lateral.LateralModel` at the current speed; with
``model = "dynamic"`` x = [e_y, e_psi, delta, v_y, r], the single-track model of
:class:`~hybrid_drive.planners.single_track.SingleTrackModel` linearised about the lane);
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
from .single_track import prediction_model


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
    prediction_model = staticmethod(prediction_model)

    def __init__(self, vehicle, control_dt_s: float, settings: LMPCSettings | None = None):
        super().__init__(vehicle, control_dt_s, settings or LMPCSettings())
        N, n = self.settings.horizon_steps, self.model.n_states
        self._n = (n + 1) * N
        self._structure()
        p_data, q, a_data, lo, hi = self._values(np.zeros(n), 11.0, 0.0, 0.0, np.zeros(2))
        P = sparse.csc_matrix((p_data, *self._p_csc), shape=(self._n, self._n))
        A = sparse.csc_matrix((a_data, *self._a_csc), shape=((n + 4) * N, self._n))
        self.qp = osqp.OSQP()
        self.qp.setup(P, q, A, lo, hi, verbose=False, warm_starting=True, polishing=False,
                      eps_abs=1e-4, eps_rel=1e-4, max_iter=10000)
        self._matrix_speed = 11.0
        self.reset()

    def _structure(self) -> None:
        """The fixed sparsity of P (upper triangle) and A: COO entries in a fixed order and
        the permutation to CSC order, so that each tick only computes numbers."""
        N, n = self.settings.horizon_steps, self.model.n_states
        nx = n * N
        k = np.arange(N)
        # Ad's entries that are not zero at any speed (the kinematic model's is upper
        # triangular); the pattern of two speeds far apart
        pattern = sum(np.abs(self.model.discrete(v, self.settings.step_s)[0]) > 0
                      for v in (3.0, 30.0))
        self._ad = list(zip(*np.nonzero(pattern)))
        # A: dynamics (-I; Ad on x_k for k >= 1; Bd on u_k), delta box, u box, rate, heading
        rows = [n * k + i for i in range(n)]
        cols = [n * k + i for i in range(n)]
        rows += [n * k[1:] + r for r, _ in self._ad]
        cols += [n * (k[1:] - 1) + c for _, c in self._ad]
        rows += [n * k + i for i in range(n)]
        cols += [nx + k] * n
        rows += [nx + k, nx + N + k, nx + 2 * N + k, nx + 2 * N + k[1:], nx + 3 * N + k]
        cols += [n * k + 2, nx + k, nx + k, nx + k[1:] - 1, n * k + 1]
        self._a_perm, self._a_csc = _csc_pattern(np.concatenate(rows), np.concatenate(cols),
                                                 ((n + 4) * N, self._n))
        self._p_perm, self._p_csc = _csc_pattern(
            np.concatenate([np.arange(nx), nx + k, nx + k[:-1]]),
            np.concatenate([np.arange(nx), nx + k, nx + k[:-1] + 1]), (self._n, self._n))

    def _values(self, x0: np.ndarray, speed: float, curvature: float, last_u: float,
                disturbance: np.ndarray):
        """(P data, q, A data, l, u) of the QP in the fixed pattern's CSC order."""
        s, vp = self.settings, self.vehicle
        N, h, n = s.horizon_steps, s.step_s, self.model.n_states
        Ad, Bd, Ed = self.model.discrete(speed, h)
        u_ref, psi_ref = self.model.feedforward(curvature, speed, disturbance)
        w_y = speed_weight(s.weight_offset, speed, s.reference_speed_mps)
        nx = n * N
        rate = s.weight_rate / h ** 2
        # OSQP minimises 1/2 z'Pz + q'z: P holds the weights, q the references (both halved)
        u_diag = np.full(N, s.weight_steer + 2 * rate)
        u_diag[-1] = s.weight_steer + rate
        stage = np.full(n, 1e-9)
        stage[:2] = w_y, s.weight_heading
        reference = np.zeros(n)
        reference[1] = -s.weight_heading * psi_ref
        p_vals = np.concatenate([np.tile(stage, N), u_diag, np.full(N - 1, -rate)])
        q = np.concatenate([np.tile(reference, N), np.full(N, -s.weight_steer * u_ref)])
        q[nx] -= rate * last_u
        a_vals = np.concatenate([np.full(nx, -1.0)]
                                + [np.full(N - 1, Ad[r, c]) for r, c in self._ad]
                                + [np.full(N, Bd[i]) for i in range(n)]
                                + [np.ones(N), np.ones(N), np.ones(N), -np.ones(N - 1),
                                   np.ones(N)])
        # the disturbance over a step: d_psi acts as a curvature of -d_psi / v (E = [0, -v, ...]),
        # d_y as [h, 0, ...] (nothing in A feeds back into e_y)
        drift, yaw = disturbance
        forcing = Ed * (curvature - yaw / max(speed, MIN_MODEL_SPEED_MPS))
        forcing[0] += h * drift
        beq = np.tile(-forcing, N)
        beq[:n] -= Ad @ x0
        u_lo, u_hi, head = comfort_limits(self.model, s, vp, x0, speed, u_ref, psi_ref, last_u,
                                          self.in_flight.dt, self.leaving_lane)
        du = vp.max_steer_rate_radps * h
        lo = np.concatenate([beq, np.full(N, -vp.max_steer_rad), np.full(N, u_lo),
                             np.full(N, -du), np.full(N, psi_ref - head)])
        hi = np.concatenate([beq, np.full(N, vp.max_steer_rad), np.full(N, u_hi),
                             np.full(N, du), np.full(N, psi_ref + head)])
        first = vp.max_steer_rate_radps * self.in_flight.dt  # a control period after last_u
        lo[nx + 2 * N], hi[nx + 2 * N] = last_u - first, last_u + first
        return p_vals[self._p_perm], q, a_vals[self._a_perm], lo, hi

    def solve(self, x0: np.ndarray, speed: float, curvature: float, last_u: float,
              disturbance: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, bool, float]:
        """One QP from ``x0``: (commands (N,), states (N+1, n), ok, seconds), with the
        constant ``disturbance`` [d_y, d_psi] in the model and the feed-forward."""
        N, n = self.settings.horizon_steps, self.model.n_states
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
        states = np.vstack([x0, z[:n * N].reshape(N, n)])
        return z[n * N:], states, ok, seconds


def _csc_pattern(rows: np.ndarray, cols: np.ndarray, shape) -> tuple[np.ndarray, tuple]:
    """Permutation from COO order to CSC order, and the CSC (indices, indptr)."""
    marker = sparse.coo_matrix((np.arange(1, rows.size + 1, dtype=float), (rows, cols)),
                               shape=shape).tocsc()
    return marker.data.astype(int) - 1, (marker.indices, marker.indptr)
