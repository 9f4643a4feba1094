"""The MPCs' dynamic single-track prediction model (``nmpc.model``, ``lmpc.model = "dynamic"``):
against the simulator's linear-tyre plant, its steady states, its linearisation, the solvers
against IPOPT, the closed loop."""

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from hybrid_drive.analysis.metrics import run_metrics
from hybrid_drive.config import RunConfig
from hybrid_drive.runs import RunRequest, run_by_name
from hybrid_drive.sim.vehicle import Vehicle, VehicleParams
from hybrid_drive.types import LAT_VEL, STATE_SIZE, SPEED, STEER, Y, YAW, YAW_RATE
from hybrid_drive.planners.lmpc import LinearMPC
from hybrid_drive.planners.nmpc import NMPCSettings, NonlinearMPC
from hybrid_drive.planners.settings import LMPCSettings
from hybrid_drive.planners.single_track import MIN_TYRE_SPEED_MPS, SingleTrackModel

VP = VehicleParams()
MODEL = SingleTrackModel.of(VP)


@pytest.mark.parametrize("speed", [8.0, 22.0])
def test_the_model_drives_as_the_simulators_linear_tyre_plant(speed):
    """A steering step on a straight road from rest in the lane: offset, heading, lateral
    velocity and yaw rate of the model's RK4 against the plant's physics (no actuation delay,
    path coordinates = the world's on a straight road along x)."""
    vp = VehicleParams(actuation_delay_s=0.0)
    state = np.zeros(STATE_SIZE)
    state[SPEED] = speed
    car = Vehicle(vp, "dynamic", 0.002, state)
    x = np.zeros(5)
    u, dt = 0.01, 0.05
    for _ in range(40):  # 2 s
        car.advance(u, speed, 25)
        x = MODEL.step(x, u, speed, 0.0, dt)
    s = car.state
    assert x[0] == pytest.approx(s[Y], rel=0.02, abs=1e-3)
    assert x[1] == pytest.approx(s[YAW], rel=0.01)
    assert x[2] == pytest.approx(s[STEER], rel=1e-3)
    assert x[3] == pytest.approx(s[LAT_VEL], rel=0.02, abs=1e-3)
    assert x[4] == pytest.approx(s[YAW_RATE], rel=0.01)


@settings(max_examples=40, deadline=None)
@given(kappa=st.floats(-0.02, 0.02), speed=st.floats(1.0, 35.0),
       d_y=st.floats(-0.3, 0.3), d_psi=st.floats(-0.05, 0.05))
def test_the_feedforward_is_the_models_steady_state(kappa, speed, d_y, d_psi):
    d = np.array([d_y, d_psi])
    delta, psi = MODEL.feedforward(kappa, speed, d)
    r = MODEL.steady_yaw_rate(delta, speed)
    x = np.array([0.0, psi, delta, MODEL._slip_per_yaw_rate(speed) * r, r])
    rates = np.array(MODEL.derivative(x, delta, speed, kappa, d))
    assert np.max(np.abs(rates)) < 1e-9


@pytest.mark.parametrize("speed", [MIN_TYRE_SPEED_MPS, 15.0, 30.0])
def test_the_steady_steering_is_the_understeer_gradients(speed):
    """delta = (L + K_us v^2) kappa (Gillespie eq. 6-15) and the side slip l_r kappa - k_beta a_y
    of the linear single track, in a gentle curve."""
    kappa = 1 / 500
    delta, psi = MODEL.feedforward(kappa, speed)
    assert delta == pytest.approx((VP.wheelbase_m + VP.understeer_gradient * speed ** 2) * kappa,
                                  rel=1e-3)
    beta = VP.cg_to_rear_m * kappa - VP.sideslip_gradient * speed ** 2 * kappa
    assert -psi == pytest.approx(beta, rel=1e-3, abs=1e-7)


@pytest.mark.parametrize("speed", [0.5, 2.0, 4.0, 7.0])
def test_below_the_tyre_speed_the_car_turns_as_the_kinematic_bicycle(speed):
    """Steady yaw rate v delta / L within the understeer at the tyre speed (K_us v_t^2 / L,
    8 % of L for the default car)."""
    delta = 0.1
    r = MODEL.steady_yaw_rate(delta, speed)
    z = np.zeros(2)
    yaw = MODEL._path_rates(0.0, 0.0, MODEL._slip_per_yaw_rate(speed) * r, r, speed, 0.0,
                            (0.0, 0.0), math)[1]
    understeer = VP.understeer_gradient * MIN_TYRE_SPEED_MPS ** 2 / VP.wheelbase_m
    kinematic = speed * delta / VP.wheelbase_m
    assert kinematic / (1 + understeer) * 0.99 < yaw < kinematic
    assert MODEL.rates(z, delta, speed, 0.0)[1] == pytest.approx(yaw)


@pytest.mark.parametrize("x0, speed, curvature", [
    (np.array([-1.2, 0.03, 0.0, 0.0, 0.0]), 15.0, 1 / 400),
    (np.array([0.3, 0.0, 0.0, 0.0, 0.0]), 22.0, -1 / 250),
    (np.array([2.5, -0.02, 0.01, 0.0, 0.0]), 3.0, 0.0)])
