"""Vehicle models against closed-form steady states, and the actuator's limits."""

import math

import numpy as np
import pytest

from hybrid_drive.sim.vehicle import Vehicle, VehicleParams
from hybrid_drive.types import LAT_VEL, SPEED, STATE_SIZE, STEER, X, Y, YAW_RATE


def _state(speed, steer):
    state = np.zeros(STATE_SIZE)
    state[SPEED], state[STEER] = speed, steer
    return state


def _car(model="kinematic", speed=10.0, steer=0.0, **params):
    return Vehicle(VehicleParams(**params), model, 0.01, _state(speed, steer))


def test_kinematic_circle_matches_the_closed_form_radius():
    p = VehicleParams()
    delta, v = 0.05, 10.0
    car = _car(speed=v, steer=delta)
    car.advance(delta, v, 3000)
    beta = math.atan(p.cg_to_rear_m * math.tan(delta) / p.wheelbase_m)
    radius = p.wheelbase_m / (math.tan(delta) * math.cos(beta))
    assert car.state[YAW_RATE] == pytest.approx(v / radius, rel=1e-9)
    # after 30 s the CG is still on the circle of that radius about the initial turn centre,
    # which lies perpendicular to the initial velocity (heading + beta)
    cx, cy = -radius * math.sin(beta), radius * math.cos(beta)
    assert math.hypot(car.state[X] - cx, car.state[Y] - cy) == pytest.approx(radius, abs=1e-3)
    assert car.state[LAT_VEL] == pytest.approx(v * math.sin(beta))


def test_dynamic_steady_state_yaw_rate_has_the_understeer_gradient():
    p = VehicleParams()
    v, delta = 20.0, 0.02
    car = _car("dynamic", speed=v, steer=delta)
    car.advance(delta, v, 1000)
    k_us = p.mass_kg / p.wheelbase_m * (p.cg_to_rear_m / p.cornering_front_npr
                                        - p.cg_to_front_m / p.cornering_rear_npr)
    expected = v * delta / (p.wheelbase_m + k_us * v * v)
    assert car.state[YAW_RATE] == pytest.approx(expected, rel=2e-3)
    assert k_us > 0  # the default car understeers
    assert p.understeer_gradient == pytest.approx(k_us)


def test_dynamic_steady_state_side_slip_has_the_sideslip_gradient():
    """beta = l_r kappa - k_beta a_y at the CG of the linear-tyre car in a steady curve; the
    kinematic bicycle's atan(l_r tan(delta) / L) has the opposite sign at 20 m/s."""
    p = VehicleParams()
    v, delta = 20.0, 0.02
    car = _car("dynamic", speed=v, steer=delta)
    car.advance(delta, v, 1000)
    r = car.state[YAW_RATE]
    beta = math.atan2(car.state[LAT_VEL], car.state[SPEED])
    assert beta == pytest.approx(p.cg_to_rear_m * r / v - p.sideslip_gradient * v * r, rel=5e-3)
    assert beta < 0 < math.atan(p.cg_to_rear_m * math.tan(delta) / p.wheelbase_m)


def test_the_kinematic_plant_with_understeer_turns_as_the_tyre_model_in_a_steady_curve():
    v, delta = 20.0, 0.02
    cars = {}
    for model, understeer in (("dynamic", False), ("kinematic", True), ("kinematic", False)):
        car = Vehicle(VehicleParams(), model, 0.01, _state(v, delta),
                      kinematic_understeer=understeer)
        car.advance(delta, v, 1000)
        cars[(model, understeer)] = car.state[YAW_RATE]
    assert cars[("kinematic", True)] == pytest.approx(cars[("dynamic", False)], rel=5e-3)
    # the pure kinematic bicycle turns 1 + K_us v^2 / L harder (1.48 at 20 m/s)
    p = VehicleParams()
    assert cars[("kinematic", False)] / cars[("dynamic", False)] == pytest.approx(
        1 + p.understeer_gradient * v * v / p.wheelbase_m, rel=5e-3)


def test_steering_rate_limit_and_angle_limit():
    p = VehicleParams(actuation_delay_s=0.0, steer_time_constant_s=0.0)
    car = _car(**{"actuation_delay_s": 0.0, "steer_time_constant_s": 0.0})
    car.advance(1.0, 10.0, 10)  # 0.1 s at the rate limit
    assert car.state[STEER] == pytest.approx(0.1 * p.max_steer_rate_radps)
    car.advance(1.0, 10.0, 300)
    assert car.state[STEER] == pytest.approx(p.max_steer_rad)


