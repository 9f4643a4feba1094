"""The RVD-like data set: generation, the documented format, the reader, and bad input."""

import json
import shutil
import subprocess
import sys

import cv2
import numpy as np
import pyarrow.csv as pacsv
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from hybrid_drive.camera import CameraRig
from hybrid_drive.cli import main
from hybrid_drive.dataset import (IMAGE_COLUMNS, LABEL_COLUMNS, DatasetError, GenerateSettings,
                                  generate_dataset, open_dataset)
from hybrid_drive.sim import SimSettings
from hybrid_drive.sim.scenery import CONDITIONS, SCENE_CLASSES


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("data") / "rvd"
    n = generate_dataset(out, GenerateSettings(frames=52, seed=1), progress=False)
    assert n == 52
    return out


def test_every_scene_class_and_condition_is_in_the_table(dataset):
    rec = open_dataset(dataset)
    assert len(rec) == 52 and rec.labelled
    pairs = {(c, k) for c, k, a in zip(rec.table["scene_class"], rec.table["condition"],
                                         rec.table["augmented"]) if not a}
    assert pairs == {(c, k) for c in SCENE_CLASSES for k in CONDITIONS}
    assert rec.table["augmented"].sum() == round(52 * 0.2)
    meta = json.loads((dataset / "meta.json").read_text())
    assert meta["format"] == "hybrid-drive-rvd" and meta["version"] == 1
    assert CameraRig.from_dict(meta["calibration"]) == rec.rig
    real = ~rec.table["augmented"]
    assert np.isfinite(rec.table["steering_wheel"][real]).all()
    assert np.isnan(rec.table["steering_wheel"][~real]).all()


def test_a_pairs_frames_come_from_drives_no_longer_than_drive_s(tmp_path):
    settings = GenerateSettings(frames=10, seed=3, scene_classes=("highway",),
                                conditions=("clear",), augment_fraction=0.0, drive_s=2.0)
    generate_dataset(tmp_path / "short", settings, progress=False)
    table = open_dataset(tmp_path / "short").table
    sequences, counts = np.unique(table["sequence"], return_counts=True)
    assert len(sequences) >= 3 and counts.max() <= 4  # 2 s at a frame every 0.5 s
    for s in sequences:  # each drive is recorded at the frame interval from its own start
        t = np.asarray(table["t"])[np.asarray(table["sequence"]) == s]
        assert np.allclose(np.diff(t), 0.5) and t[0] == pytest.approx(2.0)


def _same(a, b):
    a, b = np.asarray(a), np.asarray(b)
    return np.array_equal(a, b, equal_nan=True) if a.dtype.kind == "f" else (a == b).all()


def test_same_seed_same_data_set(dataset, tmp_path):
    other = tmp_path / "again"
    generate_dataset(other, GenerateSettings(frames=52, seed=1), progress=False)
    a = pq.read_table(other / "frames.parquet").to_pydict()
    b = pq.read_table(dataset / "frames.parquet").to_pydict()
    assert a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    for name in ("000003_middle.png", "000050_left.png"):
        assert np.array_equal(cv2.imread(str(other / "images" / name)),
                              cv2.imread(str(dataset / "images" / name)))


def test_recovery_views_have_labels_on_their_free_space(dataset):
    from hybrid_drive.augment import displaced_camera, viewpoint_transform

    rec = open_dataset(dataset)
    checked = 0
    for i in np.flatnonzero(rec.table["augmented"]):
        row = rec.row(int(i))
        target = displaced_camera(rec.rig.middle, row["augment_lateral_m"],
                                  row["augment_yaw_rad"])
        ones = np.full((240, 320, 3), 255, np.uint8)
        valid = viewpoint_transform(ones, np.zeros(5), False, rec.rig.middle, target)[2]
        x, lane, _ = rec.labels(int(i))
        mask = rec.masks(int(i))[1]
        for r in (200, 235):
            left = x[1, 0] + (x[1, 1] - x[1, 0]) * r / 239.0
            right = x[1, 2] + (x[1, 3] - x[1, 2]) * r / 239.0
            inside = [int(round(c)) for c in (left, right) if 2 <= c <= 317]
            if not inside or not all(valid[r, c - 2:c + 3].all() for c in inside):
                continue
            cols = np.flatnonzero(mask[r])
            for c in inside:
                assert min(abs(cols - c)) <= 1.5
            checked += 1
    assert checked >= 3


