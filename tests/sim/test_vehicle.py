"""Vehicle models against closed-form steady states, and the actuator's limits."""

import math

import numpy as np
import pytest

from hybrid_drive.sim.vehicle import Vehicle, VehicleParams
from hybrid_drive.types import LAT_VEL, SPEED, STATE_SIZE, STEER, X, Y, YAW_RATE


def _car(model="kinematic", speed=10.0, steer=0.0, **params):
    state = np.zeros(STATE_SIZE)
    state[SPEED], state[STEER] = speed, steer
    return Vehicle(VehicleParams(**params), model, 0.01, state)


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
