"""The row-anchor perception network: exact read-out and line fit against closed-form lines,
exact inference transforms (batch-norm folding, ONNX), its confidence, a tiny training whose
loss falls, safe loading, and the committed weights on frames of a seed the training never saw.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from network_helpers import randomise_batch_norm

from hybrid_drive.camera import CameraRig
from hybrid_drive.cli import main
from hybrid_drive.dataset import open_dataset
from hybrid_drive.models.perception_cnn import (COMMITTED_WEIGHTS, Architecture, PerceptionError,
                                                PerceptionModel, build_network, fold_batch_norm,
                                                load_perception, network_flops, save_weights)
from hybrid_drive.models.row_anchor_cnn import (COLUMN_BINS, RowAnchorNet, anchor_targets,
                                                row_anchor_loss)

ARCH = Architecture(kind="rows")
H, W = ARCH.height, ARCH.width


def _random_net(seed: int = 0) -> RowAnchorNet:
    torch.manual_seed(seed)
    return randomise_batch_norm(build_network(ARCH))


def _peaked_heads(net: RowAnchorNet, x: np.ndarray, obstacle_row: float) -> dict:
    """Heads whose distributions are Gaussians about X's lines and the obstacle row."""
    target, inside = anchor_targets(torch.tensor(x[None], dtype=torch.float32),
                                    torch.tensor([True]), net.rows, W, H)
    lanes = -0.5 * ((net.columns - target[..., None]) / 1.5) ** 2
    absent = torch.where(inside, -50.0, 50.0)[..., None]
    rows = -0.5 * ((net.obstacle_rows - obstacle_row) / 1.0) ** 2
    return {"lanes": torch.cat([lanes, absent], dim=-1), "obstacle": rows[None],
            "presence": torch.tensor([[5.0, 5.0]])}


@settings(max_examples=40, deadline=None)
@given(u=st.floats(130.0, 190.0), left=st.floats(-1.0, -0.2), right=st.floats(0.2, 1.0),
       row=st.floats(125.0, 235.0))
def test_the_read_out_and_line_fit_recover_lines_through_the_vanishing_point(u, left, right,
                                                                             row):
    """Lines through (u, horizon) with slopes ``left`` / ``right`` [px per row], inside the
    image at every anchor row: the local soft-argmax and the joint fit give X back to a
    fraction of a pixel, and the contact row."""
    net = build_network(ARCH)
    h = ARCH.horizon_rows[1]
    x = np.array([u - left * h, u + left * (H - 1 - h), u - right * h, u + right * (H - 1 - h),
                  row])
    out = net.decode(_peaked_heads(net, x, row), torch.tensor([1]))[0].numpy()
    assert out[:4] == pytest.approx(x[:4], abs=0.5)
    assert out[4] == pytest.approx(row, abs=0.05)
    assert out[5] > 0  # enough confident anchors on two lines through one point


PAINT = Architecture.for_rig(CameraRig(), kind="rows", anchors="paint")


def _curve_columns(camera, rows: np.ndarray, d: float, heading: float,
                   kappa: float) -> np.ndarray:
    """Columns [px] at ``rows`` of the ground curve y = d + tan(heading) x + kappa x^2 / 2
    (vehicle frame), by the camera's own projection of densely sampled points."""
    xs = np.linspace(1.0, 150.0, 30000)
    u, r, z = camera.project(np.stack([xs, d + np.tan(heading) * xs + 0.5 * kappa * xs ** 2,
                                       np.zeros_like(xs)], axis=-1))
    ahead = z > 0
    order = np.argsort(r[ahead])
    return np.interp(rows, r[ahead][order], u[ahead][order])


def _tangent_labels(camera, d_left: float, d_right: float, heading: float) -> np.ndarray:
    """X of the straight ground lines y = d + tan(heading) x: their image lines' columns at
    rows 0 and H - 1 (p_lt, p_lb, p_rt, p_rb; p_o NaN)."""
    x = []
    for d in (d_left, d_right):
        xs = np.array([8.0, 40.0])
        u, r, _ = camera.project(np.stack([xs, d + np.tan(heading) * xs, np.zeros(2)], -1))
        slope = (u[1] - u[0]) / (r[1] - r[0])
        x += [u[0] + slope * (0.0 - r[0]), u[0] + slope * (H - 1.0 - r[0])]
    return np.array(x + [np.nan])


@settings(max_examples=30, deadline=None)
@given(view=st.integers(0, 2), d=st.floats(0.8, 2.6), heading=st.floats(-0.12, 0.12),
       kappa=st.floats(-0.006, 0.006))
