"""Viewpoint transformation (sec. V-A-1) against the renderer's own image of the new pose."""

from dataclasses import replace

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hybrid_drive.augment import (displaced_camera, nearest_camera, transform_labels,
                                  viewpoint_homography, viewpoint_transform)
from hybrid_drive.camera import CameraRig
from hybrid_drive.sim.labels import exact_labels, ground_polygon
from hybrid_drive.sim.render import Renderer
from hybrid_drive.sim.road import Road, RoadSpec, Segment
from hybrid_drive.sim.scene import Scene, SceneVehicle
from hybrid_drive.sim.scenery import make_scenery

RIG = CameraRig()
ROAD = Road(RoadSpec(lanes=3, lane_width_m=3.5,
                     segments=(Segment("straight", 100.0), Segment("arc", 500.0, 1 / 300))))
SCENE = Scene.at(ROAD, 60.0, 5.25, 0.0, (SceneVehicle(100.0, 5.25, lane=1),))


def test_same_camera_is_the_identity():
    assert np.allclose(viewpoint_homography(RIG.middle, RIG.middle), np.eye(3), atol=1e-12)


@settings(max_examples=40, deadline=None)
@given(lateral=st.floats(-1.2, 1.2), yaw=st.floats(-0.15, 0.15), view=st.integers(0, 2))
def test_transformed_labels_equal_the_exact_labels_of_the_new_pose(lateral, yaw, view):
    percept = exact_labels(SCENE, RIG)
    target = displaced_camera(RIG.cameras[view], lateral, yaw)
    x = transform_labels(percept.x[view], bool(percept.obstacle[view]), RIG.cameras[view], target)
    cams = list(RIG.cameras)
    cams[view] = target
    exact = exact_labels(SCENE, CameraRig(*cams))
    assert np.allclose(x, exact.x[view], atol=1e-6)


@pytest.mark.parametrize("lateral, yaw", [(0.5, 0.0), (-0.8, 0.05), (0.3, -0.1)])
def test_synthesised_view_agrees_with_the_rendered_view_on_the_road(lateral, yaw):
    """docs/cameras-and-data.md: 97-99 % of road pixels within 10 grey levels (edges of
    markings differ)."""
    scenery = make_scenery(ROAD, "highway", "clear", np.random.default_rng(0), traffic=False)
    images = Renderer(RIG, scenery, noise_sigma=0.0).render(SCENE, np.random.default_rng(1))
    target = displaced_camera(RIG.middle, lateral, yaw)
    k = nearest_camera(RIG, target)
    percept = exact_labels(SCENE, RIG)
    warped, x, valid = viewpoint_transform(images[k], percept.x[k], bool(percept.obstacle[k]),
                                           RIG.cameras[k], target)
    rig_t = replace(RIG, middle=target)
    own = Renderer(rig_t, scenery, noise_sigma=0.0).render(SCENE, np.random.default_rng(1))[1]
    road = np.zeros((240, 320), np.uint8)
    cv2.fillPoly(road, [ground_polygon(SCENE, target, SCENE.s, SCENE.s + 200.0, -0.3, 10.8)],
                 1, cv2.LINE_8, 4)
    road[:125] = 0  # the road surface well below the horizon
    region = road.astype(bool) & valid
    diff = np.abs(warped.astype(int) - own.astype(int)).max(axis=2)[region]
    assert region.sum() > 20000
    assert (diff <= 10).mean() > 0.95
    assert np.allclose(x, exact_labels(SCENE, rig_t).x[1], atol=1e-6)


def test_nearest_camera():
    assert nearest_camera(RIG, displaced_camera(RIG.left, 0.2, 0.02)) == 0
    assert nearest_camera(RIG, displaced_camera(RIG.middle, 0.3, -0.02)) == 1
