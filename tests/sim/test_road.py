"""Road geometry against closed-form circles and Frenet round trips."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hybrid_drive.sim.road import Road, RoadSpec, Segment

CURVY = Road(RoadSpec(lanes=3, lane_width_m=3.5, segments=(
    Segment("straight", 100.0), Segment("clothoid", 60.0), Segment("arc", 300.0, 1 / 250),
    Segment("clothoid", 60.0), Segment("arc", 200.0, -1 / 400), Segment("straight", 80.0))))


def test_arc_matches_the_closed_form_circle():
    radius = 250.0
    road = Road(RoadSpec(segments=(Segment("arc", 1000.0, 1 / radius),)))
    s = np.array([0.0, 123.4, 500.0, 999.75])
    x, y = road.to_cartesian(s, 0.0)
    assert np.allclose(x, radius * np.sin(s / radius), atol=1e-5)
    assert np.allclose(y, radius * (1 - np.cos(s / radius)), atol=1e-5)
    # a point d to the left of an arc turning left lies on the circle of radius R - d
    x, y = road.to_cartesian(s, 3.0)
    assert np.allclose(np.hypot(x, y - radius), radius - 3.0, atol=1e-4)


def test_clothoid_curvature_is_linear_and_heading_continuous():
    k = CURVY.curvature_at(np.array([100.0, 130.0, 160.0]))
    assert np.allclose(k, [0.0, 0.5 / 250, 1 / 250])
    h = CURVY.heading_at(np.linspace(0, CURVY.length, 5000))
    assert np.max(np.abs(np.diff(h))) < 0.25 / 250 * 1.01


@settings(max_examples=200, deadline=None)
@given(s=st.floats(0.0, 800.0), d=st.floats(-2.0, 12.0))
def test_frenet_round_trip(s, d):
    x, y = CURVY.to_cartesian(s, d)
    s2, d2, _, i = CURVY.to_frenet(float(x), float(y))
    assert s2 == pytest.approx(s, abs=1e-3)
    assert d2 == pytest.approx(d, abs=1e-3)
    # the warm-started local search is as accurate from a nearby hint
    s3, d3, _, _ = CURVY.to_frenet(float(x), float(y), hint=max(0, i - 40))
    assert (s3, d3) == pytest.approx((s, d), abs=1e-3)


def test_lanes_and_markings():
    road = Road(RoadSpec(lanes=3, lane_width_m=4.0))
    assert road.markings == ("solid", "dashed", "dashed", "solid")
    assert road.lane_centre_d(1) == 6.0
    assert [road.lane_of(d) for d in (-0.1, 0.0, 3.99, 4.0, 11.9, 12.5)] == [-1, 0, 0, 1, 2, 3]


@pytest.mark.parametrize("kwargs, match", [
    ({"lanes": 0}, "lanes"),
    ({"lane_width_m": -3.5}, "lane_width_m"),
    ({"segments": ()}, "at least one segment"),
    ({"markings": ("solid",)}, "markings"),
])
def test_bad_road_specs(kwargs, match):
    with pytest.raises(ValueError, match=match):
        RoadSpec(**kwargs)


@pytest.mark.parametrize("args, match", [
    (("spiral", 10.0), "kind"), (("straight", 0.0), "length_m"), (("arc", 10.0, 0.0), "arc"),
    (("arc", 10.0, 1.0), "radius"),
])
def test_bad_segments(args, match):
    with pytest.raises(ValueError, match=match):
        Segment(*args)


def test_any_positive_width_works():
    road = Road(RoadSpec(lanes=2, lane_width_m=math.pi))
    assert road.lane_of(math.pi * 1.5) == 1