def test_paint_targets_are_the_curved_boundaries_and_unbend_straightens_them(view, d, heading,
                                                                              kappa):
    """Anchors on the paint: from the tangent labels and the curvature, the targets are the
    columns of the curved boundary at the anchor rows (the camera's own projection of the
    ground curve), and :meth:`unbend` takes them back onto the tangent lines."""
    net = build_network(PAINT)
    camera = CameraRig().cameras[view]
    x = torch.tensor(_tangent_labels(camera, d, -d, heading)[None], dtype=torch.float32)
    views, k = torch.tensor([view]), torch.tensor([kappa])
    paint = net.paint_targets(x, k, views)[0].numpy()
    rows = net.rows.numpy()
    for j, offset in enumerate((d, -d)):
        assert paint[j] == pytest.approx(_curve_columns(camera, rows, offset, heading, kappa),
                                         abs=0.02)
    u, r = net.unbend(torch.from_numpy(paint)[None], views, k)
    top, bottom = x[0, [0, 2]], x[0, [1, 3]]
    on_line = top[:, None] + (bottom - top)[:, None] * r[0] / (H - 1.0)
    assert torch.allclose(u[0], on_line, atol=0.02)


def test_the_paint_read_out_gives_the_tangent_lines_of_a_curve_with_the_maps_curvature():
    """Heads peaked on a 250 m curve's paint: with the map's curvature the read-out gives the
    tangent lines at the car (eq. 2-6's X) to a fraction of a pixel; read as a straight road
    the lines turn into the curve (the bias anchors on the tangent lines are trained into)."""
    net = build_network(PAINT)
    camera = CameraRig().middle
    kappa = 1.0 / 250.0
    x = _tangent_labels(camera, 1.75, -1.75, 0.02)
    heads = _peaked_heads(net, x, 200.0)
    paint = net.paint_targets(torch.tensor(x[None], dtype=torch.float32),
                              torch.tensor([kappa]), torch.tensor([1]))
    heads["lanes"][..., :COLUMN_BINS] = -0.5 * ((net.columns - paint[..., None]) / 1.5) ** 2
    out = net.decode(heads, torch.tensor([1]), torch.tensor([kappa]))[0].numpy()
    assert out[:4] == pytest.approx(x[:4], abs=0.3)
    assert out[5] > 0
    straight = net.decode(heads, torch.tensor([1]), torch.tensor([0.0]))[0].numpy()
    assert np.max(np.abs(straight[[0, 2]] - x[[0, 2]])) > 5.0  # the far ends turn left
    assert np.all(straight[[0, 2]] > x[[0, 2]]) or np.all(straight[[0, 2]] < x[[0, 2]])


def test_a_paint_network_keeps_its_calibration_and_refuses_another_rig(tmp_path):
    """The ground homographies travel in the weights' JSON; a rig whose cameras sit
    elsewhere (same horizons) is refused; the ONNX graph takes the curvature as an input."""
    import dataclasses

    from hybrid_drive.camera import Camera, Extrinsics

    torch.manual_seed(3)
    path = tmp_path / "paint.pt"
    save_weights(randomise_batch_norm(build_network(PAINT)), path)
    model = load_perception(path, CameraRig())
    assert model.arch == PAINT and model.uses_curvature
    rig = CameraRig()
    moved = dataclasses.replace(rig, middle=Camera(extrinsics=Extrinsics(height_m=1.6)))
    with pytest.raises(PerceptionError, match="not this camera rig"):
        load_perception(path, moved)
    images = np.random.default_rng(0).integers(0, 256, (3, H, W, 3), dtype=np.uint8)
    assert model.outputs(images, curvature=0.004).shape == (3, 7)


def test_weights_on_the_tangent_lines_start_a_paint_network(tmp_path, unseen_frames):
    """``--init`` of tangent-line weights trains a network on the paint from their layers (the
    committed weights were made so); a paper network is refused as a start."""
    from hybrid_drive.models.train_perception import PerceptionTrainSettings, train_perception

    torch.manual_seed(4)
    start = tmp_path / "tangent.pt"
    save_weights(_random_net(4), start)
    out = tmp_path / "paint.pt"
    report = train_perception(unseen_frames, out, PerceptionTrainSettings(
        epochs=1, max_minutes=0.05, batch_size=8), progress=False, init=start)
    model = load_perception(out, CameraRig())
    assert model.arch.anchors == "paint" and report["init"] == str(start)
    def distance(a, b):
        return sum(float((x.float() - y.float()).abs().sum()) for x, y in zip(
            a.trained_net.state_dict().values(), b.trained_net.state_dict().values()))

    began = load_perception(start)
    other = PerceptionModel(_random_net(5))
    assert 0 < distance(model, began) < 0.2 * distance(model, other)  # on from the start's
    paper = tmp_path / "paper.pt"
    save_weights(build_network(Architecture.for_rig(CameraRig())), paper)
    with pytest.raises(PerceptionError, match="another architecture"):
        train_perception(unseen_frames, tmp_path / "x.pt", PerceptionTrainSettings(
            epochs=1, max_minutes=0.05), progress=False, init=paper)


