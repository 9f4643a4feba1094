"""The paper's Algorithm 1 (intention), Algorithm 2 (D_o) and the speed command."""

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from hybrid_drive.cognitive import (CognitiveSettings, LaneChangePlanner, driving_intention,
                                    speed_command)
from hybrid_drive.types import Intention, NavCommand

SD = 40.0
FAR, NEAR = 100.0, 10.0


@pytest.mark.parametrize("g, o_c, o_l, o_r, expected", [
    (NavCommand.STAY, FAR, NEAR, NEAR, Intention.STAY),           # line 1-2
    (NavCommand.STAY, SD, NEAR, NEAR, Intention.STAY),            # tie: the first branch wins
    (NavCommand.STAY, NEAR, FAR, FAR, Intention.CHANGE_LEFT),     # line 4-5: left preferred
    (NavCommand.STAY, NEAR, NEAR, FAR, Intention.CHANGE_RIGHT),   # line 6-7
    (NavCommand.STAY, NEAR, NEAR, NEAR, Intention.BRAKE_STAY),    # line 8-9
    (NavCommand.LEFT, FAR, FAR, NEAR, Intention.CHANGE_LEFT),     # line 11-12
    (NavCommand.LEFT, FAR, NEAR, FAR, Intention.BRAKE_STAY),      # blocked: else branch
    (NavCommand.RIGHT, FAR, NEAR, FAR, Intention.CHANGE_RIGHT),   # line 13-14
    (NavCommand.RIGHT, FAR, FAR, NEAR, Intention.BRAKE_STAY),     # blocked: else branch
])
def test_algorithm_1_every_branch(g, o_c, o_l, o_r, expected):
    assert driving_intention(g, o_c, o_l, o_r, SD) == expected


distances = st.one_of(st.floats(0, 500), st.just(math.inf))


@given(g=st.sampled_from(list(NavCommand)), o_c=distances, o_l=distances, o_r=distances,
       sd=st.floats(1, 200))
def test_algorithm_1_never_changes_into_a_blocked_lane(g, o_c, o_l, o_r, sd):
    d_i = driving_intention(g, o_c, o_l, o_r, sd)
    if d_i == Intention.CHANGE_LEFT:
        assert o_l >= sd
    if d_i == Intention.CHANGE_RIGHT:
        assert o_r >= sd
    if d_i == Intention.STAY:
        assert g == NavCommand.STAY and o_c >= sd


def _views(offset_from_right_edge, width=3.5, lanes=2):
    """Signed boundary distances for a car at d (from the right edge) on a straight road."""
    d = offset_from_right_edge
    k = min(max(int(math.floor(d / width)), 0), lanes - 1)
    right = k * width - d
    left = right + width
    nan = math.nan
    return (left, right, left + width if k + 1 < lanes else nan, left if k + 1 < lanes else nan,
            right if k > 0 else nan, right - width if k > 0 else nan)


def test_algorithm_2_lane_keeping_targets_the_lane_centre():
    planner = LaneChangePlanner(0.9)
    step = planner.step(Intention.STAY, *_views(1.2))  # 0.55 m right of the centre of lane 0
    assert step.d_o == pytest.approx(0.55)
    assert step.intention == Intention.STAY


@pytest.mark.parametrize("width", [3.5, 4.0])
def test_algorithm_2_change_left_tracks_the_target_and_completes(width):
    planner = LaneChangePlanner(0.9)
    start = width / 2
    target = 1.5 * width
    first = planner.step(Intention.CHANGE_LEFT, *_views(start, width))
    assert first.d_o == pytest.approx(target - start)  # D_o = D_l_left - d/2: the left lane centre
    assert first.intention == Intention.CHANGE_LEFT
    completed_at = None
    for i in range(1, 400):
        d = start + i * 0.01 * width
        if d > target:
            break
        step = planner.step(Intention.STAY, *_views(d, width))  # D_i is held during the change
        assert step.d_o == pytest.approx(target - d, abs=1e-9)   # continuous through the crossing
        if step.completed is not None:
            completed_at = d
            assert step.completed == Intention.CHANGE_LEFT
            break
        assert step.intention == Intention.CHANGE_LEFT
    # complete once across the marking by more than the straddle margin
    assert completed_at is not None
    assert completed_at - width >= 0.9
    assert completed_at - width < 0.9 + 0.011 * width
    assert planner.changing is None


def test_algorithm_2_change_right_from_the_left_lane():
    planner = LaneChangePlanner(0.9)
    first = planner.step(Intention.CHANGE_RIGHT, *_views(5.25))
    assert first.d_o == pytest.approx(1.75 - 5.25)  # D_o = D_r_right - d/2
    for d in (5.25 - 0.02 * i for i in range(1, 93)):  # 2 cm a tick down to d = 3.41
        step = planner.step(Intention.STAY, *_views(d))
        assert step.d_o == pytest.approx(1.75 - d)
    step = planner.step(Intention.STAY, *_views(3.4))  # just across: on the boundary
    assert step.intention == Intention.CHANGE_RIGHT and step.completed is None
    assert step.d_o == pytest.approx(1.75 - 3.4)
    for d in (3.4 - 0.02 * i for i in range(1, 45)):
        step = planner.step(Intention.STAY, *_views(d))
        if step.completed is not None:
            break
    assert 3.5 - d >= 0.9
    assert step.completed == Intention.CHANGE_RIGHT and step.intention == Intention.STAY


def test_algorithm_2_brake_and_stay_keeps_the_lane():
    planner = LaneChangePlanner(0.9)
    step = planner.step(Intention.BRAKE_STAY, *_views(1.75))
    assert step.d_o == pytest.approx(0.0) and step.intention == Intention.BRAKE_STAY


@given(d=st.floats(0.05, 6.95), width=st.floats(2.5, 5.0))
def test_algorithm_2_stay_target_is_inside_the_ego_lane(d, width):
    d = min(d, 2 * width - 1e-6)
    step = LaneChangePlanner(0.9).step(Intention.STAY, *_views(d, width))
    centre = (math.floor(d / width) + 0.5) * width
    assert step.d_o == pytest.approx(centre - d)
    assert abs(step.d_o) <= width / 2 + 1e-9


def test_speed_command_stops_short_of_an_obstacle():
    cfg = CognitiveSettings()
    assert speed_command(math.inf, Intention.STAY, 11.0, cfg) == 11.0
    assert speed_command(cfg.standstill_gap_m, Intention.BRAKE_STAY, 11.0, cfg) == 0.0
    v = speed_command(20.0, Intention.BRAKE_STAY, 30.0, cfg)
    assert v == pytest.approx(math.sqrt(2 * cfg.comfortable_decel_mps2 * 15.0))
    # a blocked navigation change with a clear lane ahead slows down
    assert speed_command(math.inf, Intention.BRAKE_STAY, 10.0, cfg) == pytest.approx(5.0)


def test_settings_are_validated():
    with pytest.raises(ValueError, match="safety_headway_s"):
        CognitiveSettings(safety_headway_s=-1.0)
    with pytest.raises(ValueError, match="brake_speed_fraction"):
        CognitiveSettings(brake_speed_fraction=0.0)
    with pytest.raises(ValueError, match="straddle_margin"):
        LaneChangePlanner(0.0)
    assert CognitiveSettings().safety_distance(0.0) == 20.0
    assert CognitiveSettings().safety_distance(20.0) == 80.0
