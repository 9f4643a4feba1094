"""Perception CNN: the paper's layers, exact inference transforms (batch-norm folding, output
coding, ONNX), safe loading with clear errors, training that resumes, the evaluation's
criteria against closed-form answers, and the committed weights on unseen data and in the
closed loop."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from network_helpers import randomise_batch_norm

from hybrid_drive.analysis.perception_eval import (boundary_distance, evaluate_perception,
                                                   free_space_mask, ground_row, line_mask,
                                                   mask_scores)
from hybrid_drive.camera import CameraRig
from hybrid_drive.cli import main
from hybrid_drive.dataset import open_dataset
from hybrid_drive.models.perception_cnn import (COMMITTED_WEIGHTS, CONV_LAYERS, Architecture,
                                                PerceptionError, PerceptionModel, PerceptionNet,
                                                encode_targets, feature_map_size,
                                                fold_batch_norm, load_perception,
                                                network_flops, save_weights)


def _random_net(seed: int = 0, shared: bool = True) -> PerceptionNet:
    torch.manual_seed(seed)
    return randomise_batch_norm(PerceptionNet(Architecture(shared=shared)))


def test_layers_are_the_papers_table():
    net = PerceptionNet(Architecture(batch_norm=False))
    convs = [m for m in net.nets[0].features if isinstance(m, torch.nn.Conv2d)]
    assert [(c.out_channels, c.kernel_size[0], c.stride[0]) for c in convs[:5]] == list(
        CONV_LAYERS)
    assert [c.out_channels for c in convs[:5]] == [24, 36, 48, 64, 128]
    assert not any(isinstance(m, (torch.nn.MaxPool2d, torch.nn.AvgPool2d))
                   for m in net.modules())
    dense = [m.out_features for m in net.nets[0].dense if isinstance(m, torch.nn.Linear)]
    assert dense == [500, 100, 20] and net.nets[0].points.out_features == 5
    assert feature_map_size(320, 240) == (23, 33)  # the paper's "25 x 33 x 128" (see docs)
    size = sum(p.numel() for p in net.parameters())
    assert size < 3_500_000  # a few MB, unlike the 48.6 M weights of a flat 97152 -> 500 layer


def test_flop_count_matches_the_layers_run():
    arch = Architecture()
    net = fold_batch_norm(PerceptionNet(arch))
    macs = []

    def hook(module, inputs, output):
        if isinstance(module, torch.nn.Conv2d):
            macs.append(module.weight.numel() * output.shape[2] * output.shape[3])
        elif isinstance(module, torch.nn.Linear):
            macs.append(module.weight.numel())

    for m in net.modules():
        if isinstance(m, (torch.nn.Conv2d, torch.nn.Linear)):
            m.register_forward_hook(hook)
    with torch.inference_mode():
        net(torch.rand(1, 3, 240, 320), torch.tensor([1]))
    assert network_flops(arch) == pytest.approx(2.0 * sum(macs), rel=1e-12)


@pytest.mark.parametrize("shared", [True, False])
def test_folded_batch_norm_gives_the_same_outputs(shared):
    net = _random_net(1, shared)
    images, views = torch.rand(6, 3, 240, 320), torch.tensor([0, 1, 2, 2, 1, 0])
    with torch.inference_mode():
        want = net(images, views)
        got = fold_batch_norm(net)(images, views)
    assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in fold_batch_norm(net).modules())
    assert torch.allclose(got, want, atol=1e-4, rtol=1e-4)


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(-800, 800), min_size=4, max_size=4), st.floats(120.0, 239.0),
       st.integers(0, 2))
def test_output_coding_round_trips(lanes, p_o, view):
    arch = Architecture()
    net = PerceptionNet(arch)
    x = torch.tensor([lanes + [p_o]], dtype=torch.float64)
    views = torch.tensor([view])
    raw = torch.cat([encode_targets(x, views, arch), torch.zeros(1, 2, dtype=x.dtype)], dim=1)
    back = net.decode(raw.float(), views)[0, :5].double()
    assert torch.allclose(back, x[0], rtol=1e-5, atol=1e-3)


def test_saved_weights_load_back_with_their_outputs(tmp_path):
    net = _random_net(2)
    path = tmp_path / "w.pt"
    save_weights(net, path, {"note": "test"})
    meta = json.loads(path.with_suffix(".json").read_text())
    assert meta["architecture"]["bottleneck"] == 8 and meta["note"] == "test"
    model = load_perception(path, CameraRig())
    images = np.random.default_rng(0).integers(0, 256, (3, 240, 320, 3), dtype=np.uint8)
    want = PerceptionModel(net).outputs(images)
    got = model.outputs(images)
    # float16 storage: lane points within a pixel, logits within 0.05
    assert np.allclose(got[:, :5], want[:, :5], atol=1.0)
    assert np.allclose(got[:, 5:], want[:, 5:], atol=0.05)


def _expect_error(fn, message):
    with pytest.raises(PerceptionError) as info:
        fn()
    assert message in str(info.value)
    assert "\n" not in str(info.value)


def test_loading_errors(tmp_path):
    path = tmp_path / "w.pt"
    _expect_error(lambda: load_perception(path), "not found")
    save_weights(_random_net(), path)
    good = path.read_bytes()
    path.write_bytes(good[: len(good) // 3])
    _expect_error(lambda: load_perception(path), "cannot be read")
    path.write_bytes(good)
    meta = json.loads(path.with_suffix(".json").read_text())
    meta["architecture"]["bottleneck"] = 4
    path.with_suffix(".json").write_text(json.dumps(meta))
    _expect_error(lambda: load_perception(path), "do not fit their architecture")
    path.with_suffix(".json").write_text("{not json")
    _expect_error(lambda: load_perception(path), "not a perception-weights description")
    path.with_suffix(".json").unlink()
    _expect_error(lambda: load_perception(path), "lack their")
    torch.save({"x": 1}, tmp_path / "evil.pt")  # a plain dict of the wrong shape
    save_weights(_random_net(), tmp_path / "ok.pt")
    (tmp_path / "evil.json").write_text((tmp_path / "ok.json").read_text())
    _expect_error(lambda: load_perception(tmp_path / "evil.pt"), "do not fit")
    data = CameraRig().to_dict()
    for view in data.values():
        view["intrinsics"].update(width=640, height=480, cx=319.5, cy=239.5)
    other = CameraRig.from_dict(data)
    _expect_error(lambda: load_perception(tmp_path / "ok.pt", other), "not this camera rig")


def test_images_of_the_wrong_kind_are_refused(tmp_path):
    model = PerceptionModel(_random_net())
    _expect_error(lambda: model.outputs(np.zeros((3, 240, 320, 3), np.float32)), "uint8")
    _expect_error(lambda: model.outputs(np.zeros((3, 120, 160, 3), np.uint8)), "(N, 240, 320")
    _expect_error(lambda: model.perceive_images(np.zeros((2, 240, 320, 3), np.uint8)),
                  "a tick has 3 images")


def test_onnx_export_matches_pytorch(tmp_path):
    from hybrid_drive.models.export import export_onnx, onnx_session

    model = PerceptionModel(_random_net(3))
    out = tmp_path / "p.onnx"
    diff = export_onnx(model, out)
    assert diff <= 1e-4 and out.exists()
    images = np.random.default_rng(1).random((5, 3, 240, 320), dtype=np.float32)
    views = np.array([2, 0, 1, 1, 2])
    got = onnx_session(out).run(None, {"images": images, "views": views})[0]
    with torch.inference_mode():
        want = model.net(torch.from_numpy(images), torch.from_numpy(views)).numpy()
    assert (np.abs(got - want) / np.maximum(1.0, np.abs(want))).max() <= 1e-4


def test_lane_points_near_zero_are_compared_at_the_scale_of_their_decoding():
    from hybrid_drive.models.export import output_difference

    want = np.array([[0.007, 100.0, 200.0, 300.0, 130.0, 2.0, -3.0]])
    got = want.copy()
    got[0, 0] += 1.2e-4  # float32 rounding of raw x 320 + 160
    assert output_difference(got, want) > 1e-4
    assert output_difference(got, want, width=320) < 1e-6
    got[0, 6] += 2e-4  # a logit: floor 1
    assert output_difference(got, want, width=320) == pytest.approx(2e-4 / 3.0)


def test_a_model_on_onnx_runtime_perceives_as_on_pytorch():
    from hybrid_drive.models.export import output_difference, use_onnx_runtime

    model = PerceptionModel(_random_net(3))
    frame = np.random.default_rng(2).integers(0, 256, (3, 240, 320, 3), dtype=np.uint8)
    want = model.outputs(frame)
    assert use_onnx_runtime(model) is model and model.session is not None
    assert output_difference(model.outputs(frame), want) <= 1e-4


# --- the evaluation's criteria -------------------------------------------------------------

def test_mask_scores_closed_form():
    truth = np.zeros((4, 5), bool)
    truth[:, :3] = True          # 12 pixels
    pred = np.zeros((4, 5), bool)
    pred[:, 1:4] = True          # 12 pixels, 8 of them true
    p, r, f1 = mask_scores(pred, truth)
    assert (p, r) == (8 / 12, 8 / 12) and f1 == pytest.approx(2 * 8 / (2 * 8 + 4 + 4))


def test_line_mask_and_boundary_distance_closed_form():
    # vertical lines at columns 100 and 200 from row 120 down: 101 columns x 120 rows
    mask = line_mask(np.array([100.0, 100.0, 200.0, 200.0, 0.0]), 120.0, 240, 320)
    assert mask.sum() == 101 * 120 and mask[120:, 100].all() and not mask[:120].any()
    pred = np.array([90.0, 104.0, 200.0, 200.0, 0.0])
    truth = np.array([100.0, 100.0, 200.0, 200.0, 0.0])
    top = 120.0
    left, right = boundary_distance(pred, truth, top, 240)
    expected = max(abs(90 + 14 * top / 239 - 100), 4.0)
    assert left == pytest.approx(expected) and right == 0.0


def test_exact_labels_reach_the_masks_on_a_straight_road():
    """The free space the exact X implies is the true mask on a straight road (F1 ~ 1)."""
    from hybrid_drive.sim import BUILTIN_SCENARIOS
    from hybrid_drive.sim.labels import exact_labels, free_space_masks
    from hybrid_drive.sim.road import Road
    from hybrid_drive.sim.scene import Scene

    road = Road(BUILTIN_SCENARIOS["lane-keep-straight"].road)
    rig = CameraRig()
    scene = Scene.at(road, 100.0, 0.5 * road.lane_width + 0.2)
    percept = exact_labels(scene, rig)
    masks = free_space_masks(scene, rig).astype(bool)
    for v, camera in enumerate(rig.cameras):
        if percept.lane[v]:
            pm = free_space_mask(percept.x[v], True, bool(percept.obstacle[v]), camera)
            assert mask_scores(pm, masks[v])[2] > 0.99
    assert ground_row(rig.cameras[1], 20.0) == pytest.approx(
        rig.cameras[1].intrinsics.cy + 162.8 * 1.8 / 20.0, abs=0.1)


class _Oracle:
    """A 'network' that answers every image with its exact labels (looked up by content),
    the top points of the frames in ``top_shift`` (frame -> px) moved to the right, and an
    obstacle invented in every obstacle-free view of the frames in ``phantom`` (frame -> its
    range [m])."""

    def __init__(self, recording, top_shift=None, phantom=None):
        self.arch = Architecture.for_rig(recording.rig)
        self.answers = {}
        for f in range(len(recording)):
            x, lane, obstacle = recording.labels(f)
            x = x.copy()
            x[:, [0, 2]] += (top_shift or {}).get(f, 0.0)
            for v, image in enumerate(recording.images(f)):
                seen = obstacle[v]
                if f in (phantom or {}) and not obstacle[v]:
                    x[v, 4] = ground_row(recording.rig.cameras[v], phantom[f])
                    seen = True
                out = np.concatenate([np.nan_to_num(x[v], nan=0.0),
                                      [10.0 if lane[v] else -10.0,
                                       10.0 if seen else -10.0]])
                self.answers[image.tobytes()] = out

    def outputs(self, images, curvature=0.0):
        return np.stack([self.answers[im.tobytes()] for im in images])


def test_evaluation_of_perfect_answers(unseen_frames):
    recording = open_dataset(unseen_frames)
    report, samples = evaluate_perception(recording, _Oracle(recording), progress=False)
    overall = report["overall"]
    assert overall["free_space_f1"] == pytest.approx(overall["free_space_f1_labels"])
    assert overall["boundary_precision_5px"] == 1.0 and overall["boundary_recall_5px"] == 1.0
    assert overall["obstacle_accuracy"] == 1.0
    assert overall["obstacles_measured"] == 0 or overall["obstacle_rel_error_median"] == 0.0
    assert set(report["by_scene_class"]) == {"highway", "moderate_urban", "heavy_urban"}
    assert len(report["by_condition"]) == 7 and len(samples) == 9
    assert samples[0][1].shape == (240, 960, 3)
    # each view and each pose is one row; their boundaries add up to the whole set's
    assert set(report["by_view"]) == {"left", "middle", "right"}
    assert set(report["by_pose"]) <= {"driven", "recovery view"}
    assert set(report["by_road"]) <= {"straight", "left curve", "right curve"}
    for group in ("by_view", "by_pose", "by_road"):
        assert sum(r["boundaries_true"] for r in report[group].values()) == overall[
            "boundaries_true"]
    assert all(r["heading_bias_rad_median"] == 0.0 for r in report["by_road"].values())


def test_false_alarms_are_counted_and_split_by_the_range_they_are_placed_at(unseen_frames):
    recording = open_dataset(unseen_frames)
    phantom = {f: (30.0 if f % 2 else 150.0) for f in range(len(recording)) if f % 3}
    report, _ = evaluate_perception(recording, _Oracle(recording, phantom=phantom),
                                    progress=False, samples_per_class=0)
    clear = near = far = 0
    for f in range(len(recording)):
        _, lane, obstacle = recording.labels(f)
        free = int(np.sum(lane & ~obstacle))
        clear += free
        near += free * (phantom.get(f) == 30.0)
        far += free * (phantom.get(f) == 150.0)
    overall = report["overall"]
    assert near > 0 and far > 0
    assert overall["obstacle_false_alarm_rate"] == pytest.approx((near + far) / clear)
    assert overall["obstacle_false_alarm_rate_near"] == pytest.approx(near / clear)
    # the oracle's logits are +-10: every threshold of the table gives the same shares
    for point in report["obstacle_operating_points"]:
        assert point["false_alarm_rate"] == pytest.approx((near + far) / clear)
        assert point["false_alarm_rate_near"] == pytest.approx(near / clear)


def test_operating_points_trade_detections_for_false_alarms():
    from hybrid_drive.analysis.perception_eval import operating_points

    # (logit, lane reported, placed within range, true obstacle near, no true obstacle)
    scores = [(2.5, True, True, True, False), (0.5, True, True, True, False),
              (-1.5, True, False, True, False), (1.5, False, True, True, False),
              (0.5, True, True, False, True), (1.5, True, False, False, True),
              (-3.0, True, True, False, True), (2.5, True, True, False, False)]
    points = {p["logit"]: p for p in operating_points(scores, (-2.0, 0.0, 2.0))}
    assert [points[t]["detection_near"] for t in (-2.0, 0.0, 2.0)] == [0.75, 0.5, 0.25]
    assert points[-2.0]["false_alarm_rate"] == pytest.approx(2 / 3)
    assert points[0.0]["false_alarm_rate_near"] == pytest.approx(1 / 3)
    assert points[2.0]["false_alarm_rate"] == 0.0


def test_the_evaluation_finds_a_heading_bias_that_only_the_curves_have(unseen_frames):
    from hybrid_drive.analysis.perception_eval import road_class
    from hybrid_drive.geometry import view_geometry

    recording = open_dataset(unseen_frames)
    curved = np.arange(len(recording)) % 2 == 0
    recording.table["curvature"] = np.where(curved, 1 / 250, 0.0)
    shift = {int(f): 8.0 for f in np.flatnonzero(curved)}
    report, _ = evaluate_perception(recording, _Oracle(recording, shift), progress=False,
                                    samples_per_class=0)
    # the same shift read by eq. 5 on each curved frame's middle view
    camera, errors = recording.rig.cameras[1], []
    for f in shift:
        x, lane, _ = recording.labels(f)
        if lane[1]:
            moved = x[1].copy()
            moved[[0, 2]] += 8.0
            true, read = (view_geometry(camera, v, False, 0.0) for v in (x[1], moved))
            errors.append(np.mean([read.heading_left - true.heading_left,
                                   read.heading_right - true.heading_right]))
    roads = report["by_road"]
    assert set(roads) == {"straight", "left curve"} and road_class(-1 / 250) == "right curve"
    assert roads["straight"]["heading_bias_rad_median"] == 0.0
    assert abs(np.median(errors)) > 0.01
    assert roads["left curve"]["heading_bias_rad_median"] == pytest.approx(np.median(errors))
    assert roads["left curve"]["headings"] == len(errors)


# --- training ----------------------------------------------------------------------------

def test_an_interrupted_training_resumes_from_its_checkpoint(unseen_frames, tmp_path,
                                                             monkeypatch):
    from hybrid_drive.models.train_perception import PerceptionTrainSettings, train_perception

    settings = PerceptionTrainSettings(epochs=2, patience=5, batch_size=32,
                                       validation_fraction=0.2, precision="bf16")
    out = tmp_path / "p.pt"
    ckpt = tmp_path / "p.pt.ckpt"
    original = torch.optim.Adam.step

    def interrupt_in_epoch_two(self, *args, **kwargs):
        if ckpt.exists():
            raise KeyboardInterrupt
        return original(self, *args, **kwargs)

    monkeypatch.setattr(torch.optim.Adam, "step", interrupt_in_epoch_two)
    with pytest.raises(KeyboardInterrupt):
        train_perception(unseen_frames, out, settings, progress=False)
    first = torch.load(ckpt, weights_only=True)["history"]
    assert len(first) == 1 and not out.exists()
    monkeypatch.setattr(torch.optim.Adam, "step", original)
    report = train_perception(unseen_frames, out, settings, resume=True, progress=False)
    assert [h["epoch"] for h in report["history"]] == [1, 2]
    assert report["history"][0] == first[0]
    assert out.exists() and not ckpt.exists()
    meta = json.loads(out.with_suffix(".json").read_text())
    assert meta["settings"]["epochs"] == 2 and meta["architecture"]["shared"] is True
    assert meta["precision"] == "bf16"  # the forward pass; the saved network is float
    model = load_perception(out, CameraRig())
    assert all(p.dtype == torch.float32 for p in model.net.parameters())


def test_training_refuses_bad_settings():
    from hybrid_drive.models.train_perception import PerceptionTrainSettings

    for bad in ({"epochs": 0}, {"learning_rate": -1.0}, {"viewpoint_p": 1.5},
                {"max_minutes": 0.0}, {"precision": "fp16"}):
        with pytest.raises(ValueError):
            PerceptionTrainSettings(**bad)


def test_precision_auto_resolves_to_a_supported_one():
    from hybrid_drive.models.train_perception import resolve_precision

    assert resolve_precision("fp32") == "fp32" and resolve_precision("bf16") == "bf16"
    assert resolve_precision("auto") in ("bf16", "fp32")


# --- the command line --------------------------------------------------------------------

def _one_line_error(capsys, argv, message):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1 and "Traceback" not in err


def test_bad_input_on_the_command_line(tmp_path, capsys, unseen_frames):
    (tmp_path / "empty").mkdir()
    _one_line_error(capsys, ["train", "perception", "--data", str(tmp_path / "empty"), "--out",
                             str(tmp_path / "w.pt")], "")
    assert not (tmp_path / "w.pt").exists()
    _one_line_error(capsys, ["train", "perception", "--data", str(unseen_frames), "--out",
                             str(tmp_path / "w.bin")], "must end in .pt")
    _one_line_error(capsys, ["evaluate", "perception", "--data", str(unseen_frames), "--weights",
                             str(tmp_path / "none.pt")], "not found")
    _one_line_error(capsys, ["export", "--weights", str(tmp_path / "none.pt"), "--out",
                             str(tmp_path / "p.onnx")], "not found")
    _one_line_error(capsys, ["export", "--out", str(tmp_path / "p.txt")], "must end in .onnx")
    _one_line_error(capsys, ["simulate", "--scenario", "paper-a", "--controller", "driver",
                             "--perception", "cnn", "--weights", str(tmp_path / "none.pt")],
                    "not found")
    _one_line_error(capsys, ["simulate", "--scenario", "paper-a", "--controller", "driver",
                             "--condition", "night"], "applies to --perception cnn only")
    _one_line_error(capsys, ["simulate", "--scenario", "paper-a", "--controller", "driver",
                             "--cnn-precision", "bf16"], "applies to --perception cnn only")


# --- the committed weights ---------------------------------------------------------------

needs_weights = pytest.mark.skipif(not COMMITTED_WEIGHTS["paper"].exists(),
                                   reason="no committed weights of the paper's network")


@needs_weights
def test_committed_weights_on_unseen_data(unseen_frames, tmp_path, capsys):
    """A freshly generated set (a seed the training never saw), 42 frames: the committed
    weights' held-out figures (docs/perception.md, 1050 frames: free-space F1 0.93, boundary
    precision at 10 px 0.65, obstacle accuracy 0.73) with a margin, so that broken or swapped
    weights fail. They are below the issue's targets; see docs/perception.md."""
    assert main(["evaluate", "perception", "--data", str(unseen_frames), "--arch", "paper",
                 "--precision", "fp32", "--out", str(tmp_path / "ev"), "--quiet"]) == 0
    report = json.loads((tmp_path / "ev" / "perception.json").read_text())
    overall = report["overall"]
    assert overall["free_space_f1"] > 0.8
    assert overall["boundary_precision_10px"] > 0.2
    assert overall["obstacle_accuracy"] > 0.5
    assert (tmp_path / "ev" / "perception.md").read_text().count("| highway |") == 3
    assert (tmp_path / "ev" / "obstacle_errors.png").stat().st_size > 1000
    assert "Free space" in capsys.readouterr().out


