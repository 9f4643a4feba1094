"""Model-based steering: solvers against each other and against references, the closed loop,
constraints, fallbacks and bad settings."""

import math

import numpy as np
import pytest
import scipy.linalg

from hybrid_drive.config import RunConfig
from hybrid_drive.registry import ControllerContext, make_controller
from hybrid_drive.sim import BUILTIN_SCENARIOS, simulate
from hybrid_drive.sim.vehicle import VehicleParams
from hybrid_drive.types import CognitiveMap, ControlObservation, Intention, LaneState
from hybrid_drive.planners.deepdriving import GAINS, DeepDrivingRule
from hybrid_drive.planners.lateral import InFlight, LateralModel, speed_weight
from hybrid_drive.planners.lmpc import LinearMPC, LMPCSettings
from hybrid_drive.planners.lqr import LQR, LQRSettings, lateral_statespace, loop_analysis
from hybrid_drive.planners.nmpc import NMPCSettings, NonlinearMPC
from hybrid_drive.planners.single_track import SingleTrackModel

VP = VehicleParams()
DT = 0.05


def _converged(mpc, x0, speed, curvature, last_u=0.0, iterations=40):
    for _ in range(iterations):
        u, states, ok, _ = mpc.solve(x0, speed, curvature, last_u)
        assert ok
    return u, states


@pytest.mark.parametrize("x0, speed, curvature", [
    (np.array([-1.2, 0.03, 0.0]), 15.0, 1 / 400), (np.array([2.5, -0.02, 0.01]), 11.0, 0.0),
    (np.array([0.3, 0.0, 0.0]), 22.0, -1 / 250)])
def test_fast_nmpc_agrees_with_ipopt(x0, speed, curvature):
    fast = NonlinearMPC(VP, DT, NMPCSettings(solver="sqp"))
    ref = NonlinearMPC(VP, DT, NMPCSettings(solver="ipopt"))
    u_fast, x_fast = _converged(fast, x0, speed, curvature)
    u_ref, x_ref = _converged(ref, x0, speed, curvature, iterations=2)
    assert abs(u_fast[0] - u_ref[0]) < 1e-4
    assert np.max(np.abs(x_fast[:, 0] - x_ref[:, 0])) < 1e-3


def test_real_time_iteration_is_casadis_sqp_step():
    """One call of the fast NMPC is one full Gauss-Newton SQP step: CasADi's ``sqpmethod``
    with the same QP solver, one iteration and no line search, from the same warm start,
    gives the same iterate and multipliers."""
    import casadi as ca

    nmpc = NonlinearMPC(VP, DT)
    x0, speed, curvature = np.array([-1.2, 0.03, 0.01]), 15.0, 1 / 400
    for _ in range(3):  # a warm start with multipliers
        nmpc.solve(x0, speed, curvature, 0.0)
    w0 = nmpc._w.copy()
    u_ref, psi_ref = nmpc.model.feedforward(curvature, speed, np.zeros(2))
    lbx, ubx = nmpc._box(x0, speed, u_ref, psi_ref, 0.0)
    w0 = np.clip(w0, lbx, ubx)
    p = np.array([speed, curvature, speed_weight(nmpc.settings.weight_offset, speed,
                                                 nmpc.settings.reference_speed_mps),
                  u_ref, psi_ref, 0.0, 0.0])
    nlp = nmpc._nlp()
    w, lam_f, lam_g = nlp["x"], ca.SX.sym("lam_f"), ca.SX.sym("lam_g", nlp["g"].shape[0])
    hess = ca.Function("hess_lag", [w, nlp["p"], lam_f, lam_g],
                       [lam_f * ca.hessian(nlp["f"], w)[0]],
                       ["x", "p", "lam_f", "lam_g"], ["hess_gamma_x_x"])
    sqp = ca.nlpsol("sqp", "sqpmethod", nlp, {
        "qpsol": "qrqp", "max_iter": 1, "max_iter_ls": 0, "hess_lag": hess,
        "print_header": False, "print_iteration": False, "print_status": False,
        "print_time": False, "error_on_fail": False,
        "qpsol_options": {"print_iter": False, "print_header": False, "error_on_fail": False}})
    ref = sqp(x0=w0, p=p, lbx=lbx, ubx=ubx, lbg=nmpc._lbg, ubg=nmpc._ubg,
              lam_x0=nmpc._lam_x, lam_g0=nmpc._lam_g)
    nmpc._arg[:] = np.concatenate([w0, p, lbx, ubx, nmpc._lam_x, nmpc._lam_g])
    nmpc._evaluate()
    nx, ng = nmpc._nx, nmpc._ng
    out = nmpc._res
    np.testing.assert_allclose(out[:nx], ref["x"].full().ravel(), atol=1e-9)
    np.testing.assert_allclose(out[nx:nx + ng], ref["g"].full().ravel(), atol=1e-9)
    np.testing.assert_allclose(out[nx + ng:2 * nx + ng], ref["lam_x"].full().ravel(), atol=1e-7)


