"""Nonlinear MPC (CasADi) on the kinematic bicycle in path coordinates, tracking D_o.

Problem, over N steps of h seconds from the state predicted at the end of the actuation delay
(multiple shooting, one RK4 step per interval; model of :mod:`hybrid_drive.planners.lateral`)::

    min  sum_k  w_y(v) e_y,k^2 + w_psi (e_psi,k - e_psi_ref)^2 + w_u (u_k - u_ref)^2
                + w_du ((u_k - u_k-1) / h)^2
    s.t. x_k+1 = RK4(x_k, u_k),  |u_k| <= delta_max,  |u_k - u_ref| <= delta_lat(v),
         |e_psi,k - e_psi_ref| <= psi_max,
         |u_k - u_k-1| <= rate_max h   (u_-1 = the last command sent, a control period
                                        earlier: rate_max dt for k = 0)

with (u_ref, e_psi_ref) the curvature feed-forward (steady state of the model, with the
disturbance estimate of offset-free MPC: x' = f(x, u) + [d_y, d_psi, 0], see
:mod:`hybrid_drive.planners.disturbance`),
w_y(v) = w_y (v_ref / v)^2 the speed-scheduled lateral weight, and delta_lat(v) the steering
beyond which the lateral acceleration would exceed ``max_lateral_accel_mps2``. The comfort
limits (delta_lat, psi_max = ``max_heading_rad``) are widened where the car's present state
could not meet them (:func:`~hybrid_drive.planners.lateral.comfort_limits`), so they never make
the problem infeasible.

Solvers: ``sqp`` (default, fast) is CasADi's ``sqpmethod`` with the ``qrqp`` QP solver and a
Gauss-Newton Hessian (the cost's, constant) for ``max_sqp_iter`` iterations a tick (1: the
real-time iteration), warm-started from the shifted last solution and multipliers. The first
solve starts cold from a rollout of the feed-forward, which meets the dynamics, with up to
:data:`COLD_ITERATIONS` times the iterations; a warm solve that fails is repeated so at once.
``ipopt`` is the reference (solved to convergence, also warm-started). A failed or non-finite
solve falls back to the next command of the last good plan (or the feed-forward) and says so in
the diagnostics (``status`` 0 = ok, 1 = fallback).
"""

from __future__ import annotations

import time

import casadi as ca
import numpy as np

from .lateral import RecedingHorizon, comfort_limits, speed_weight
from .settings import NMPCSettings

#: Most solver calls of a cold start (each of ``max_sqp_iter`` SQP iterations).
COLD_ITERATIONS = 4
#: Most active-set iterations of one QP (qrqp's default 1000): in a lane change with the
#: heading bound and the band active, the 3 s horizon's QPs took up to 18 ms at the default;
#: stopped early, the real-time iteration's plan still meets the constraints (the solve is
#: judged on them) and the next tick goes on from it. 30 was too few at walking pace, where a
#: lane change around a stopped car is a long way off the reference: its solves failed one
#: in three and the arbiter stopped the car for good (tests/test_regressions.py); 100 clears
#: it at a p99 of about 2.5 ms on paper-a (``hybrid-drive bench``).
QP_MAX_ITER = 100
#: The problem's parameters: x0 (3), speed, curvature, last command, lateral weight, u_ref,
#: psi_ref, disturbance (2).
_N_PARAMETERS = 11