def test_a_view_with_no_confident_anchors_reports_no_lane():
    net = build_network(ARCH)
    h = ARCH.horizon_rows[1]
    x = np.array([160 + h, 160 - (H - 1 - h), 160 - h, 160 + (H - 1 - h), 130.0])
    heads = _peaked_heads(net, x, 130.0)
    heads["lanes"][..., COLUMN_BINS] = 50.0  # every anchor "absent"
    assert net.decode(heads, torch.tensor([1]))[0, 5] < 0
    flat = _peaked_heads(net, x, 130.0)
    flat["lanes"] = torch.zeros_like(flat["lanes"])  # no idea where: little mass near the peak
    assert net.decode(flat, torch.tensor([1]))[0, 5] < 0


def test_folded_batch_norm_gives_the_same_outputs():
    net = _random_net(1)
    images = torch.rand(6, 3, *ARCH.input_size)
    views = torch.arange(6) % 3
    with torch.no_grad():
        want = net.heads(images, views)
        got = fold_batch_norm(net).heads(images, views)
    for key in want:
        assert torch.allclose(got[key], want[key], atol=1e-4)
    assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in fold_batch_norm(net).modules())


def test_flop_count_matches_the_convolutions_run():
    net = fold_batch_norm(_random_net())
    macs = []

    def hook(module, inputs, output):
        macs.append(output.numel() * module.in_channels * module.kernel_size[0]
                    * module.kernel_size[1] / module.groups)

    for m in net.modules():
        if isinstance(m, torch.nn.Conv2d):
            m.register_forward_hook(hook)
    with torch.no_grad():
        net(torch.rand(1, 3, *ARCH.input_size), torch.tensor([1]))
    assert network_flops(ARCH) == pytest.approx(2.0 * sum(macs), rel=1e-9)


def test_saved_weights_load_back_and_other_networks_are_refused(tmp_path):
    net = _random_net(2)
    path = tmp_path / "rows.pt"
    save_weights(net, path, {"history": []})
    model = load_perception(path, CameraRig())
    assert model.arch.kind == "rows"
    images = np.random.default_rng(0).integers(0, 256, (3, H, W, 3), dtype=np.uint8)
    want = PerceptionModel(net).outputs(images)
    assert np.allclose(model.outputs(images), want, atol=0.6, rtol=0.01)  # float16 on disk
    meta = json.loads(path.with_suffix(".json").read_text())
    meta["architecture"]["kind"] = "paper"  # a row-anchor state dict under the paper's name
    path.with_suffix(".json").write_text(json.dumps(meta))
    with pytest.raises(PerceptionError, match="do not fit their architecture"):
        load_perception(path)
    meta["architecture"]["kind"] = "transformer"
    path.with_suffix(".json").write_text(json.dumps(meta))
    with pytest.raises(PerceptionError, match="not a perception-weights description"):
        load_perception(path)


@pytest.mark.parametrize("arch", [ARCH, PAINT], ids=["tangent", "paint"])
def test_a_tiny_training_lowers_the_loss(unseen_frames, arch):
    from hybrid_drive.models.perception_cnn import bgr_to_input
    from hybrid_drive.models.train_perception import PerceptionTrainSettings, load_images

    data = load_images([(open_dataset(unseen_frames), np.arange(4))], progress=False, stride=2)
    kappa = torch.from_numpy(np.nan_to_num(data.curvature)).float()
    torch.manual_seed(0)
    net = build_network(arch).train()
    images, views = bgr_to_input(data.images), torch.from_numpy(data.views).long()
    x, lane = torch.from_numpy(data.x).float(), torch.from_numpy(data.lane)
    obstacle = torch.from_numpy(data.obstacle)
    optimiser = torch.optim.Adam(net.parameters(), lr=3e-3)
    losses = []
    for _ in range(25):
        loss = row_anchor_loss(net, net.heads(images, views), x, lane, obstacle, views, kappa)
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
        losses.append(float(loss.detach()))
    # the obstacle's terms scale with their weight, the lanes' stay
    heads = net.heads(images, views)
    total = {w: float(row_anchor_loss(net, heads, x, lane, obstacle, views, kappa,
                                      obstacle_weight=w)) for w in (0.0, 1.0, 3.0)}
    assert total[1.0] > total[0.0]
    assert total[3.0] == pytest.approx(total[0.0] + 3 * (total[1.0] - total[0.0]), rel=1e-5)
    assert PerceptionTrainSettings().arch == "rows"  # the default network, on the paint
    assert PerceptionTrainSettings().anchors == "paint"
    assert np.mean(losses[-5:]) < 0.6 * np.mean(losses[:3])