def test_first_order_lag_and_delay():
    car = _car(actuation_delay_s=0.1, steer_time_constant_s=0.2, max_steer_rate_radps=10.0)
    car.advance(0.01, 10.0, 10)  # still in flight
    assert car.state[STEER] == 0.0
    car.advance(0.01, 10.0, 20)  # one time constant after the delay
    assert car.state[STEER] == pytest.approx(0.01 * (1 - math.exp(-1)), rel=1e-6)


def test_speed_follows_the_command_within_limits():
    car = _car(speed=10.0, speed_gain_per_s=50.0)
    car.advance(0.0, 0.0, 100)
    assert car.state[SPEED] == pytest.approx(10.0 - 7.0 * 1.0, abs=1e-9)  # the braking limit
    car.advance(20.0, 20.0, 100)
    assert car.state[SPEED] == pytest.approx(3.0 + 2.5 * 1.0, abs=1e-9)  # acceleration limit
    car.advance(0.0, 0.0, 500)
    assert 0.0 <= car.state[SPEED] < 1e-6  # stops, never reverses


@pytest.mark.parametrize("field, value", [("wheelbase_m", -2.5), ("max_steer_rad", 0.0),
                                          ("actuation_delay_s", -0.1), ("cg_to_front_m", 3.0)])
def test_bad_vehicle_params(field, value):
    with pytest.raises(ValueError, match=field):
        VehicleParams(**{field: value})


def test_bad_model_name():
    with pytest.raises(ValueError, match="vehicle model"):
        Vehicle(VehicleParams(), "boat", 0.01, np.zeros(STATE_SIZE))


# --- the nonlinear plant and the plant's disturbances ------------------------------------------

from hypothesis import given, settings, strategies as st  # noqa: E402

from hybrid_drive.sim.vehicle import GRAVITY, PlantSettings, fiala_force  # noqa: E402


@settings(max_examples=60, deadline=None)
@given(st.floats(1e4, 2e5), st.floats(500.0, 1e4), st.floats(-0.3, 0.3))
def test_the_fiala_tyre_is_linear_at_small_slip_odd_and_bounded_by_friction(c, mu_fz, alpha):
    force = fiala_force(alpha, c, mu_fz)
    assert abs(force) <= mu_fz * (1 + 1e-12)
    assert fiala_force(-alpha, c, mu_fz) == pytest.approx(-force, abs=1e-9)
    small = 1e-3 * mu_fz / c  # a slip far below sliding: the linear tyre
    assert fiala_force(small, c, mu_fz) == pytest.approx(c * math.tan(small), rel=2e-3)


def test_the_fiala_tyre_is_continuous_at_full_sliding():
    c, mu_fz = 85000.0, 6000.0
    slide = math.atan(3 * mu_fz / c)
    assert fiala_force(slide * (1 - 1e-9), c, mu_fz) == pytest.approx(mu_fz, rel=1e-6)
    assert fiala_force(slide * 2, c, mu_fz) == mu_fz


def _steady_lat_accel(model, friction, delta=0.08, v=20.0, **plant):
    state = np.zeros(STATE_SIZE)
    state[SPEED], state[STEER] = v, delta
    car = Vehicle(VehicleParams(), model, 0.01, state, friction, **plant)
    car.advance(delta, v, 600)
    return abs(car.lat_accel)


@pytest.mark.parametrize("mu", [1.0, 0.6, 0.3])
def test_the_nonlinear_plant_corners_no_harder_than_the_road_allows(mu):
    """At 20 m/s with 0.08 rad of steering the linear car would corner at about 10 m/s^2."""
    linear = _steady_lat_accel("dynamic", 1.0)
    nonlinear = _steady_lat_accel("nonlinear", mu)
    assert nonlinear <= mu * GRAVITY * 1.02 and nonlinear < linear
    if mu < 1.0:
        assert nonlinear == pytest.approx(mu * GRAVITY, rel=0.1)  # saturated near mu g


def test_the_nonlinear_plant_matches_the_linear_one_in_gentle_corners():
    assert _steady_lat_accel("nonlinear", 1.0, delta=0.005) == pytest.approx(
        _steady_lat_accel("dynamic", 1.0, delta=0.005), rel=0.01)


def test_a_steering_offset_turns_a_car_told_to_go_straight():
    p, v, offset = VehicleParams(), 10.0, math.radians(0.5)
    state = np.zeros(STATE_SIZE)
    state[SPEED] = v
    car = Vehicle(p, "kinematic", 0.01, state, steer_offset_rad=offset)
    car.advance(0.0, v, 500)
    beta = math.atan(p.cg_to_rear_m * math.tan(offset) / p.wheelbase_m)
    assert car.state[YAW_RATE] == pytest.approx(v * math.cos(beta) * math.tan(offset)
                                                / p.wheelbase_m, rel=1e-6)
    assert car.state[STEER] == 0.0  # the sensor reports the commanded angle, not the wheels'


