"""Nonlinear MPC (CasADi) on the kinematic bicycle in path coordinates, tracking D_o.

Problem, over N steps of h seconds from the state predicted at the end of the actuation delay
(multiple shooting, RK4 over each interval; model of :mod:`hybrid_drive.planners.lateral`, or
with ``model = "dynamic"`` the single-track model of :mod:`hybrid_drive.planners.single_track`,
whose state adds v_y and r, in its RK4 substeps)::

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

Layout: the decision vector is stage-wise, [s_0, u_0, s_1, u_1, ..., s_N] with the stage state
s_k = [e_y, e_psi, delta, u_k-1] (the command before is a state, s_k+1[3] = u_k), and s_0 is
fixed by its bounds to [x0, last command]. Every constraint then couples one stage with the
next (the structure of optimal-control QP solvers such as HPIPM): with the rate rows coupling
u_k and u_k-1 directly, qrqp's active set cycled at the corner where the band and the rate
limit meet, about 1.5 % of the QPs of a paper-a run never converged, and those ticks took the
full iteration cap (docs/decisions.md).

Solvers: ``sqp`` (default, fast) is the real-time iteration (Diehl et al. 2002): ``max_sqp_iter``
full Gauss-Newton steps a tick (the Hessian is the cost's, constant), each one QP of CasADi's
``qrqp`` on the linearisation, composed with it in one CasADi Function, warm-started from the
shifted last solution and multipliers. (CasADi's ``sqpmethod`` with the same QP gives the same
iterate, about 40 % slower with its own bookkeeping.) The first solve starts cold from a
rollout of the feed-forward, which meets the dynamics, with up to :data:`COLD_ITERATIONS` times
the iterations; a warm solve that fails is repeated so at once. ``ipopt`` is the reference
(solved to convergence, also warm-started). A failed or non-finite solve falls back to the next
command of the last good plan (or the feed-forward) and says so in the diagnostics
(``status`` 0 = ok, 1 = fallback).
"""

from __future__ import annotations

import time

import casadi as ca
import numpy as np

from .lateral import RecedingHorizon, comfort_limits, rk4, speed_weight
from .settings import NMPCSettings
from .single_track import prediction_model