@needs_weights
def test_the_bfloat16_forward_pass_reads_images_as_the_float32_one(unseen_frames):
    recording = open_dataset(unseen_frames)
    model = load_perception(None, recording.rig, arch="paper")
    images = np.concatenate([recording.images(f) for f in range(6)])
    want = model.outputs(images)
    model.precision = "bf16"
    got = model.outputs(images)
    assert got.dtype == np.float32
    lanes = np.abs(got[:, :4] - want[:, :4])
    assert np.median(lanes) < 1.0 and lanes.max() < 6.0  # px; the network's error is ~10 px
    assert np.mean((got[:, 5:] > 0) == (want[:, 5:] > 0)) > 0.9
    with pytest.raises(PerceptionError, match="precision"):
        model.precision = "fp16"


@needs_weights
def test_cnn_mode_reads_the_rendered_cameras():
    from hybrid_drive.config import RunConfig
    from hybrid_drive.registry import make_perception
    from hybrid_drive.sim import BUILTIN_SCENARIOS
    from hybrid_drive.sim.road import Road
    from hybrid_drive.sim.scene import Scene

    perception = make_perception("cnn", RunConfig().with_values({"cnn.arch": "paper"}))
    perception.reset(3)
    road = Road(BUILTIN_SCENARIOS["lane-keep-straight"].road)
    scene = Scene.at(road, 80.0, 0.5 * road.lane_width)
    percept = perception.perceive(scene)
    twin = make_perception("cnn", RunConfig().with_values({"cnn.arch": "paper"}))
    twin.reset(3)
    images = twin.render(scene)
    assert images.shape == (3, 240, 320, 3) and images.dtype == np.uint8
    again = twin.model.perceive_images(images)
    assert np.array_equal(percept.lane, again.lane)
    assert np.allclose(percept.x, again.x, equal_nan=True)
    assert percept.lane[1]  # the ego lane is always there


