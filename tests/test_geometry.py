"""The paper's eq. 2-6: labels projected from a known pose give back that pose."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hybrid_drive.camera import Camera, CameraRig, Extrinsics
from hybrid_drive.geometry import (basic_cognitive_map, ground_point, line_distance_angle,
                                   obstacle_depth)
from hybrid_drive.sim.labels import exact_labels
from hybrid_drive.sim.perception import lane_view
from hybrid_drive.sim.road import Road, RoadSpec, Segment
from hybrid_drive.sim.scene import Scene, SceneVehicle

FRONT = 2.14  # centre of gravity to the front bumper of the default car [m]


def test_eq2_and_eq6_are_the_inverse_of_the_pinhole_projection():
    cam = Camera()
    point = np.array([cam.extrinsics.x_m + 30.0, -2.0, 0.0])
    u, v, _ = cam.project(point)
    x, z = ground_point(cam, u, v)
    assert x == pytest.approx(2.0) and z == pytest.approx(30.0)  # X to the right
    assert obstacle_depth(cam, v) == pytest.approx(30.0)
    assert obstacle_depth(cam, cam.horizon_row) == math.inf


def test_eq4_is_the_absolute_value_of_the_signed_distance():
    xm, zm, xb, zb = 1.0, 5.0, 3.0, 25.0
    d, angle = line_distance_angle(xm, zm, xb, zb)
    paper = abs(xm * zb - xb * zm) / math.hypot(xb - xm, zb - zm)
    assert abs(d) == pytest.approx(paper)
    assert angle == pytest.approx(math.atan((xb - xm) / (zb - zm)))  # eq. 5
    assert d < 0  # the line lies to the right


def _vehicles(road, s, lanes_and_distances):
    return tuple(SceneVehicle(s + dist, road.lane_centre_d(lane), lane=lane)
                 for lane, dist in lanes_and_distances)


@settings(max_examples=60, deadline=None)
@given(lanes=st.integers(2, 4), width=st.floats(3.0, 4.5), lane=st.integers(0, 3),
       offset=st.floats(-0.45, 0.45), heading=st.floats(-0.2, 0.2),
       dists=st.lists(st.floats(12.0, 150.0), min_size=3, max_size=3),
       pitch=st.sampled_from([0.0, 0.03]))
def test_straight_road_round_trip(lanes, width, lane, offset, heading, dists, pitch):
    lane = min(lane, lanes - 1)
    road = Road(RoadSpec(lanes=lanes, lane_width_m=width))
    rig = CameraRig() if pitch == 0 else CameraRig(
        *(Camera(c.intrinsics, Extrinsics(**{**vars(c.extrinsics), "pitch_rad": pitch}))
          for c in CameraRig().cameras))
    d = road.lane_centre_d(lane) + offset * width
    s = 100.0
    vehicles = _vehicles(road, s, [(k, dist) for k, dist in zip(range(lanes), dists)])
    view = basic_cognitive_map(exact_labels(Scene.at(road, s, d, heading, vehicles), rig),
                               rig, FRONT)
    ref = lane_view(road, s, d, heading, FRONT, FRONT, vehicles)
    for name in ("d_m_left", "d_m_right", "d_l_left", "d_l_right", "d_r_left", "d_r_right"):
        a, b = getattr(view, name), getattr(ref, name)
        assert (math.isnan(a) and math.isnan(b)) or a == pytest.approx(b, abs=1e-6), name
    assert view.heading == pytest.approx(heading, abs=1e-9)
    for name in ("o_c", "o_l", "o_r"):
        assert getattr(view, name) == pytest.approx(getattr(ref, name), abs=1e-6), name


@pytest.mark.parametrize("radius", [250.0, -400.0])
def test_curved_road_offsets_and_heading_stay_exact(radius):
    """Labels are the boundaries' tangents at the car, so eq. 4-5 hold on curves too."""
    road = Road(RoadSpec(lanes=3, lane_width_m=3.5, segments=(Segment("arc", 600.0, 1 / radius),)))
    rig = CameraRig()
    for d in (4.2, 5.25, 6.3):
        for heading in (-0.08, 0.0, 0.08):
            view = basic_cognitive_map(exact_labels(Scene.at(road, 200.0, d, heading), rig),
                                       rig, FRONT)
            ref = lane_view(road, 200.0, d, heading, FRONT, FRONT, [])
            assert view.d_m_left == pytest.approx(ref.d_m_left, abs=1e-6)
            assert view.d_r_right == pytest.approx(ref.d_r_right, abs=1e-6)
            assert view.heading == pytest.approx(heading, abs=1e-9)


def test_curved_road_obstacle_distance_error_is_as_documented():
    """docs/cameras-and-data.md: on R = 250 m the middle camera's gap error is below 0.1 m
    at 20 m, 0.8 m at 50 m (flat-ground straight-lane geometry of eq. 6 against the arc length
    along the lane)."""
    radius = 250.0
    road = Road(RoadSpec(lanes=3, lane_width_m=3.5, segments=(Segment("arc", 600.0, 1 / radius),)))
    rig = CameraRig()
    for dist, bound in ((20.0, 0.1), (50.0, 0.8)):
        for heading in (-0.08, 0.0, 0.08):
            scene = Scene.at(road, 200.0, 5.25, heading, _vehicles(road, 200.0, [(1, dist)]))
            view = basic_cognitive_map(exact_labels(scene, rig), rig, FRONT)
            along_lane = (dist - 2.25) * (1 - road.lane_centre_d(1) / radius) - FRONT
            assert abs(view.o_c - along_lane) < bound