def test_nmpc_qps_converge_through_a_closed_loop_run():
    """Every QP of a paper-a run (a lane change around a stopped car at walking pace, where
    the earlier layout's QPs cycled in the active set and never converged) converges well
    within the iteration cap. At the exact equilibrium of a noise-free run (gradient about
    1e-13) qrqp dithers over constraints with zero steps; its iterate is already the
    optimum there, so those ticks are left out."""
    from hybrid_drive.planners.nmpc import QP_MAX_ITER

    c = make_controller("nmpc", ControllerContext(config=RunConfig()))
    args = []
    evaluate = c._evaluate

    def recording():
        args.append(c._arg.copy())
        evaluate()

    c._evaluate = recording
    simulate(BUILTIN_SCENARIOS["paper-a"], c, seed=0)
    linearised, qp = c._gauss_newton_qp(c._nlp(), max_iter=1000)
    iterations = []
    for z in args:
        w0, p, lbx, ubx, lam_x, lam_g = np.split(z, c._arg_bounds()[1:-1])
        H, grad, g, A = linearised(w0, p)
        if np.max(np.abs(grad.full())) < 1e-9:
            continue
        qp(h=H, g=grad, a=A, lba=c._lbg - g, uba=c._ubg - g, lbx=lbx - w0, ubx=ubx - w0,
           lam_x0=lam_x, lam_a0=lam_g)
        assert qp.stats()["success"]
        iterations.append(qp.stats()["iter_count"])
    assert len(iterations) > 0.5 * len(args)
    assert max(iterations) < QP_MAX_ITER


def test_nmpc_and_linear_mpc_agree_near_the_lane():
    nmpc = NonlinearMPC(VP, DT)
    lmpc = LinearMPC(VP, DT, LMPCSettings(model="kinematic", step_s=nmpc.settings.step_s))
    x0 = np.array([-0.05, 0.002, 0.0])
    u_n, x_n = _converged(nmpc, x0, 15.0, 0.0)
    u_l, x_l, ok, _ = lmpc.solve(x0, 15.0, 0.0, 0.0)
    assert ok
    assert abs(u_n[0] - u_l[0]) < 2e-4
    assert np.max(np.abs(x_n[:, 0] - x_l[:, 0])) < 2e-3


@pytest.mark.parametrize("model", ["kinematic", "dynamic"])
def test_lqr_gain_is_the_riccati_solution(model):
    lqr = LQR(VP, DT, LQRSettings(model=model))
    reference = LateralModel.of(VP) if model == "kinematic" else SingleTrackModel.of(VP)
    for speed in (5.0, 11.0, 22.0):
        Ad, Bd, _ = reference.discrete(speed, DT)
        Q, R = lqr.weights(speed)
        B = Bd.reshape(-1, 1)
        P = scipy.linalg.solve_discrete_are(Ad, B, Q, R)
        K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ Ad)
        assert np.allclose(lqr.gain(speed), K, atol=1e-8)


def test_lqr_model_and_margins_for_notebooks():
    sys = lateral_statespace(VP, 15.0)
    assert sys.nstates == 3 and sys.ninputs == 1 and sys.noutputs == 2 and sys.isctime()
    assert lateral_statespace(VP, 15.0, DT).isdtime()
    analysis = loop_analysis(VP, 15.0, DT)
    assert np.all(np.abs(analysis["poles"]) < 1.0)  # stable closed loop
    assert analysis["phase_margin_deg"] > 45.0
    assert analysis["upper_gain_margin"] > 2.0


