"""Steering on plants beyond the controllers' own model: the disturbance estimate of offset-free
MPC against the disturbance that made the data, the exact feed-forward, the comfort limits that
never fail a solve, and the closed loop on every plant."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hybrid_drive.config import RunConfig
from hybrid_drive.runs import RunRequest, run_by_name
from hybrid_drive.sim.vehicle import VehicleParams
from hybrid_drive.planners.disturbance import FREEZE_OFFSET_M, JUMP_OFFSET_M, DisturbanceObserver
from hybrid_drive.planners.lateral import (LateralModel, LeavingLane, comfort_limits,
                                          lateral_steer_bound)
from hybrid_drive.planners.lmpc import LinearMPC
from hybrid_drive.planners.nmpc import NMPCSettings, NonlinearMPC

VP = VehicleParams()
DT = 0.05
MODEL = LateralModel.of(VP)


def _observe(d, speed, curvature=0.0, ticks=600, jump_at=None):
    """Drive the model with the constant disturbance ``d`` under a weaving steering and feed
    the observer what a sensor would measure; the last estimate."""
    observer = DisturbanceObserver(MODEL, DT, NMPCSettings())
    u_ff, psi_ff = MODEL.feedforward(curvature, speed, d)
    x = np.array([0.1, psi_ff, u_ff])  # the steady state, so the offset stays below the freeze
    shift = 0.0
    for k in range(ticks):
        u = u_ff + 0.002 * math.sin(0.7 * k * DT)
        x = MODEL.step(x, u, speed, curvature, DT, d)
        if jump_at is not None and k == jump_at:
            shift = 3.5  # a lane change's new target
        observer.update(x + np.array([shift, 0.0, 0.0]), speed, curvature)
    return observer.estimate


@settings(max_examples=25, deadline=None)
@given(st.floats(-0.3, 0.3), st.floats(-0.08, 0.08), st.floats(6.0, 30.0),
       st.floats(-1 / 300, 1 / 300))
def test_the_estimate_converges_to_the_disturbance_that_made_the_data(d_y, d_psi, speed, kappa):
    d = np.array([d_y, d_psi])
    estimate = _observe(d, speed, kappa)
    assert estimate == pytest.approx(d, abs=0.01 * max(1.0, speed / 10) + 1e-3)


def test_a_target_that_jumps_is_not_a_disturbance():
    d = np.array([0.1, 0.02])
    assert _observe(d, 15.0, jump_at=300) == pytest.approx(_observe(d, 15.0), abs=2e-3)
    assert JUMP_OFFSET_M < 3.5 / 2


def test_a_drift_beyond_the_freeze_without_a_target_jump_is_a_disturbance():
    """Another controller drives (the arbiter's learned side) and the car drifts off its target
    under a disturbance it does not correct: the error grows past the freeze level with no
    target jump, and the estimate goes on to the disturbance; after a jump (a lane change)
    it stays frozen until the error is back within the freeze level."""
    from hybrid_drive.planners.disturbance import FREEZE_OFFSET_M

    speed = 20.0
    observer = DisturbanceObserver(MODEL, DT, NMPCSettings())
    x = np.zeros(3)  # straight road, steering held at zero: nothing corrects the drift
    # a drift far past the freeze level, then the disturbance changes (a curve's change of
    # direction) while the error is still beyond it
    for d in (np.array([0.15, 0.0]), np.array([-0.05, 0.002])):
        for _ in range(400):
            x = MODEL.step(x, 0.0, speed, 0.0, DT, d)
            observer.update(x, speed, 0.0)
        assert abs(x[0]) > 2 * FREEZE_OFFSET_M
        assert observer.estimate == pytest.approx(d, abs=0.01)
    held = observer.estimate
    for _ in range(100):  # a lane change's target: 3.5 m away, closing slowly
        x = MODEL.step(x, 0.0, speed, 0.0, DT, np.zeros(2))
        observer.update(x + np.array([3.5, 0.0, 0.0]), speed, 0.0)
    assert observer.estimate == pytest.approx(held, abs=1e-12)


@settings(max_examples=50, deadline=None)
@given(st.floats(-0.01, 0.01), st.floats(1.0, 35.0), st.floats(-0.5, 0.5),
       st.floats(-0.1, 0.1), st.booleans())
def test_the_feedforward_is_the_models_steady_state(kappa, speed, d_y, d_psi, understeer):
    model = LateralModel.of(VP, understeer)
    d = np.array([d_y, d_psi])
    delta, psi = model.feedforward(kappa, speed, d)
    rates = model.rates(np.array([0.0, psi]), delta, max(speed, 0.5), kappa, d)
    assert np.abs(rates) == pytest.approx(np.zeros(2), abs=1e-9)


def test_the_understeer_model_steers_as_the_single_track_car_in_a_steady_curve():
    """Gillespie eq. 6-15: delta = (L + K_us v^2) kappa; the pure kinematic bicycle: L kappa."""
    v, kappa = 22.0, 1 / 250
    with_us = LateralModel.of(VP).feedforward(kappa, v)[0]
    without = LateralModel.of(VP, understeer=False).feedforward(kappa, v)[0]
    assert with_us == pytest.approx((VP.wheelbase_m + VP.understeer_gradient * v * v) * kappa,
                                    rel=1e-3)
    assert without == pytest.approx(VP.wheelbase_m * kappa, rel=1e-3)


@pytest.mark.parametrize("mpc", [NonlinearMPC, LinearMPC])
@settings(max_examples=15, deadline=None)
@given(speed=st.floats(12.0, 30.0), beyond=st.floats(0.002, 0.04), sign=st.sampled_from([-1, 1]),
       kappa=st.floats(-1 / 400, 1 / 400))
def test_a_last_command_outside_the_band_never_fails_the_solve(mpc, speed, beyond, sign, kappa):
    """The band moves with speed, curve and disturbance; a command the rate limit cannot bring
    back into it in one step must not make the problem infeasible (the band's near edge moves
    to what is reachable), and the plan heads back towards the band."""
    controller = mpc(VP, DT)
    band = lateral_steer_bound(controller.settings.max_lateral_accel_mps2, speed,
                               controller.model.yaw_wheelbase(speed))
    u_ref = controller.model.feedforward(kappa, speed)[0]
    u0 = u_ref + sign * (band + VP.max_steer_rate_radps * DT + beyond)  # out of reach
    x0 = np.zeros(controller.model.n_states)  # the dynamic model's v_y, r: the straight car's
    x0[2] = u0
    u, _, ok, _ = controller.solve(x0, speed, kappa, u0)
    assert ok
    assert abs(u[0] - u0) <= VP.max_steer_rate_radps * DT + 1e-4  # to the solvers' tolerance
    assert abs(u[-1] - u_ref) < abs(u0 - u_ref)


PLANTS = {
    "kinematic-offset": {"plant.steer_offset_rad": math.radians(0.5)},
    "dynamic-crosswind": {"plant.model": "dynamic", "plant.crosswind_n": 800.0},
    "nonlinear-wet-offset": {"plant.model": "nonlinear", "plant.friction": 0.6,
                             "plant.steer_offset_rad": math.radians(0.5)},
}


def _run(scenario, controller, values):
    config = RunConfig().with_values(values)
    return run_by_name(RunRequest(scenario, controller, 0, "truth", None, "", config)).result


@pytest.mark.parametrize("plant", PLANTS)
@pytest.mark.parametrize("controller", ["nmpc", "lmpc", "lqr"])
def test_a_constant_disturbance_leaves_no_steady_offset(controller, plant):
    """Every model-based controller, on every plant: the nominal controller is centimetres
    off the centre under the disturbance; the offset-free one is within 2 mm."""
    def steady_error(values):
        result = _run("lane-keep-straight", controller, {**PLANTS[plant], **values})
        assert result.lane_departures == 0 and result.completed
        t, e = result.log["t"], result.log["lateral_error"]
        return float(np.abs(e[t > t[-1] - 10.0]).mean())

    nominal, offset_free = ({f"{controller}.offset_free": flag} for flag in (False, True))
    assert steady_error(nominal) > 0.01
    assert steady_error(offset_free) < 0.002


@pytest.mark.parametrize("plant", [{}, {"plant.model": "dynamic"},
                                   {"plant.model": "nonlinear", "plant.friction": 1.0},
                                   {"plant.model": "nonlinear", "plant.friction": 0.6,
                                    "plant.steer_offset_rad": math.radians(0.5)}],
                         ids=["kinematic", "dynamic", "nonlinear-dry", "nonlinear-wet-offset"])
def test_the_nmpc_holds_curved_highway_within_10_cm_on_every_plant(plant):
    """curved-highway at 80 km/h (R 250 m and R 400 m): the kinematic NMPC alone drifted
    across the lanes on the tyre-model plants."""
    from hybrid_drive.analysis.metrics import run_metrics

    result = _run("curved-highway", "nmpc", plant)
    m = run_metrics(result)
    assert m["collisions"] == 0 and m["lane_departures"] == 0 and result.completed
    assert m["rms_lateral_error_m"] <= 0.10
    assert all(math.isfinite(v) for v in m.values() if isinstance(v, float))


def _overshoot(result) -> float:
    """How far the car went past the target lane's centre after the change [m]."""
    t, e = result.log["t"], result.log["lateral_error"]
    after = e[t > 5.0]
    first = after[np.nanargmax(np.abs(after))]
    return float(np.nanmax(-np.sign(first) * after))


def test_the_offset_free_lqr_changes_lane_on_the_wet_misaligned_plant():
    """nav-change-left at 60 km/h, Fiala tyres at mu 0.6, the wheels 0.5 degree off: the
    nominal LQR on the kinematic model (and the one with integral action) left the road after
    the change, and the offset-free one overshot the target lane by most of a metre; the
    default gain, designed on the single-track model, changes lane within 0.3 m of it."""
    from hybrid_drive.analysis.metrics import run_metrics

    wet = {"plant.model": "nonlinear", "plant.friction": 0.6,
           "plant.steer_offset_rad": math.radians(0.5)}
    kinematic = {**wet, "lqr.model": "kinematic"}
    nominal = run_metrics(_run("nav-change-left", "lqr", {**kinematic, "lqr.offset_free": False}))
    assert nominal["lane_departures"] > 0
    assert _overshoot(_run("nav-change-left", "lqr", kinematic)) > 0.5
    result = _run("nav-change-left", "lqr", wet)
    m = run_metrics(result)
    assert m["collisions"] == 0 and m["lane_departures"] == 0 and result.completed
    assert m["lane_changes"] == 1
    assert _overshoot(result) < 0.3


@pytest.mark.parametrize("scenario", ["curved-highway", "iso3888-double-lane-change"])
def test_the_arbiter_holds_the_wet_plant_with_misaligned_steering(scenario):
    """curved-highway: the LSTM drifts out of the curve on the wet plant with the wheels 0.5
    degree off. The arbiter used to let it drift over the lane line (the straddled lane
    counted as the end of a lane change) and to hand over to an NMPC whose disturbance
    estimate had frozen at the error's first 0.5 m, from before the curve changed direction:
    its comfort band, centred on the wrong steering, blocked the correction. ISO 3888: after
    the emergency swerve around the block the emergency envelope let go with the heading at
    0.35 rad, twice the comfort bound, and the comfort band turned the car back too slowly.
    Both left the road in every seed."""
    from hybrid_drive.analysis.metrics import run_metrics

    result = _run(scenario, "arbiter", PLANTS["nonlinear-wet-offset"])
    m = run_metrics(result)
    assert m["collisions"] == 0 and m["lane_departures"] == 0 and result.completed


@settings(max_examples=40, deadline=None)
@given(start=st.floats(-4.0, 4.0), beyond=st.floats(0.01, 0.5), sign=st.sampled_from([-1, 1]))
def test_a_car_is_leaving_its_lane_only_after_its_change_and_where_no_lane_is_free(
        start, beyond, sign):
    """A run starts as a change towards its first target: an offset beyond the recovery
    offset is a change under way until the car has first been within FREEZE_OFFSET_M of the
    target; after that it is the car leaving its lane, where the map has no free lane on that
    side (the road's edge, a blocked lane: free distance 0); a new target (a jump of the
    offset) is a change again; the last plan's offsets count as the measured one does."""
    leaving = LeavingLane(0.87)
    edge = {"free_left": 0.0, "free_right": 0.0}
    # the car glides from its start to the target in steps below a jump
    path = np.linspace(start, 0.0, int(abs(start) / (JUMP_OFFSET_M / 2)) + 2)
    assert not any(leaving.update(float(e), (), **edge) for e in path)
    assert abs(path[-1]) < FREEZE_OFFSET_M
    out = sign * (0.87 + beyond)
    for e in np.linspace(0.0, out, 20):  # an overshoot or a drift, no jump
        flag = leaving.update(float(e), (), **edge)
    assert flag
    side = "free_left" if sign > 0 else "free_right"
    assert not leaving.update(out, (), **{**edge, side: math.inf})  # a free lane beyond
    assert leaving.update(out, (), **{**edge, side: math.nan})  # unknown: as no lane
    assert not leaving.update(out + sign * 3.5, (), **edge)  # a new target: a change
    assert not leaving.update(math.nan, (), **edge)  # unknown offset: no widening
    assert not any(leaving.update(float(e), (), **edge)
                   for e in np.linspace(out + sign * 3.5, 0.1, 40))
    assert leaving.update(0.1, [0.1, out], **edge)  # the last plan crosses the line
    assert not leaving.update(0.1, [0.1, 0.5 * out], **edge)


def test_the_comfort_band_widens_for_a_car_leaving_its_lane():
    """The band is the steering within max_lateral_accel_mps2 about the feed-forward, within
    recovery_lateral_accel_mps2 while the car leaves its lane, and never narrower."""
    controller = NonlinearMPC(VP, DT)
    s, speed, u_ref = controller.settings, 22.0, 0.003
    x0, wheelbase = np.zeros(3), controller.model.yaw_wheelbase(speed)
    limits = {flag: comfort_limits(controller.model, s, VP, x0, speed, u_ref, 0.0, u_ref, DT,
                                   flag) for flag in (False, True)}
    for flag, accel in ((False, s.max_lateral_accel_mps2),
                        (True, s.recovery_lateral_accel_mps2)):
        lo, hi, _ = limits[flag]
        bound = lateral_steer_bound(accel, speed, wheelbase)
        assert (lo, hi) == pytest.approx((u_ref - bound, u_ref + bound))
    narrow = NonlinearMPC(VP, DT, NMPCSettings(recovery_lateral_accel_mps2=0.5))
    assert comfort_limits(narrow.model, narrow.settings, VP, x0, speed, u_ref, 0.0, u_ref, DT,
                          True) == pytest.approx(limits[False])


def test_the_nmpc_takes_an_overshooting_tyre_car_back_into_its_lane():
    """nav-change-left at 60 km/h on the dry Fiala plant, noisy perception, seed 1: the
    kinematic-model NMPC turns the car quicker than the tyres do, the change overshoots the
    left lane, and with its comfort band held at 0.8 m/s^2 the countersteer came too late and
    too weak: the car left the road. Widening the band while the car leaves its lane keeps it
    on the road; on the kinematic plant the band never widens."""
    from hybrid_drive.analysis.metrics import run_metrics

    def run(values, plant):
        config = RunConfig().with_values({**plant, **values})
        return run_by_name(RunRequest("nav-change-left", "nmpc", 1, "noisy", "kf", "",
                                      config)).result

    fiala = {"plant.model": "nonlinear"}
    held = run_metrics(run({"nmpc.recovery_lateral_accel_mps2": 0.8}, fiala))
    assert held["lane_departures"] > 0
    result = run({}, fiala)
    m = run_metrics(result)
    assert m["collisions"] == 0 and m["lane_departures"] == 0 and result.completed
    assert m["lane_changes"] == 1
    assert result.log["diag_leaving_lane"].sum() > 0
    kinematic = run({}, {})
    assert kinematic.log["diag_leaving_lane"].sum() == 0
