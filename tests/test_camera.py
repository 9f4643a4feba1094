"""The camera rig: intrinsics from the paper's field of view, projection, calibration files."""

import json
import math

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hybrid_drive.camera import Camera, CameraRig, Extrinsics, Intrinsics


def test_focal_length_from_the_papers_field_of_view():
    k = Intrinsics()
    assert k.f == pytest.approx(162.8, abs=0.05)  # 160 / tan(44.5 deg): the paper's 89.0 deg
    hfov, vfov = k.fov_deg
    assert hfov == pytest.approx(89.0)
    assert vfov == pytest.approx(72.8, abs=0.05)  # square pixels; the paper states 73.8


def _rigid(camera: Camera):
    origin = camera.vehicle_to_camera(np.zeros(3))
    rot = np.column_stack([camera.vehicle_to_camera(e) - origin for e in np.eye(3)])
    return rot, origin


@settings(max_examples=40, deadline=None)
@given(y=st.floats(-1.0, 1.0), yaw=st.floats(-0.5, 0.5), pitch=st.floats(-0.2, 0.2),
       h=st.floats(0.5, 3.0), px=st.floats(3.0, 80.0), py=st.floats(-15.0, 15.0),
       pz=st.floats(0.0, 3.0))
def test_projection_matches_opencv(y, yaw, pitch, h, px, py, pz):
    cam = Camera(Intrinsics(), Extrinsics(x_m=0.4, y_m=y, height_m=h, yaw_rad=yaw,
                                          pitch_rad=pitch))
    point = np.array([px, py, pz])
    u, v, depth = cam.project(point)
    if depth <= 0.1:
        return
    rot, t = _rigid(cam)
    assert np.allclose(rot @ rot.T, np.eye(3), atol=1e-12)  # a rotation
    rvec, _ = cv2.Rodrigues(rot)
    ref, _ = cv2.projectPoints(point[None, :], rvec, t, cam.intrinsics.matrix, None)
    assert np.allclose([u, v], ref.ravel(), atol=1e-6)


def test_rows_below_the_horizon_see_the_ground_at_the_closed_form_depth():
    cam = Camera()
    k, h = cam.intrinsics, cam.extrinsics.height_m
    for row in (125.0, 180.0, 239.0):
        depth = cam.ground_depth_of_row(row)
        assert depth == pytest.approx(k.f * h / (row - k.cy))
        _, v, _ = cam.project(np.array([cam.extrinsics.x_m + depth, 0.0, 0.0]))
        assert v == pytest.approx(row)
    assert cam.ground_depth_of_row(k.cy - 1) == math.inf


def test_calibration_round_trip(tmp_path):
    rig = CameraRig(middle=Camera(extrinsics=Extrinsics(height_m=1.6, pitch_rad=0.02)))
    path = tmp_path / "calibration.json"
    rig.save(path)
    assert CameraRig.load(path) == rig


@pytest.mark.parametrize("patch, message", [
    ({"extrinsics": {"height_m": -1.0}}, "height_m"),
    ({"intrinsics": {"f": 0.0}}, "focal length"),
    ({"intrinsics": {"cx": 500.0}}, "cx must lie inside the image"),
    ({"extrinsics": {"pitch_rad": 1.0}}, "pitch_rad"),
    ({"intrinsics": {"width": 320.5}}, "width"),
    ({"extrinsics": {"roll": 0.1}}, "malformed"),
])
def test_calibration_that_makes_no_sense_is_refused(tmp_path, patch, message):
    data = CameraRig().to_dict()
    for part, values in patch.items():
        data["middle"][part].update(values)
    path = tmp_path / "calibration.json"
    path.write_text(json.dumps(data))
    with pytest.raises(ValueError, match=message):
        CameraRig.load(path)


def test_calibration_must_name_three_cameras(tmp_path):
    with pytest.raises(ValueError, match="lacks the camera"):
        CameraRig.from_dict({"left": {}, "middle": {}})
    path = tmp_path / "c.json"
    path.write_text("{not json")
    with pytest.raises(ValueError, match="not valid JSON"):
        CameraRig.load(path)