def test_discretisation_matches_the_continuous_model():
    model = LateralModel.of(VP)
    Ad, Bd, Ed = model.discrete(12.0, DT)
    A, B, E = model.continuous(12.0)
    x, u, kappa = np.array([0.4, -0.02, 0.01]), 0.015, 1 / 300
    fine = x.copy()
    for _ in range(1000):
        fine = fine + DT / 1000 * (A @ fine + B * u + E * kappa)
    assert np.allclose(Ad @ x + Bd * u + Ed * kappa, fine, atol=1e-6)


def test_delay_compensation_predicts_through_the_command_in_flight():
    model = LateralModel.of(VP)
    flight = InFlight(VP.actuation_delay_s, DT)
    assert flight.ticks == 1
    flight.reset(0.0)
    flight.sent(0.1)  # the command that is still on its way
    x = flight.predict(model, np.array([0.0, 0.0, 0.0]), 10.0, 0.0)
    tau = VP.steer_time_constant_s
    assert x[2] == pytest.approx(0.1 * (1 - math.exp(-DT / tau)), rel=1e-3)
    assert x[1] > 0


def test_speed_scheduling():
    assert speed_weight(1.0, 22.0, 11.0) == pytest.approx(0.25)
    assert speed_weight(1.0, 5.5, 11.0) == pytest.approx(4.0)


SCENARIOS = ["paper-a", "paper-b", "paper-c", "paper-d", "paper-e", "paper-f", "curved-highway",
             "iso3888-double-lane-change"]


@pytest.mark.parametrize("controller", ["nmpc", "lmpc", "lqr", "deepdriving"])
def test_every_controller_drives_the_scenarios_clean(controller):
    c = make_controller(controller)
    for name in SCENARIOS:
        result = simulate(BUILTIN_SCENARIOS[name], c, seed=0)
        assert result.completed and result.collisions == 0 and result.lane_departures == 0, name
        assert all(math.isfinite(lc.complete_t) for lc in result.lane_changes), name
        log = result.log
        cmd = log["steer_cmd"]
        assert np.all(np.abs(cmd) <= VP.max_steer_rad + 1e-9), name
        assert np.all(np.abs(np.diff(cmd)) <= VP.max_steer_rate_radps * DT + 1e-6), name
        if controller != "deepdriving":  # the MPCs' and LQR's lateral-acceleration limit
            curve = log["speed"] ** 2 * np.abs(log["curvature_true"])
            assert np.all(np.abs(log["lat_accel"]) <= 2.5 + curve + 0.3), name
        if controller in ("nmpc", "lmpc"):
            assert np.all(log["diag_status"] == 0), name
            assert len(log["diag_predicted_offset_m"][0]) == 21


def _obs(d_o=-0.2, heading=0.01, intention=Intention.STAY, d_left=1.95, d_right=-1.55):
    cmap = CognitiveMap(d_left, d_right, math.nan, math.nan, math.nan, math.nan, heading,
                        math.inf, math.inf, math.inf, 0.0, intention, 11.0, 0.0, 0.0, d_o)
    return ControlObservation(1.0, cmap, LaneState(-0.2, heading, 3.5, 0.0), 11.0, 0.0, DT)


def test_deepdriving_formula_and_situations():
    rule = DeepDrivingRule(VP, DT)
    obs = _obs()
    assert rule.situation(obs) == "in_lane"
    expected = (-0.01 - 0.2 / 7.0) / GAINS["in_lane"]  # e_y = -D_o = 0.2, W = 2 x 3.5 m
    assert rule.step(obs).steer == pytest.approx(max(expected, -VP.max_steer_rate_radps * DT))
    assert rule.situation(_obs(d_left=0.5, d_right=-3.0)) == "between_lanes"
    assert rule.situation(_obs(d_left=1.1, d_right=-2.4)) == "near_marking"
    assert rule.situation(_obs(intention=Intention.CHANGE_LEFT)) == "change_start"
    assert rule.situation(_obs(intention=Intention.CHANGE_LEFT, d_left=0.3,
                               d_right=-3.2)) == "crossing"