#: Most solver calls of a cold start (each of ``max_sqp_iter`` SQP iterations).
COLD_ITERATIONS = 4
#: Most active-set iterations of one QP (qrqp's default 1000). Warm-started QPs of the stage-wise
#: layout take a few (at most about 20 in the scenarios' lane changes); the cap only bounds a
#: tick whose QP does not converge, whose plan is then judged on the constraints (the next tick
#: goes on from it). With the earlier layout 30 was too few at walking pace around a stopped
#: car (tests/test_regressions.py); with this one it passes.
QP_MAX_ITER = 30
#: The problem's parameters: speed, curvature, lateral weight, u_ref, psi_ref, disturbance (2).
_N_PARAMETERS = 7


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
    prediction_model = staticmethod(prediction_model)

    def __init__(self, vehicle, control_dt_s: float, settings: NMPCSettings | None = None):
        super().__init__(vehicle, control_dt_s, settings or NMPCSettings())
        N, n = self.settings.horizon_steps, self.model.n_states
        # where the stage states' model state x, the commands before and the commands sit in
        # the decision vector [s_0, u_0, ..., s_N] (s_k = [x_k, u_k-1])
        first = (n + 2) * np.arange(N + 1)
        self._state_at = first[:, None] + np.arange(n)
        self._before_at = first + n
        self._command_at = first[:N] + n + 1
        self._nx = (n + 2) * N + n + 1
        # rows a step: the dynamics (n), the command carried on (1), the rate row (1)
        self._rows = n + 2
        self._ng = self._rows * N
        self._constraint_bounds()
        self._step = self._build()
        # evaluated through CasADi's copy-free buffer: a plain call spends as long converting
        # the vectors as the linearisation takes
        self._arg = np.zeros(self._step.size1_in(0))
        self._res = np.zeros(self._step.size1_out(0))
        self._buffer, self._evaluate = self._step.buffer()
        self._buffer.set_arg(0, memoryview(self._arg))
        self._buffer.set_res(0, memoryview(self._res))
        self.reset()

    # --- problem -----------------------------------------------------------------------------
    def _nlp(self) -> dict:
        """The NLP in the stage-wise layout: decision vector, parameters, cost, constraints."""
        s, m = self.settings, self.model
        N, h, n = s.horizon_steps, s.step_s, m.n_states
        x = ca.SX.sym("x", n)
        u = ca.SX.sym("u")
        vk = ca.SX.sym("vk", 4)  # speed, curvature, disturbance d_y, d_psi
        step = ca.Function("rk4", [x, u, vk], [rk4(m, x, u, vk[0], vk[1], h, vk[2:4])])

        S = ca.SX.sym("S", n + 1, N + 1)
        U = ca.SX.sym("U", 1, N)
        # parameters: speed, curvature, lateral weight, u_ref, psi_ref, disturbance d_y, d_psi
        P = ca.SX.sym("P", _N_PARAMETERS)
        model_p = ca.vertcat(P[0:2], P[5:7])
        g = []
        J = 0
        for k in range(N):
            g.append(step(S[:n, k], U[k], model_p) - S[:n, k + 1])
            g.append(U[k] - S[n, k + 1])
            g.append(U[k] - S[n, k])
            J += (P[2] * S[0, k + 1] ** 2 + s.weight_heading * (S[1, k + 1] - P[4]) ** 2
                  + s.weight_steer * (U[k] - P[3]) ** 2
                  + s.weight_rate * ((U[k] - S[n, k]) / h) ** 2)
        w = ca.vertcat(ca.vec(ca.vertcat(S[:, :N], U)), S[:, N])
        return {"x": w, "p": P, "f": J, "g": ca.vertcat(*g)}

    def _build(self) -> ca.Function:
        """The solver as one Function of one vector [w0, p, lbx, ubx, lam_x0, lam_g0] giving
        [w, g(w), lam_x, lam_g]."""
        s = self.settings
        nlp = self._nlp()
        bounds = self._arg_bounds()
        z = ca.MX.sym("z", bounds[-1])
        w0, p, lbx, ubx, lam_x, lam_g = ca.vertsplit(z, bounds)
        lbg, ubg = ca.DM(self._lbg), ca.DM(self._ubg)
        constraints = ca.Function("g", [nlp["x"], nlp["p"]], [nlp["g"]])
        if s.solver == "ipopt":
            solver = ca.nlpsol("nmpc", "ipopt", nlp, {
                "ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": False,
                "ipopt.warm_start_init_point": "yes", "error_on_fail": False})
            r = solver(x0=w0, p=p, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg, lam_x0=lam_x,
                       lam_g0=lam_g)
            w, lam_x, lam_g = r["x"], r["lam_x"], r["lam_g"]
        else:
            linearised, qp = self._gauss_newton_qp(nlp)
            w = w0
            for _ in range(s.max_sqp_iter):  # full steps: the real-time iteration
                H, grad, g, A = linearised(w, p)
                r = qp(h=H, g=grad, a=A, lba=lbg - g, uba=ubg - g, lbx=lbx - w, ubx=ubx - w,
                       lam_x0=lam_x, lam_a0=lam_g)
                w, lam_x, lam_g = w + r["x"], r["lam_x"], r["lam_a"]
        return ca.Function("nmpc_step", [z], [ca.vertcat(w, constraints(w, p), lam_x, lam_g)])

    def _arg_bounds(self) -> list[int]:
        """Where the parts of the step's one argument [w0, p, lbx, ubx, lam_x0, lam_g0] start,
        and its length."""
        nx, ng, npar = self._nx, self._ng, _N_PARAMETERS
        return [0, nx, nx + npar, 2 * nx + npar, 3 * nx + npar, 4 * nx + npar,
                4 * nx + npar + ng]

    @staticmethod
    def _gauss_newton_qp(nlp: dict, max_iter: int = QP_MAX_ITER
                         ) -> tuple[ca.Function, ca.Function]:
        """The QP of one Gauss-Newton step of ``nlp``: the linearisation (w, p) -> (H, gradient,
        g, jacobian of g) (H is the cost's own Hessian: the cost is quadratic) and qrqp on
        its sparsity."""
        hessian = ca.hessian(nlp["f"], nlp["x"])[0]
        jacobian = ca.jacobian(nlp["g"], nlp["x"])
        linearised = ca.Function("linearised", [nlp["x"], nlp["p"]], [
            hessian, ca.gradient(nlp["f"], nlp["x"]), nlp["g"], jacobian])
        qp = ca.conic("nmpc_qp", "qrqp", {"h": hessian.sparsity(), "a": jacobian.sparsity()},
                      {"max_iter": max_iter, "error_on_fail": False, "print_iter": False,
                       "print_header": False, "print_info": False})
        return linearised, qp

    def _box(self, x0: np.ndarray, speed: float, u_ref: float, psi_ref: float,
             last_u: float) -> tuple[np.ndarray, np.ndarray]:
        """Bounds of the decision vector: s_0 fixed to [x0, last_u], the heading bound and the
        command's band of :func:`~hybrid_drive.planners.lateral.comfort_limits` (widened so
        they can be met), and the steering angle."""
        s, vp = self.settings, self.vehicle
        lo, hi, head = comfort_limits(self.model, s, vp, x0, speed, u_ref, psi_ref, last_u,
                                      self.in_flight.dt, self.leaving_lane)
        lbx, ubx = np.full(self._nx, -np.inf), np.full(self._nx, np.inf)
        lbx[self._state_at[:, 1]], ubx[self._state_at[:, 1]] = psi_ref - head, psi_ref + head
        lbx[self._state_at[:, 2]] = -vp.max_steer_rad
        ubx[self._state_at[:, 2]] = vp.max_steer_rad
        lbx[self._command_at], ubx[self._command_at] = lo, hi
        start = np.append(self._state_at[0], self._before_at[0])
        lbx[start] = ubx[start] = [*x0, last_u]
        return lbx, ubx

    def _constraint_bounds(self) -> None:
        """Bounds of g (fixed): dynamics = 0, command steps within the rate limit."""
        s, vp = self.settings, self.vehicle
        lbg, ubg = np.zeros(self._ng), np.zeros(self._ng)
        rows = self._rows * np.arange(s.horizon_steps) + self._rows - 1
        rate = vp.max_steer_rate_radps * s.step_s
        lbg[rows], ubg[rows] = -rate, rate
        # the first command follows the last one sent a control period later, not a step
        first = vp.max_steer_rate_radps * self.in_flight.dt
        lbg[rows[0]], ubg[rows[0]] = -first, first
        self._lbg, self._ubg = lbg, ubg

    def _pack(self, states: np.ndarray, commands: np.ndarray, last_u: float) -> np.ndarray:
        """The decision vector of a plan: states (N+1, n), commands (N,)."""
        w = np.empty(self._nx)
        w[self._state_at] = states
        w[self._command_at] = commands
        w[self._before_at] = np.concatenate([[last_u], commands])
        return w

    def _unpack(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(commands (N,), states (N+1, n)) of a decision vector."""
        return w[self._command_at], w[self._state_at]

    # --- controller interface -----------------------------------------------------------------
    def _reset_solver(self) -> None:
        self._w = None  # cold: the next solve starts from a rollout (see _rollout)
        self._lam_x = np.zeros(self._nx)
        self._lam_g = np.zeros(self._ng)

    def _rollout(self, x0: np.ndarray, speed: float, curvature: float,
                 u: float, last_u: float, disturbance: np.ndarray) -> np.ndarray:
        """A cold start that meets the dynamics: ``u`` (the curve's feed-forward) held over
        the horizon (a single real-time iteration from zeros can leave a large manoeuvre's
        dynamics violated)."""
        s = self.settings
        N = s.horizon_steps
        states = [np.asarray(x0, dtype=float)]
        for _ in range(N):
            states.append(self.model.step(states[-1], u, speed, curvature, s.step_s,
                                          disturbance))
        return self._pack(np.array(states), np.full(N, u), last_u)

    def solve(self, x0: np.ndarray, speed: float, curvature: float, last_u: float,
              disturbance: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, bool, float]:
        """One solve from ``x0``: (commands (N,), states (N+1, n), ok, seconds), with the
        constant ``disturbance`` [d_y, d_psi] in the model and the feed-forward."""
        s = self.settings
        d = np.zeros(2) if disturbance is None else np.asarray(disturbance, dtype=float)
        u_ref, psi_ref = self.model.feedforward(curvature, speed, d)
        p = np.array([speed, curvature,
                      speed_weight(s.weight_offset, speed, s.reference_speed_mps), u_ref, psi_ref,
                      *d])
        lbx, ubx = self._box(x0, speed, u_ref, psi_ref, last_u)
        cold = self._w is None
        if cold:
            self._w = self._rollout(x0, speed, curvature, u_ref, last_u, d)
        w0 = np.clip(self._w, lbx, ubx)  # s_0 becomes [x0, last_u]
        lam_x, lam_g = self._lam_x, self._lam_g
        nx, ng = self._nx, self._ng
        tolerance = 1e-6 if s.solver == "ipopt" else 1e-2
        t0 = time.perf_counter()
        # a cold start gets up to COLD_ITERATIONS calls (each max_sqp_iter iterations), each
        # from the last; a warm one a single call (the real-time iteration)
        for _ in range(COLD_ITERATIONS if cold else 1):
            self._arg[:] = np.concatenate([w0, p, lbx, ubx, lam_x, lam_g])
            self._evaluate()
            out = self._res.copy()
            w, g = out[:nx], out[nx:nx + ng]
            lam_x, lam_g = out[nx + ng:2 * nx + ng], out[2 * nx + ng:]
            # success judged on the result: finite, and the constraints met (IPOPT to 1e-6;
            # the real-time iteration stops after max_sqp_iter by design and leaves the
            # linearisation error of the dynamics, well below 1e-2, which a failed QP is not)
            violation = np.max(np.maximum(self._lbg - g, g - self._ubg))
            ok = bool(np.isfinite(w).all()) and bool(np.isfinite(g).all()) \
                and violation < tolerance
            if ok or not (np.isfinite(w).all() and np.isfinite(lam_x).all()
                          and np.isfinite(lam_g).all()):
                break
            w0 = np.clip(w, lbx, ubx)
        seconds = time.perf_counter() - t0
        if ok:
            self._w = self._shift(w)
            self._lam_x, self._lam_g = lam_x, lam_g
        else:  # a warm start that failed fails again: start cold, at once if it was warm
            self._reset_solver()
            if not cold:
                u, states, ok, more = self.solve(x0, speed, curvature, last_u, d)
                return u, states, ok, seconds + more
        u, states = self._unpack(w)
        return u, states, ok, seconds

    def _shift(self, w: np.ndarray) -> np.ndarray:
        """Warm start for the next tick: the plan moved on by one control period.

        The control period is a fraction of the step h, so the states are interpolated at
        (k + dt / h) h and the commands taken piecewise constant; the end is held.
        """
        N = self.settings.horizon_steps
        U, X = self._unpack(w)
        t = np.arange(N + 1) + self.in_flight.dt / self.settings.step_s
        i = np.minimum(np.floor(t).astype(int), N)
        frac = (t - i)[:, None]
        j = np.minimum(i + 1, N)
        X_shift = X[i] + frac * (X[j] - X[i])
        U_shift = U[np.minimum(i[:N], N - 1)]
        return self._pack(X_shift, U_shift, U_shift[0])
