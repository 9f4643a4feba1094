"""Obstacle confirmation: real obstacles through after confirm_ticks, phantoms never."""

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hybrid_drive.tracking import ObstacleTracker, TrackerSettings

INF = math.inf
ALL = (True, True, True)
DT, V = 0.05, 11.0


def _ego(tracker, gap, trusted=True, travelled=V * DT):
    """One tick with ``gap`` in the ego lane (the middle view), nothing in the side lanes."""
    return tracker.step((INF, gap, INF), (True, trusted, True), ALL, travelled)[1]


def test_a_stopped_car_is_confirmed_after_confirm_ticks_and_followed():
    tracker = ObstacleTracker()
    gaps = [60.0 - V * DT * k for k in range(10)]
    out = [_ego(tracker, g) for g in gaps]
    n = TrackerSettings().confirm_ticks
    assert out[:n - 1] == [INF] * (n - 1)
    assert out[n - 1:] == gaps[n - 1:]


def test_a_trusted_clear_reading_ends_an_obstacle_at_once():
    tracker = ObstacleTracker()
    for k in range(5):
        _ego(tracker, 30.0 - V * DT * k)
    assert _ego(tracker, INF) == INF


def test_untrusted_frames_dead_reckon_a_confirmed_obstacle_and_confirm_nothing():
    tracker = ObstacleTracker()
    for k in range(5):
        gap = _ego(tracker, 30.0 - V * DT * k)
    for k in range(1, 11):  # 0.5 s of frames that cannot be believed, whatever they say
        out = _ego(tracker, 3.0 if k % 2 else INF, trusted=False)
        assert out == pytest.approx(gap - V * DT * k)  # the car ahead taken as stopped
    fresh = ObstacleTracker()
    assert all(_ego(fresh, 12.0 - 0.5 * k, trusted=False) == INF for k in range(20))


def test_a_missing_lane_passes_through_and_a_nearer_car_replaces_the_first():
    tracker = ObstacleTracker()
    assert tracker.step((0.0, INF, 0.0), ALL, (False, True, False), 0.5) == (0.0, INF, 0.0)
    for k in range(4):
        _ego(tracker, 50.0 - V * DT * k)
    # a car cuts in at 15 m: the first stays until the new one is confirmed
    out = [_ego(tracker, 15.0) for _ in range(3)]
    assert out[0] > 40.0 and out[1] > 40.0 and out[2] == 15.0


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.booleans(), st.floats(0.0, 150.0), st.booleans()),
                min_size=1, max_size=60))
def test_detections_that_never_agree_for_confirm_ticks_in_a_row_never_count(ticks):
    """The ``wrong`` fault's phantoms: obstacle flags and rows at random. Whatever they are,
    unless confirm_ticks trusted detections in a row agree, nothing is reported."""
    s = TrackerSettings()
    tracker = ObstacleTracker(s)
    run, last = 0, None
    for seen, gap, trusted in ticks:
        reading = gap if seen else INF
        agrees = last is not None and seen and trusted and \
            last - V * DT - s.gate_m - s.gate_fraction * last <= gap \
            <= last + s.gate_m + s.gate_fraction * last
        run = run + 1 if agrees else (1 if seen and trusted else 0)
        last = gap if seen and trusted else None
        out = _ego(tracker, reading, trusted)
        if run < s.confirm_ticks:
            assert out == INF
        else:
            break


@pytest.mark.parametrize("kwargs, match", [({"confirm_ticks": 0}, "confirm_ticks"),
                                           ({"gate_m": -1.0}, "gate_m"),
                                           ({"gate_fraction": math.nan}, "gate_fraction")])
def test_settings_validation(kwargs, match):
    with pytest.raises(ValueError, match=match):
        TrackerSettings(**kwargs)
