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


def test_delete_ticks_trusted_clear_readings_end_an_obstacle_and_fewer_do_not():
    """Missed detections of a confirmed obstacle dead-reckon it as stopped; ``delete_ticks``
    clear frames in a row end it."""
    n = TrackerSettings().delete_ticks
    tracker = ObstacleTracker()
    for k in range(5):
        gap = _ego(tracker, 30.0 - V * DT * k)
    out = [_ego(tracker, INF) for _ in range(n)]
    assert out[:-1] == pytest.approx([gap - V * DT * k for k in range(1, n)])
    assert out[-1] == INF


@settings(max_examples=100, deadline=None)
@given(st.lists(st.booleans(), min_size=20, max_size=80))
def test_a_car_beside_missed_in_fewer_than_delete_ticks_frames_in_a_row_stays(seen):
    """A stopped car alongside (gap about 1 m), detected in some frames only: unless
    ``delete_ticks`` frames in a row miss it, the lane stays blocked (never ``inf``)."""
    s = TrackerSettings()
    tracker = ObstacleTracker(s)
    for _ in range(s.confirm_ticks):
        tracker.step((INF, INF, 1.0), ALL, ALL, 0.0)
    run = 0
    for hit in seen:
        run = 0 if hit else run + 1
        o_r = tracker.step((INF, INF, 1.0 if hit else INF), ALL, ALL, V * DT)[2]
        assert (o_r == INF) == (run >= s.delete_ticks)
        if run >= s.delete_ticks:
            break


def test_tracks_move_one_view_over_with_a_lane_crossing():
    """The car ahead becomes the car on the right when the car crosses into the left lane,
    and the left lane's car the one ahead; back again on the crossing to the right."""
    tracker = ObstacleTracker()
    for k in range(TrackerSettings().confirm_ticks):
        out = tracker.step((40.0, 20.0, INF), ALL, ALL, 0.0)
    assert out == (40.0, 20.0, INF)
    tracker.shift(1)
    assert tracker.step((INF, 40.0, 20.0), ALL, ALL, 0.0) == (INF, 40.0, 20.0)
    tracker.shift(-1)
    assert tracker.step((40.0, 20.0, INF), ALL, ALL, 0.0) == (40.0, 20.0, INF)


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
                                           ({"gate_fraction": math.nan}, "gate_fraction"),
                                           ({"delete_ticks": 0}, "delete_ticks")])
def test_settings_validation(kwargs, match):
    with pytest.raises(ValueError, match=match):
        TrackerSettings(**kwargs)
