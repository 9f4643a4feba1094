"""Exact labels sit on the rendered markings; the renderer is deterministic and covers the
paper's scene classes and conditions."""

import numpy as np
import pytest

from hybrid_drive.camera import CameraRig
from hybrid_drive.sim.labels import exact_labels, free_space_masks
from hybrid_drive.sim.render import Renderer
from hybrid_drive.sim.road import Road, RoadSpec, Segment
from hybrid_drive.sim.scene import Scene, SceneVehicle
from hybrid_drive.sim.scenery import CONDITIONS, SCENE_CLASSES, make_scenery

RIG = CameraRig()


def _solid_road(segments=(Segment("straight", 600.0),)):
    return Road(RoadSpec(lanes=3, lane_width_m=3.5, segments=segments,
                         markings=("solid",) * 4))


@pytest.mark.parametrize("heading", [-0.05, 0.0, 0.07])
def test_boundary_labels_sit_on_the_painted_markings(heading):
    road = _solid_road()
    scenery = make_scenery(road, "highway", "clear", np.random.default_rng(0), traffic=False)
    scene = Scene.at(road, 100.0, 5.0, heading)
    images = Renderer(RIG, scenery, noise_sigma=0.0).render(scene, np.random.default_rng(0))
    x = exact_labels(scene, RIG).x
    grey = images.mean(axis=3)
    for view in range(3):
        for top, bottom in ((0, 1), (2, 3)):
            hits = []
            for row in range(150, 240, 6):
                col = x[view, top] + (x[view, bottom] - x[view, top]) * row / 239.0
                if 0 <= col < 320:
                    hits.append(grey[view, row, int(round(col))] > 180)  # paint, not asphalt
            assert hits and np.mean(hits) > 0.9, (view, top)


def test_free_space_ends_at_the_obstacle_and_follows_the_lane():
    road = _solid_road()
    scene = Scene.at(road, 100.0, 5.25, 0.0, (SceneVehicle(140.0, 5.25, lane=1),))
    percept = exact_labels(scene, RIG)
    masks = free_space_masks(scene, RIG)
    middle = masks[1]
    rows = np.flatnonzero(middle.any(axis=1))
    assert rows.max() == 239
    assert rows.min() == pytest.approx(percept.x[1, 4], abs=1.0)  # up to the contact row
    x = percept.x[1]
    for row in (200, 239):
        cols = np.flatnonzero(middle[row])
        left = x[0] + (x[1] - x[0]) * row / 239.0
        right = x[2] + (x[3] - x[2]) * row / 239.0
        assert cols.min() == pytest.approx(left, abs=1.0)
        assert cols.max() == pytest.approx(right, abs=1.0)
    assert percept.obstacle.tolist() == [False, True, False]
    assert percept.x[0, 4] == pytest.approx(RIG.left.horizon_row)  # "no obstacle" = horizon


def test_a_car_beside_ours_is_not_seen_and_a_missing_lane_is_flagged():
    road = _solid_road()
    scene = Scene.at(road, 100.0, 1.75, 0.0, (SceneVehicle(100.0, 5.25, lane=1),))
    percept = exact_labels(scene, RIG)
    assert percept.lane.tolist() == [True, True, False]  # lane 0 has no lane to its right
    assert not percept.obstacle[0]
    assert np.isnan(percept.x[2]).all()


def test_rendering_is_deterministic_for_a_seed():
    road = _solid_road()
    scenery = make_scenery(road, "heavy_urban", "rain", np.random.default_rng(3))
    scene = Scene.at(road, 80.0, 5.0, 0.02, scenery.traffic)
    a = Renderer(RIG, scenery).render(scene, np.random.default_rng(7))
    b = Renderer(RIG, scenery).render(scene, np.random.default_rng(7))
    c = Renderer(RIG, scenery).render(scene, np.random.default_rng(8))
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


def test_every_scene_class_and_condition_renders_and_looks_different():
    road = _solid_road((Segment("straight", 100.0), Segment("arc", 500.0, 1 / 300)))
    means = {}
    for scene_class in SCENE_CLASSES:
        for condition in CONDITIONS:
            scenery = make_scenery(road, scene_class, condition, np.random.default_rng(1))
            scene = Scene.at(road, 90.0, 5.0, 0.0, scenery.traffic)
            images = Renderer(RIG, scenery).render(scene, np.random.default_rng(1))
            assert images.shape == (3, 240, 320, 3) and images.dtype == np.uint8
            means[scene_class, condition] = images.mean()
    for scene_class in SCENE_CLASSES:
        assert means[scene_class, "night"] < 0.5 * means[scene_class, "clear"]
        assert means[scene_class, "fog"] > means[scene_class, "clear"]
    assert len({round(m, 1) for m in means.values()}) == len(means)


def test_unknown_scene_class_or_condition():
    road = _solid_road()
    with pytest.raises(ValueError, match="scene class"):
        make_scenery(road, "desert", "clear", np.random.default_rng(0))
    with pytest.raises(ValueError, match="condition"):
        make_scenery(road, "highway", "hail", np.random.default_rng(0))