def test_torch_dataset_items(dataset):
    from hybrid_drive.dataset.torch_dataset import RoadVehicleDataset

    frames = RoadVehicleDataset(dataset)
    item = frames[0]
    assert item["image"].shape == (3, 3, 240, 320) and item["x"].shape == (3, 5)
    assert 0.0 <= float(item["image"].min()) and float(item["image"].max()) <= 1.0
    views = RoadVehicleDataset(dataset, items="views", views=("middle",))
    assert len(views) == 52
    item = views[5]
    assert item["image"].shape == (3, 240, 320) and item["x"].shape == (5,)
    assert int(item["view"]) == 1 and item["mask"].shape == (240, 320)
    with pytest.raises(ValueError, match="unknown view"):
        RoadVehicleDataset(dataset, items="views", views=("rear",))


def test_show_draws_a_png(dataset, tmp_path, capsys):
    out = tmp_path / "show.png"
    assert main(["dataset", "show", str(dataset), "--index", "3", "--out", str(out)]) == 0
    image = cv2.imread(str(out))
    assert image.shape == (262, 960, 3)


def _recording(tmp_path, rows=4, labels=True, fmt="csv"):
    """A user's recording: images, a CSV table and calibration.json."""
    root = tmp_path / "recording"
    (root / "cams").mkdir(parents=True)
    table = {c: [] for c in IMAGE_COLUMNS}
    for i in range(rows):
        for col in IMAGE_COLUMNS:
            rel = f"cams/{i}_{col}.png"
            cv2.imwrite(str(root / rel), np.full((240, 320, 3), 100, np.uint8))
            table[col].append(rel)
    if labels:
        for col in LABEL_COLUMNS:
            if col.endswith("_lane"):
                table[col] = [1] * rows
            elif col.endswith("_obstacle"):
                table[col] = [0] * rows
            else:
                table[col] = [120.0] * rows
    table["speed"] = [10.0] * rows
    arrow = pa.table(table)
    if fmt == "csv":
        pacsv.write_csv(arrow, root / "frames.csv")
    else:
        pq.write_table(arrow, root / "frames.parquet")
    CameraRig().save(root / "calibration.json")
    return root


@pytest.mark.parametrize("labels, fmt", [(True, "csv"), (False, "csv"), (True, "parquet")])
def test_a_users_recording_is_read(tmp_path, labels, fmt):
    from hybrid_drive.dataset.torch_dataset import RoadVehicleDataset

    root = _recording(tmp_path, labels=labels, fmt=fmt)
    rec = open_dataset(root)
    assert len(rec) == 4 and rec.labelled == labels and rec.masks(0) is None
    item = RoadVehicleDataset(root)[2]
    assert item["image"].shape == (3, 3, 240, 320)
    assert np.isnan(item["x"].numpy()).all() != labels


def _break(root, how):
    table = pacsv.read_csv(root / "frames.csv")
    if how == "missing column":
        table = table.drop(["image_right"])
    elif how == "some labels":
        table = table.drop(["left_p_lt", "middle_p_o"])
    elif how == "label out of image":
        col = table.column_names.index("middle_p_lb")
        table = table.set_column(col, "middle_p_lb", pa.array([1e5] * table.num_rows))
    elif how == "missing image":
        (root / table.column("image_left")[1].as_py()).unlink()
    elif how == "unreadable image":
        (root / table.column("image_left")[0].as_py()).write_bytes(b"not a png")
    elif how == "negative height":
        calib = json.loads((root / "calibration.json").read_text())
        calib["left"]["extrinsics"]["height_m"] = -1.5
        (root / "calibration.json").write_text(json.dumps(calib))
    elif how == "zero focal length":
        calib = json.loads((root / "calibration.json").read_text())
        calib["middle"]["intrinsics"]["f"] = 0
        (root / "calibration.json").write_text(json.dumps(calib))
    elif how == "no calibration":
        (root / "calibration.json").unlink()
    pacsv.write_csv(table, root / "frames.csv")