class NonlinearMPC(RecedingHorizon):
    """The NMPC steering controller (``nmpc``).

    Parameters
    ----------
    vehicle : VehicleParams
    control_dt_s : float
        Control period [s] (for the delay compensation).
    settings : NMPCSettings, optional
    """

    name = "nmpc"

    def __init__(self, vehicle, control_dt_s: float, settings: NMPCSettings | None = None):
        super().__init__(vehicle, control_dt_s, settings or NMPCSettings())
        s = self.settings
        self._solver, self._ng = self._build()
        self._nx = 3 * (s.horizon_steps + 1) + s.horizon_steps
        self._constraint_bounds()
        self._step = self._packed()
        self.reset()

    def _packed(self) -> ca.Function:
        """The solver as one Function of one vector [w0, p, lbx, ubx, lam_x0, lam_g0] giving
        [w, g, lam_x, lam_g]: one conversion per call instead of eight (half the time of a
        real-time iteration here is the Python-side argument handling)."""
        nx, ng = self._nx, self._ng
        npar = _N_PARAMETERS
        z = ca.MX.sym("z", 4 * nx + npar + ng)
        parts = ca.vertsplit(z, [0, nx, nx + npar, 2 * nx + npar, 3 * nx + npar,
                                 4 * nx + npar, 4 * nx + npar + ng])
        r = self._solver(x0=parts[0], p=parts[1], lbx=parts[2], ubx=parts[3], lbg=self._lbg,
                         ubg=self._ubg, lam_x0=parts[4], lam_g0=parts[5])
        return ca.Function("nmpc_step", [z], [ca.vertcat(r["x"], r["g"], r["lam_x"],
                                                        r["lam_g"])])

    # --- problem -----------------------------------------------------------------------------
    def _build(self):
        s, m = self.settings, self.model
        N, h = s.horizon_steps, s.step_s
        L, lr, tau = m.wheelbase_m, m.cg_to_rear_m, m.steer_time_constant_s
        x = ca.SX.sym("x", 3)
        u = ca.SX.sym("u")
        vk = ca.SX.sym("vk", 4)  # speed, curvature, disturbance d_y, d_psi

        def f(z):
            beta = ca.atan(lr * ca.tan(z[2]) / L)
            return ca.vertcat(vk[0] * ca.sin(z[1] + beta) + vk[2],
                              vk[0] * ca.cos(beta) * ca.tan(z[2])
                              / (L + m.understeer_gradient * vk[0] ** 2)
                              - vk[0] * vk[1] * ca.cos(z[1] + beta) / (1 - vk[1] * z[0])
                              + vk[3],
                              (u - z[2]) / tau)

        k1 = f(x)
        k2 = f(x + h / 2 * k1)
        k3 = f(x + h / 2 * k2)
        k4 = f(x + h * k3)
        rk4 = ca.Function("rk4", [x, u, vk], [x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)])

        X = ca.SX.sym("X", 3, N + 1)
        U = ca.SX.sym("U", N)
        # parameters: x0 (3), speed, curvature, last command, lateral weight, u_ref, psi_ref,
        # disturbance d_y, d_psi
        P = ca.SX.sym("P", _N_PARAMETERS)
        model_p = ca.vertcat(P[3:5], P[9:11])
        g = [X[:, 0] - P[0:3]]
        J = 0
        prev = P[5]
        for k in range(N):
            g.append(X[:, k + 1] - rk4(X[:, k], U[k], model_p))
            g.append(U[k] - prev)
            J += (P[6] * X[0, k + 1] ** 2 + s.weight_heading * (X[1, k + 1] - P[8]) ** 2
                  + s.weight_steer * (U[k] - P[7]) ** 2 + s.weight_rate * ((U[k] - prev) / h) ** 2)
            prev = U[k]
        w = ca.vertcat(ca.vec(X), U)
        G = ca.vertcat(*g)
        nlp = {"x": w, "p": P, "f": J, "g": G}
        if s.solver == "sqp":
            lam_f, lam_g = ca.SX.sym("lam_f"), ca.SX.sym("lam_g", G.shape[0])
            gauss_newton = ca.Function("hess_lag", [w, P, lam_f, lam_g],
                                       [lam_f * ca.hessian(J, w)[0]],
                                       ["x", "p", "lam_f", "lam_g"], ["hess_gamma_x_x"])
            opts = {"qpsol": "qrqp", "max_iter": s.max_sqp_iter, "hess_lag": gauss_newton,
                    "max_iter_ls": 0,  # real-time iteration: the full Newton step
                    "print_header": False, "print_iteration": False, "print_status": False,
                    "print_time": False, "error_on_fail": False,
                    "qpsol_options": {"print_iter": False, "print_header": False,
                                      "max_iter": QP_MAX_ITER, "error_on_fail": False}}
            solver = ca.nlpsol("nmpc", "sqpmethod", nlp, opts)
        else:
            solver = ca.nlpsol("nmpc", "ipopt", nlp, {
                "ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": False,
                "ipopt.warm_start_init_point": "yes", "error_on_fail": False})
        return solver, G.shape[0]

    def _box(self, x0: np.ndarray, speed: float, u_ref: float, psi_ref: float,
             last_u: float) -> tuple[np.ndarray, np.ndarray]:
        """Bounds of the decision vector: the heading bound and the command's band of
        :func:`~hybrid_drive.planners.lateral.comfort_limits` (widened so they can be met),
        and the steering angle."""
        s, vp = self.settings, self.vehicle
        N = s.horizon_steps
        lo, hi, head = comfort_limits(self.model, s, vp, x0, speed, u_ref, psi_ref, last_u,
                                      self.in_flight.dt)
        lbx = np.concatenate([np.tile([-np.inf, psi_ref - head, -vp.max_steer_rad], N + 1),
                              np.full(N, lo)])
        ubx = np.concatenate([np.tile([np.inf, psi_ref + head, vp.max_steer_rad], N + 1),
                              np.full(N, hi)])
        return lbx, ubx

    def _constraint_bounds(self) -> None:
        """Bounds of g (fixed): dynamics = 0, command steps within the rate limit."""
        s, vp = self.settings, self.vehicle
        N = s.horizon_steps
        lbg, ubg = np.zeros(self._ng), np.zeros(self._ng)
        rate = vp.max_steer_rate_radps * s.step_s
        rows = 3 + 4 * np.arange(N) + 3
        lbg[rows], ubg[rows] = -rate, rate
        # the first command follows the last one sent a control period later, not a step
        first = vp.max_steer_rate_radps * self.in_flight.dt
        lbg[rows[0]], ubg[rows[0]] = -first, first
        self._lbg_np, self._ubg_np = lbg, ubg
        self._lbg, self._ubg = ca.DM(lbg), ca.DM(ubg)

    # --- controller interface -----------------------------------------------------------------
    def _reset_solver(self) -> None:
        self._w = None  # cold: the next solve starts from a rollout (see _rollout)
        self._lam_x = np.zeros(self._nx)
        self._lam_g = np.zeros(self._ng)

    def _rollout(self, x0: np.ndarray, speed: float, curvature: float,
                 u: float, disturbance: np.ndarray) -> np.ndarray:
        """A cold start that meets the dynamics: ``u`` (the curve's feed-forward) held over
        the horizon (a single real-time iteration from zeros can leave a large manoeuvre's
        dynamics violated)."""
        s = self.settings
        N = s.horizon_steps
        states = [np.asarray(x0, dtype=float)]
        for _ in range(N):
            states.append(self.model.step(states[-1], u, speed, curvature, s.step_s,
                                          disturbance))
        return np.concatenate([np.ravel(states), np.full(N, u)])

    def solve(self, x0: np.ndarray, speed: float, curvature: float, last_u: float,
              disturbance: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, bool, float]:
        """One solve from ``x0``: (commands (N,), states (N+1, 3), ok, seconds), with the
        constant ``disturbance`` [d_y, d_psi] in the model and the feed-forward."""
        s = self.settings
        N = s.horizon_steps
        d = np.zeros(2) if disturbance is None else np.asarray(disturbance, dtype=float)
        u_ref, psi_ref = self.model.feedforward(curvature, speed, d)
        p = np.array([*x0, speed, curvature, last_u,
                      speed_weight(s.weight_offset, speed, s.reference_speed_mps), u_ref, psi_ref,
                      *d])
        lbx, ubx = self._box(x0, speed, u_ref, psi_ref, last_u)
        cold = self._w is None
        if cold:
            self._w = self._rollout(x0, speed, curvature, u_ref, d)
        w0 = np.clip(self._w, lbx, ubx)
        w0[:3] = x0
        lam_x, lam_g = self._lam_x, self._lam_g
        nx, ng = self._nx, self._ng
        tolerance = 1e-6 if s.solver == "ipopt" else 1e-2
        t0 = time.perf_counter()
        # a cold start gets up to COLD_ITERATIONS calls (each max_sqp_iter iterations), each
        # from the last; a warm one a single call (the real-time iteration)
        for _ in range(COLD_ITERATIONS if cold else 1):
            out = self._step(np.concatenate([w0, p, lbx, ubx, lam_x, lam_g])).full().ravel()
            w, g = out[:nx], out[nx:nx + ng]
            lam_x, lam_g = out[nx + ng:2 * nx + ng], out[2 * nx + ng:]
            # success judged on the result: finite, and the constraints met (IPOPT to 1e-6;
            # the real-time iteration stops after max_sqp_iter by design and leaves the
            # linearisation error of the dynamics, well below 1e-2, which a failed QP is not)
            violation = np.max(np.maximum(self._lbg_np - g, g - self._ubg_np)) if g.size \
                else 0.0
            ok = bool(np.isfinite(w).all()) and bool(np.isfinite(g).all()) \
                and violation < tolerance
            if ok or not (np.isfinite(w).all() and np.isfinite(lam_x).all()
                          and np.isfinite(lam_g).all()):
                break
            w0 = np.clip(w, lbx, ubx)
            w0[:3] = x0
        seconds = time.perf_counter() - t0
        if ok:
            self._w = self._shift(w)
            self._lam_x, self._lam_g = lam_x, lam_g
        else:  # a warm start that failed fails again: start cold, at once if it was warm
            self._reset_solver()
            if not cold:
                u, states, ok, more = self.solve(x0, speed, curvature, last_u, d)
                return u, states, ok, seconds + more
        states = w[:3 * (N + 1)].reshape(N + 1, 3)
        return w[3 * (N + 1):], states, ok, seconds

    def _shift(self, w: np.ndarray) -> np.ndarray:
        """Warm start for the next tick: the plan moved on by one control period.

        The control period is a fraction of the step h, so the states are interpolated at
        (k + dt / h) h and the commands taken piecewise constant; the end is held.
        """
        N = self.settings.horizon_steps
        X = w[:3 * (N + 1)].reshape(N + 1, 3)
        U = w[3 * (N + 1):]
        t = np.arange(N + 1) + self.in_flight.dt / self.settings.step_s
        i = np.minimum(np.floor(t).astype(int), N)
        frac = (t - i)[:, None]
        j = np.minimum(i + 1, N)
        X_shift = X[i] + frac * (X[j] - X[i])
        U_shift = U[np.minimum(i[:N], N - 1)]
        return np.concatenate([X_shift.ravel(), U_shift])