def test_solver_failures_fall_back_and_say_so(monkeypatch):
    nmpc = NonlinearMPC(VP, DT)
    nmpc.step(_obs())

    def broken():  # a solver that returns NaN
        nmpc._res[:] = np.nan

    monkeypatch.setattr(nmpc, "_evaluate", broken)
    cmd = nmpc.step(_obs())
    assert math.isfinite(cmd.steer) and cmd.diagnostics["status"] == 1
    assert cmd.diagnostics["fallback_reason"] == "solver_failed"
    lmpc = LinearMPC(VP, DT)
    lmpc.qp.update_settings(max_iter=1)  # cannot converge: OSQP reports it
    cmd = lmpc.step(_obs(d_o=-2.0))
    assert math.isfinite(cmd.steer) and cmd.diagnostics["status"] == 1
    nan_obs = _obs(d_o=math.nan)
    for controller in (NonlinearMPC(VP, DT), LinearMPC(VP, DT), LQR(VP, DT),
                       DeepDrivingRule(VP, DT)):
        assert math.isfinite(controller.step(nan_obs).steer)


@pytest.mark.parametrize("factory, kwargs, match", [
    (NMPCSettings, {"horizon_steps": 1}, "horizon_steps"),
    (NMPCSettings, {"weight_offset": -1.0}, "weight_offset"),
    (NMPCSettings, {"solver": "snopt"}, "solver"),
    (NMPCSettings, {"step_s": 0.0}, "step_s"),
    (LMPCSettings, {"weight_rate": -0.1}, "weight_rate"),
    (LQRSettings, {"weight_steer": 0.0}, "weight_steer"),
    (LQRSettings, {"max_offset_m": math.nan}, "max_offset_m"),
])
def test_bad_settings_are_refused(factory, kwargs, match):
    with pytest.raises(ValueError, match=match):
        factory(**kwargs)


def test_settings_reach_the_controllers_through_the_registry():
    c = make_controller("nmpc", ControllerContext(config=RunConfig(
        nmpc=NMPCSettings(horizon_steps=25, solver="ipopt"))))
    assert c.settings.horizon_steps == 25 and c.settings.solver == "ipopt"


@pytest.mark.parametrize("plant", [
    {"plant.steer_offset_rad": math.radians(0.5)},
    {"plant.model": "dynamic", "plant.crosswind_n": 800.0},
    {"plant.model": "nonlinear", "plant.friction": 0.6,
     "plant.steer_offset_rad": math.radians(0.5)},
], ids=["kinematic-offset", "dynamic-crosswind", "nonlinear-wet-offset"])
def test_integral_action_removes_a_constant_disturbances_steady_offset(plant):
    from hybrid_drive.config import RunConfig
    from hybrid_drive.runs import RunRequest, run_by_name

    def steady_error(weight):
        config = RunConfig().with_values({"lqr.weight_integral": weight,
                                          "lqr.offset_free": False, **plant})
        result = run_by_name(RunRequest("lane-keep-straight", "lqr", 0, "truth", None, "",
                                        config)).result
        t, e = result.log["t"], result.log["lateral_error"]
        assert result.lane_departures == 0 and result.completed
        return float(np.abs(e[t > t[-1] - 10.0]).mean())

    assert steady_error(0.0) > 0.02  # proportional alone: centimetres off the centre
    assert steady_error(0.5) < 0.002


def test_integral_action_does_not_wind_up_through_lane_changes():
    from hybrid_drive.config import RunConfig
    from hybrid_drive.runs import RunRequest, run_by_name

    config = RunConfig().with_values({"lqr.weight_integral": 0.5, "lqr.offset_free": False})
    for scenario in ("paper-a", "nav-change-left"):
        result = run_by_name(RunRequest(scenario, "lqr", 0, "truth", None, "", config)).result
        assert result.completed and result.collisions == 0 and result.lane_departures == 0
        assert abs(result.log["diag_integral"][-1]) < 1e-3  # no disturbance: it unwinds
        assert all(math.isfinite(c.complete_t) for c in result.lane_changes)
