"""The felt yaw-rate gain and steering centre: the kinematic car's angle of the same yaw rate
and back, and what a steady turn of a car with another gain reads as."""

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hybrid_drive.types import CognitiveMap, ControlObservation, Intention, LaneState
from hybrid_drive.yaw_gain import YAW_GAIN_RANGE, FeltYawGain


def _turn(felt, gain, steer, misalignment, curvature, speed, ticks, dt=0.05):
    """``ticks`` ticks of a car whose yaw rate is ``gain`` times the kinematic car's of the
    wheels' angle, ``steer`` + ``misalignment``."""
    yaw_rate = gain * speed * math.tan(steer + misalignment) / felt.wheelbase_m
    cmap = CognitiveMap(1.75, -1.75, math.nan, math.nan, -5.25, -1.75, 0.0, math.inf, 0.0,
                        60.0, 0.0, Intention.STAY, speed, yaw_rate, steer, 0.0)
    for k in range(ticks):
        felt.update(ControlObservation(k * dt, cmap, LaneState(0.0, 0.0, 3.5, curvature),
                                       speed, steer, dt))


@settings(max_examples=50, deadline=None)
@given(gain=st.floats(*YAW_GAIN_RANGE), centre=st.floats(-0.02, 0.02),
       steer=st.floats(-0.5, 0.5))
def test_the_kinematic_angle_and_back_is_the_identity(gain, centre, steer):
    felt = FeltYawGain(2.7)
    felt.gain, felt.centre = gain, centre
    kinematic = felt.to_kinematic(steer)
    assert felt.from_kinematic(kinematic) == pytest.approx(steer, abs=1e-12)
    # the same steady yaw rate: v tan(delta_kin) / L = gain v tan(delta - centre) / L
    assert math.tan(kinematic) == pytest.approx(gain * math.tan(steer - centre), rel=1e-12)


@settings(max_examples=20, deadline=None)
@given(gain=st.floats(0.5, 1.2), misalignment=st.floats(-0.01, 0.01),
       speed=st.floats(8.0, 30.0))
def test_a_straight_then_a_turn_read_as_the_cars_centre_and_gain(gain, misalignment, speed):
    """On a straight road the car goes straight with the steering at -misalignment (the
    centre); in the turn after it the ratio of the yaw rates is the car's gain (after about
    seven memory constants; the prior's weight is a few per cent)."""
    felt = FeltYawGain(2.7)
    _turn(felt, gain, -misalignment, misalignment, 0.0, speed, 200)
    _turn(felt, gain, 0.04, misalignment, 0.01, speed, 400)
    assert felt.centre == pytest.approx(-misalignment, abs=1e-3)
    assert felt.gain == pytest.approx(gain, abs=0.05)
    felt.reset()
    assert (felt.gain, felt.centre) == (1.0, 0.0)


@settings(max_examples=20, deadline=None)
@given(centre=st.floats(-0.02, 0.02), gain=st.floats(0.5, 1.2))
def test_the_first_straight_tick_is_the_centre_of_a_car_driven_before(centre, gain):
    """A car that starts driving straight with the wheel at its centre (trimmed): the centre
    is that angle from the first tick on, not a prior of 0 that the ticks pull away from; a
    first tick in a curve leaves the prior at 0."""
    felt = FeltYawGain(2.7)
    _turn(felt, gain, centre, -centre, 0.0, 20.0, 1)
    assert felt.centre == pytest.approx(centre, abs=1e-12)
    curved = FeltYawGain(2.7)
    _turn(curved, gain, 0.03, -centre, 0.01, 20.0, 1)
    assert curved.centre == 0.0