needs_weights = pytest.mark.skipif(not COMMITTED_WEIGHTS["rows"].exists(),
                                   reason="no committed row-anchor weights")


@needs_weights
def test_committed_weights_read_unseen_frames(unseen_frames, tmp_path):
    """The committed weights on 42 frames of an unseen seed: boundary precision, point error,
    heading read and obstacles near the held-out figures of docs/perception.md (1,050 frames:
    boundary precision 0.85 at 5 px, 0.7 px, heading 1.00, free-space F1 0.95, obstacle flag
    0.79), with a margin for so few frames, so that broken or swapped weights fail (on these
    frames the paper's network has boundary precision 0.42 and 2.7 px, and reads the heading
    at -0.06). The heading slope of 42 frames rests on the few with a large heading (earlier
    row-anchor weights read it at 0.75 here, 1.02 on the held-out set), hence its wide band."""
    assert main(["evaluate", "perception", "--data", str(unseen_frames),
                 "--out", str(tmp_path / "ev"),
                 "--quiet"]) == 0
    overall = json.loads((tmp_path / "ev" / "perception.json").read_text())["overall"]
    assert overall["boundary_precision_5px"] > 0.65
    assert overall["lane_point_error_px_median"] < 2.5
    assert 0.6 < overall["heading_read_slope"] < 1.4
    assert overall["free_space_f1"] > 0.88
    assert overall["obstacle_accuracy"] > 0.6


@needs_weights
def test_onnx_export_of_the_committed_weights_matches_pytorch(tmp_path):
    """The exported graph, read-out and line fit included, gives PyTorch's outputs on camera
    images (an untrained network's flat distributions would put its argmax and inlier tests
    on a knife's edge that float rounding tips; trained ones are sharp)."""
    from hybrid_drive.models.export import export_onnx

    assert export_onnx(load_perception(), tmp_path / "rows.onnx") < 1e-4


@needs_weights
@pytest.mark.parametrize("kind", ["black", "white", "noise"])
def test_a_camera_that_sees_nothing_is_a_dropout_from_the_first_tick(kind):
    """Three blank images through the car-side API: no lane is invented, the pipeline is not
    healthy on the first tick, and it stays so."""
    from hybrid_drive.registry import make_controller
    from hybrid_drive.estimators import LaneKalmanFilter
    from hybrid_drive.pipeline import Pipeline

    rng = np.random.default_rng(0)
    blank = {"black": np.zeros((3, H, W, 3), np.uint8),
             "white": np.full((3, H, W, 3), 255, np.uint8),
             "noise": rng.integers(0, 256, (3, H, W, 3), dtype=np.uint8)}[kind]
    model = load_perception(None, CameraRig())
    assert not model.perceive_images(blank).lane.any()
    for estimator in (None, LaneKalmanFilter(CameraRig(), 2.6, 1.3)):
        pipe = Pipeline(make_controller("arbiter"), perception_model=model, estimator=estimator)
        for tick in range(6):
            frames = blank if kind != "noise" else rng.integers(0, 256, blank.shape, np.uint8)
            out = pipe.step(0.05 * tick, images=frames, speed=11.0, yaw_rate=0.0, steer=0.0)
            assert not out.healthy and out.source != "lstm"


@needs_weights
def test_frozen_frames_lose_health():
    """A camera rig that delivers the same bytes every tick: healthy while the frames are
    fresh, not healthy once the hold has run out."""
    from hybrid_drive.registry import make_controller
    from hybrid_drive.pipeline import Pipeline
    from hybrid_drive.registry import make_perception
    from hybrid_drive.sim import BUILTIN_SCENARIOS
    from hybrid_drive.sim.road import Road
    from hybrid_drive.sim.scene import Scene

    perception = make_perception("cnn")
    perception.reset(0)
    road = Road(BUILTIN_SCENARIOS["lane-keep-straight"].road)
    pipe = Pipeline(make_controller("nmpc"), perception_model=perception.model)
    healthy, frames = [], None
    for tick in range(12):
        if tick < 3:  # fresh frames, then the third one over and over
            frames = perception.render(Scene.at(road, 60.0 + tick, 0.5 * road.lane_width))
        healthy.append(pipe.step(0.05 * tick, images=frames, speed=11.0, yaw_rate=0.0,
                                 steer=0.0).healthy)
    assert all(healthy[:3]) and not any(healthy[-3:])