@pytest.mark.parametrize("how, message", [
    ("missing column", "lacks the column.* image_right"),
    ("some labels", "lacks left_p_lt, middle_p_o"),
    ("label out of image", "middle_p_lb = 100000 px is out of the image"),
    ("missing image", "1 file.* of column image_left are missing"),
    ("negative height", "left camera: extrinsics height_m"),
    ("zero focal length", "middle camera: intrinsics f"),
    ("no calibration", "no calibration"),
])
def test_bad_recordings_name_the_problem(tmp_path, how, message):
    root = _recording(tmp_path)
    _break(root, how)
    with pytest.raises(DatasetError, match=message):
        open_dataset(root)


@pytest.mark.parametrize("command", ["show", "check"])
@pytest.mark.parametrize("how, message", [
    ("unreadable image", "cannot read image"),
    ("missing column", "lacks the column"),
    ("negative height", "height_m"),
])
def test_bad_input_on_the_command_line(tmp_path, how, message, command):
    root = _recording(tmp_path)
    _break(root, how)
    out = tmp_path / "show.png"
    extra = ["--index", "0", "--out", str(out)] if command == "show" else ["--quiet"]
    proc = subprocess.run([sys.executable, "-m", "hybrid_drive.cli", "dataset", command,
                           str(root), *extra], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and message.split()[0] in lines[0] and "Traceback" not in proc.stderr
    assert not out.exists() and not list(tmp_path.glob(".show*"))


def test_generate_refuses_a_non_empty_folder_and_leaves_nothing_on_failure(tmp_path,
                                                                         monkeypatch):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    assert main(["dataset", "generate", "--out", str(out), "--frames", "3", "--quiet"]) == 2
    assert (out / "keep.txt").read_text() == "mine"

    import hybrid_drive.dataset.generate as gen

    def broken(*args, **kwargs):
        raise RuntimeError("disk full")

    monkeypatch.setattr(gen, "_write_table", broken)
    with pytest.raises(RuntimeError):
        generate_dataset(tmp_path / "new", GenerateSettings(frames=3, conditions=("clear",)),
                         progress=False)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mine"]


@pytest.mark.parametrize("args, message", [
    (["--frames", "0"], "must be >= 1"),
    (["--frames", "5", "--conditions", "hail"], "invalid choice"),
    (["--frames", "5", "--augment-fraction", "0.95"], "augment_fraction"),
    (["--frames", "5", "--drive-s", "0"], "drive_s"),
])
def test_generate_bad_arguments(tmp_path, capsys, args, message):
    assert main(["dataset", "generate", "--out", str(tmp_path / "x"), *args]) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_check_summarises(dataset, capsys):
    assert main(["dataset", "check", str(dataset), "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "52 frames, labelled, with free-space masks" in out and "night" in out


def test_copy_without_meta_but_with_calibration_json_still_opens(dataset, tmp_path):
    copy = tmp_path / "copy"
    shutil.copytree(dataset, copy)
    meta = json.loads((copy / "meta.json").read_text())
    (copy / "meta.json").unlink()
    (copy / "calibration.json").write_text(json.dumps(meta["calibration"]))
    assert len(open_dataset(copy)) == 52


def test_perturbed_poses_cover_the_road_with_exact_labels(tmp_path):
    """Frames rendered with the car moved across the road and yawed: their lateral offsets
    span the lane lines (as in a lane change) and their recorded pose is the rendered one."""
    out = tmp_path / "p"
    generate_dataset(out, GenerateSettings(frames=42, seed=3, augment_fraction=0.0,
                                           perturb_fraction=1.0), progress=False)
    rec = open_dataset(out)
    t = rec.table
    assert t["augmented"].all() and (t["augment_lateral_m"] != 0).all()
    assert np.abs(t["augment_yaw_rad"]).max() <= 0.15
    assert np.abs(t["augment_yaw_rad"]).max() > 0.08
    # the car sits anywhere in its lane, near the lines too (half a lane off the centre)
    half = 0.5 * t["lane_width"]
    assert (np.abs(t["lateral_offset"]) > 0.7 * half).any()
    assert (np.abs(t["lateral_offset"]) <= half + 1e-9).all()
    # the heading recorded is the yawed one, and the middle view's labels say so: eq. 5 of
    # the middle camera reads the recorded heading back
    from hybrid_drive.geometry import view_geometry

    cam = rec.rig.cameras[1]
    errors = []
    for f in range(len(rec)):
        x, lane, _ = rec.labels(f)
        g = view_geometry(cam, x[1], False, 0.0)
        errors.append(abs(np.nanmean([g.heading_left, g.heading_right]) - t["heading"][f]))
    assert np.median(errors) < 0.01


def test_closed_loop_mode_records_the_states_the_network_drives_into(tmp_path):
    """DAgger frames: the drives are driven on the network's reading, the stored labels are
    the exact ones of each visited pose, and which controller drives rotates."""
    out = tmp_path / "loop"
    generate_dataset(out, GenerateSettings(frames=12, seed=5, augment_fraction=0.0,
                                           scene_classes=("highway",), conditions=("clear",),
                                           drive_s=2.0, frame_interval_s=0.5,
                                           loop_controllers=("driver", "lqr")),
                     progress=False)
    rec = open_dataset(out)
    meta = json.loads((out / "meta.json").read_text())
    assert meta["settings"]["loop_controllers"] == ["driver", "lqr"]
    assert len(rec) == 12 and rec.labelled
    assert len(set(rec.table["sequence"])) >= 3  # 2 s drives: several drives, both drivers
    for f in range(len(rec)):
        x, lane, _ = rec.labels(f)
        assert lane[1] and np.isfinite(x[1, :4]).all()  # the ego lane's exact lines


def test_closed_loop_drives_take_turns_on_the_loop_plants(tmp_path):
    """With two plants and two controllers the drives alternate cars: each row names the car
    that drove it, and the Fiala car's drives are on its tyres (its yaw rate is not the
    kinematic bicycle's of the same wheel angle)."""
    out = tmp_path / "loop"
    generate_dataset(out, GenerateSettings(frames=12, seed=5, augment_fraction=0.0,
                                           scene_classes=("highway",), conditions=("clear",),
                                           drive_s=2.0, frame_interval_s=0.5,
                                           loop_controllers=("driver", "lqr"),
                                           loop_plants=("kinematic", "nonlinear")),
                     progress=False)
    t = open_dataset(out).table
    plants = {int(q): str(p) for q, p in zip(t["sequence"], t["plant"])}
    assert len(plants) >= 3
    assert all(p == ("kinematic", "nonlinear")[q % 2] for q, p in plants.items())
    wheelbase = SimSettings().vehicle.wheelbase_m
    kinematic = t["speed"] * np.tan(t["steer"]) / wheelbase  # r of the CG-slip bicycle, beta ~ 0
    on_tyres = t["plant"] == "nonlinear"
    np.testing.assert_allclose(t["yaw_rate"][~on_tyres], kinematic[~on_tyres], rtol=1e-3,
                               atol=1e-6)
    assert np.abs(t["yaw_rate"] - kinematic)[on_tyres].max() > 0.01


def test_loop_plants_are_checked():
    with pytest.raises(ValueError, match="unknown loop plant 'boat'"):
        GenerateSettings(frames=3, loop_controllers=("driver",), loop_plants=("boat",))
    with pytest.raises(ValueError, match="needs loop_controllers"):
        GenerateSettings(frames=3, loop_plants=("nonlinear",))