def test_a_crosswind_pushes_a_dynamic_car_downwind_and_is_refused_by_the_kinematic_one():
    state = np.zeros(STATE_SIZE)
    state[SPEED] = 20.0
    car = Vehicle(VehicleParams(), "nonlinear", 0.01, state, crosswind_n=1000.0)
    car.advance(0.0, 20.0, 300)
    assert car.state[Y] > 0.05  # pushed to the left with the wheels straight
    with pytest.raises(ValueError, match="crosswind needs a dynamic plant"):
        Vehicle(VehicleParams(), "kinematic", 0.01, state, crosswind_n=1000.0)


_TRIMMED_PLANTS = [("kinematic", 1.0, 0.0), ("dynamic", 1.0, 800.0), ("nonlinear", 1.0, -800.0),
                   ("nonlinear", 0.6, 1500.0)]


@pytest.mark.parametrize("model, mu, wind", _TRIMMED_PLANTS)
@given(offset=st.floats(-0.02, 0.02), curvature=st.floats(-1 / 300, 1 / 300),
       speed=st.floats(5.0, 30.0))
@settings(max_examples=15, deadline=None)
def test_a_trimmed_car_holds_its_course_with_the_wheel_where_trim_put_it(model, mu, wind, offset,
                                                                        curvature, speed):
    """Trim is an equilibrium: held at the trimmed angle for 5 s, the car keeps its yaw rate
    and side slip and drives the curve it was trimmed for (its CG on that circle)."""
    state = np.zeros(STATE_SIZE)
    state[SPEED] = speed
    car = Vehicle(VehicleParams(), model, 0.01, state, friction=mu, steer_offset_rad=offset,
                  crosswind_n=wind)
    car.trim(curvature)
    start = list(car.state)
    # the speed along the path: the kinematic state's is the CG's, the single track's forward
    path_speed = speed if model == "kinematic" else math.hypot(speed, start[LAT_VEL])
    assert start[YAW_RATE] == pytest.approx(curvature * path_speed, rel=1e-9, abs=1e-12)
    car.advance(start[STEER], speed, 500)
    assert car.state[STEER] == pytest.approx(start[STEER], abs=1e-12)
    assert car.state[YAW_RATE] == pytest.approx(start[YAW_RATE], abs=1e-6)
    assert car.state[LAT_VEL] == pytest.approx(start[LAT_VEL], abs=1e-5)
    if curvature == 0.0:
        assert car.state[Y] == pytest.approx(0.0, abs=1e-4)  # the course stays along x
    else:  # the CG stays on the circle of radius 1 / curvature about (0, 1 / curvature)
        radius = 1.0 / curvature
        assert math.hypot(car.state[X], car.state[Y] - radius) == pytest.approx(abs(radius),
                                                                                abs=2e-3)


def test_trim_of_the_linear_tyre_car_is_the_closed_form_steady_state():
    """delta = (L + K_us v^2) kappa (Gillespie eq. 6-15, small angles), the misalignment taken
    off the sensor's angle; straight under a misalignment alone: the wheels straight."""
    p, v, kappa, offset = VehicleParams(), 20.0, 1 / 400, 0.0087
    state = np.zeros(STATE_SIZE)
    state[SPEED] = v
    car = Vehicle(p, "dynamic", 0.01, state, steer_offset_rad=offset)
    car.trim(kappa)
    wheel = (p.wheelbase_m + p.understeer_gradient * v * v) * kappa
    assert car.state[STEER] + offset == pytest.approx(wheel, rel=2e-3)
    straight = Vehicle(p, "nonlinear", 0.01, state, friction=0.6, steer_offset_rad=offset)
    straight.trim(0.0)
    assert straight.state[STEER] == pytest.approx(-offset, abs=1e-12)
    assert straight.state[LAT_VEL] == pytest.approx(0.0, abs=1e-12)


def test_trim_that_the_tyres_cannot_give_is_refused():
    state = np.zeros(STATE_SIZE)
    state[SPEED] = 30.0
    car = Vehicle(VehicleParams(), "nonlinear", 0.01, state, friction=0.3)
    with pytest.raises(ValueError, match="no steady state of the nonlinear plant"):
        car.trim(1 / 50)  # 18 m/s^2 on snow


@pytest.mark.parametrize("kwargs, match", [
    ({"friction": 0.0}, r"plant friction must be in \(0, 1.5\]"),
    ({"friction": -0.6}, r"plant friction must be in \(0, 1.5\]"),
    ({"model": "pacejka"}, "plant model must be one of kinematic, dynamic, nonlinear"),
    ({"steer_offset_rad": 0.5}, "steer_offset_rad must be within"),
])
def test_invalid_plant_settings_name_the_key(kwargs, match):
    with pytest.raises(ValueError, match=match):
        PlantSettings(**kwargs)