@needs_weights
def test_closed_loop_on_cnn_perception():
    """The driver on the network's perception (rendered every tick) through the lane filter:
    the loop runs and the perceived offset follows the truth to the network's accuracy (the
    committed weights: 0.06 m RMS on lane-keep-straight, docs/decisions.md)."""
    import dataclasses

    from hybrid_drive.registry import make_controller
    from hybrid_drive.estimators import LaneFilterSettings, LaneKalmanFilter
    from hybrid_drive.models.perception_cnn import validation_pixel_sigma
    from hybrid_drive.config import RunConfig
    from hybrid_drive.registry import make_perception
    from hybrid_drive.sim import BUILTIN_SCENARIOS, simulate
    from hybrid_drive.sim.vehicle import VehicleParams

    vp = VehicleParams()
    perception = make_perception("cnn", RunConfig().with_values({"cnn.arch": "paper"}))
    sigma = validation_pixel_sigma(perception.model)
    assert 1.0 < sigma < 50.0  # recorded by the training, used as the filter's pixel noise
    kf = LaneKalmanFilter(perception.rig, vp.wheelbase_m, vp.cg_to_rear_m,
                          LaneFilterSettings(pixel_sigma_px=sigma))
    scenario = dataclasses.replace(BUILTIN_SCENARIOS["lane-keep-straight"], duration_s=6.0)
    result = simulate(scenario, make_controller("driver"), seed=0, perception=perception,
                      estimator=kf)
    assert result.collisions == 0 and len(result.log["t"]) == 121  # 0 to 6 s at 20 Hz
    error = np.asarray(result.log["offset_perceived"]) - np.asarray(result.log["offset_true"])
    assert np.isfinite(error).mean() > 0.9
    assert np.nanmedian(np.abs(error)) < 0.3


def test_pooled_data_sets_load_into_one_array(unseen_frames):
    """Two data sets' frames load one after another, as each alone, into one array: the
    images are not held twice while they are joined (tracemalloc sees numpy's buffers)."""
    import dataclasses
    import tracemalloc

    from hybrid_drive.models.train_perception import load_images

    recording = open_dataset(unseen_frames)
    first, second = np.arange(0, 21), np.arange(21, 42)
    alone = [load_images([(recording, f)], progress=False, stride=2) for f in (first, second)]
    tracemalloc.start()
    try:
        pooled = load_images([(recording, first), (recording, second)], progress=False,
                             stride=2)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    for field in (f.name for f in dataclasses.fields(pooled)):
        np.testing.assert_array_equal(getattr(pooled, field), np.concatenate(
            [getattr(part, field) for part in alone]))
    assert peak < 1.5 * pooled.images.nbytes