def test_fast_dynamic_nmpc_agrees_with_ipopt(x0, speed, curvature):
    fast = NonlinearMPC(VP, 0.05, NMPCSettings(model="dynamic"))
    ref = NonlinearMPC(VP, 0.05, NMPCSettings(model="dynamic", solver="ipopt"))
    for _ in range(40):
        u_fast, x_fast, ok, _ = fast.solve(x0, speed, curvature, 0.0)
        assert ok
    u_ref, x_ref, ok, _ = ref.solve(x0, speed, curvature, 0.0)
    assert ok
    assert x_fast.shape == (fast.settings.horizon_steps + 1, 5)
    assert abs(u_fast[0] - u_ref[0]) < 1e-4
    assert np.max(np.abs(x_fast[:, 0] - x_ref[:, 0])) < 1e-3


@settings(max_examples=30, deadline=None)
@given(speed=st.floats(0.5, 35.0))
def test_the_linear_model_is_the_models_jacobian_on_the_lane(speed):
    """(A, B, E) of the linear MPC's model against central differences of the nonlinear
    derivative at the lane's centre line, below and above the tyre speed."""
    A, B, E = MODEL.continuous(speed)
    x0, eps = np.zeros(5), 1e-6

    def f(x=x0, u=0.0, kappa=0.0):
        return np.array(MODEL.derivative(x, u, speed, kappa))

    J = np.column_stack([(f(x0 + eps * e) - f(x0 - eps * e)) / (2 * eps) for e in np.eye(5)])
    assert np.allclose(A, J, atol=1e-6)
    assert np.allclose(B, (f(u=eps) - f(u=-eps)) / (2 * eps), atol=1e-6)
    assert np.allclose(E, (f(kappa=eps) - f(kappa=-eps)) / (2 * eps), atol=1e-6)


@pytest.mark.parametrize("x0, speed, curvature", [
    (np.array([0.1, 0.0, 0.0, 0.0, 0.0]), 20.0, 0.0),
    (np.array([-0.2, 0.005, 0.0, 0.0, 0.0]), 15.0, 1 / 1000),
    (np.array([0.3, 0.0, 0.0, 0.0, 0.0]), 25.0, -1 / 2000)])
def test_the_dynamic_linear_mpc_agrees_with_the_nmpcs_ipopt_near_the_lane(x0, speed, curvature):
    """Near the lane the linearisation is the model: with the NMPC's settings the linear MPC's
    plan (the exact discretisation) is IPOPT's on the nonlinear problem (one RK4 step a stage)
    within OSQP's tolerance and the RK4 step's error (about a millimetre)."""
    ipopt = NonlinearMPC(VP, 0.05, NMPCSettings(model="dynamic", solver="ipopt"))
    shared = {name: getattr(ipopt.settings, name) for name in LMPCSettings.__dataclass_fields__}
    linear = LinearMPC(VP, 0.05, LMPCSettings(**shared))
    u_lin, x_lin, ok_lin, _ = linear.solve(x0, speed, curvature, 0.0)
    u_ref, x_ref, ok_ref, _ = ipopt.solve(x0, speed, curvature, 0.0)
    assert ok_lin and ok_ref and x_lin.shape == (linear.settings.horizon_steps + 1, 5)
    assert np.max(np.abs(u_lin - u_ref)) < 2e-4
    assert np.max(np.abs(x_lin[:, 0] - x_ref[:, 0])) < 2e-3


def _run(scenario, controller, values):
    config = RunConfig().with_values(values)
    return run_by_name(RunRequest(scenario, controller, 0, "truth", None, "", config)).result


@pytest.mark.parametrize("controller", ["nmpc", "lmpc"])
@pytest.mark.parametrize("plant", ["dynamic", "nonlinear"])
def test_the_dynamic_model_tracks_the_tyre_plants_curves_closer(plant, controller):
    """curved-highway at 80 km/h: the kinematic model's error is the tyre transients the
    disturbance estimate takes up late; the dynamic model predicts them."""
    rms = {}
    for model in ("kinematic", "dynamic"):
        result = _run("curved-highway", controller, {"plant.model": plant,
                                                     f"{controller}.model": model})
        m = run_metrics(result)
        assert m["collisions"] == 0 and m["lane_departures"] == 0 and result.completed
        rms[model] = m["rms_lateral_error_m"]
    assert rms["dynamic"] < 0.6 * rms["kinematic"]


@pytest.mark.parametrize("controller", ["nmpc", "lmpc", "arbiter"])
def test_the_dynamic_model_drives_a_lane_change_and_a_stop_clean(controller):
    """paper-f: lane changes, a stopped car ahead, the walking pace below the tyre speed."""
    result = _run("paper-f", controller, {"plant.model": "dynamic", "nmpc.model": "dynamic",
                                          "lmpc.model": "dynamic"})
    m = run_metrics(result)
    assert m["collisions"] == 0 and m["lane_departures"] == 0 and result.completed
    if controller != "arbiter":  # its solves succeed
        assert (result.log["diag_status"] == 0).mean() > 0.99


@pytest.mark.parametrize("settings_class", [NMPCSettings, LMPCSettings])
def test_an_unknown_prediction_model_is_refused(settings_class):
    with pytest.raises(ValueError, match="model"):
        settings_class(model="pacejka")