def test_the_pipeline_refuses_images_of_the_wrong_count_or_shape():
    from hybrid_drive.registry import make_controller
    from hybrid_drive.pipeline import Pipeline

    pipe = Pipeline(make_controller("nmpc"), perception_model=PerceptionModel(_random_net()))
    for bad in (np.zeros((2, H, W, 3), np.uint8), np.zeros((3, 120, 160, 3), np.uint8),
                np.zeros((3, H, W, 3), np.float32)):
        with pytest.raises(ValueError, match="images must be three 240 x 320"):
            pipe.step(0.0, images=bad, speed=10.0, yaw_rate=0.0, steer=0.0)


def test_bad_weights_on_the_command_line(tmp_path, capsys, unseen_frames):
    truncated = tmp_path / "cut.pt"
    save_weights(_random_net(), truncated)
    truncated.write_bytes(truncated.read_bytes()[:200])
    for argv, message in (
            (["evaluate", "perception", "--data", str(unseen_frames), "--weights", str(truncated)],
             "cannot be read"),
            (["train", "perception", "--data", str(unseen_frames), "--out", str(tmp_path / "w.pt"),
              "--init", str(truncated), "--quiet"], "cannot be read"),
            (["train", "perception-loop", "--work", str(tmp_path / "w"), "--out",
              str(tmp_path / "w.bin")], "must end in .pt"),
            (["train", "perception-loop", "--work", str(tmp_path / "w"), "--out",
              str(tmp_path / "w.pt"), "--loop-plants", "boat"], "invalid choice: 'boat'"),
            (["dataset", "generate", "--out", str(tmp_path / "d"), "--frames", "3",
              "--loop-controllers", "pilot"], "unknown loop controller"),
            (["dataset", "generate", "--out", str(tmp_path / "d"), "--frames", "3",
              "--perturb-fraction", "2"], "perturb_fraction"),
            (["dataset", "generate", "--out", str(tmp_path / "d"), "--frames", "3",
              "--loop-plants", "nonlinear"], "loop_plants needs loop_controllers"),
            (["train", "perception", "--data", str(unseen_frames), "--out", str(tmp_path / "w.pt"),
              "--obstacle-weight", "0", "--quiet"], "obstacle_weight")):
        assert main(argv) == 2
        err = capsys.readouterr().err.strip()
        assert message in err and len(err.splitlines()) == 1 and "Traceback" not in err
    assert not (tmp_path / "w.pt").exists() and not (tmp_path / "d").exists()


def test_the_recipe_puts_its_dagger_drives_on_the_loop_plants(tmp_path, monkeypatch):
    """``train perception-loop --loop-plants`` reaches each round's data set: the recipe's
    loop sets are generated with those plants (the generation itself is stubbed here; its
    plants are tested in tests/dataset)."""
    from hybrid_drive.models import perception_loop, train_perception

    made = {}

    def fake_generate(out, settings, progress=True):
        made[out.name] = settings
        out.mkdir(parents=True)
        (out / "meta.json").write_text("{}")
        return settings.frames

    def fake_train(data, target, settings, resume=False, progress=True, init=None):
        target.write_bytes(b"weights")
        target.with_suffix(".json").write_text('{"history": [{"lane_point_error_px_median": 1}]}')

    monkeypatch.setattr("hybrid_drive.dataset.generate_dataset", fake_generate)
    monkeypatch.setattr(train_perception, "train_perception", fake_train)
    assert main(["train", "perception-loop", "--work", str(tmp_path / "w"), "--out",
                 str(tmp_path / "w.pt"), "--rounds", "2", "--loop-plants", "kinematic",
                 "nonlinear", "--quiet"]) == 0
    assert made["base"].loop_plants == () and not made["base"].loop_controllers
    for k in (1, 2):
        assert made[f"loop{k}"].loop_plants == ("kinematic", "nonlinear")
    meta = json.loads((tmp_path / "w.json").read_text())
    assert meta["recipe"]["loop_plants"] == ["kinematic", "nonlinear"]
    assert perception_loop.LoopRecipe().loop_plants == ()
    with pytest.raises(ValueError, match="unknown loop plant 'boat'"):
        perception_loop.LoopRecipe(loop_plants=("boat",))
