"""The command line: outputs, determinism, and one-line errors with exit code 2."""

import csv
import json
import subprocess
import sys

import numpy as np
import pyarrow.parquet as pq
import pytest

from hybrid_drive.cli import main


def _run(*args):
    return subprocess.run([sys.executable, "-m", "hybrid_drive.cli", *args], capture_output=True,
                          text=True, timeout=120)


def test_scenarios_lists_the_builtins(capsys):
    assert main(["scenarios"]) == 0
    out = capsys.readouterr().out
    assert "paper-a" in out and "iso3888-double-lane-change" in out


def test_simulate_writes_all_outputs_and_is_deterministic(tmp_path, capsys):
    a, b = tmp_path / "a", tmp_path / "b"
    for out in (a, b):
        assert main(["simulate", "--scenario", "paper-e", "--controller", "driver",
                     "--seed", "4", "--out", str(out)]) == 0
    summary = capsys.readouterr().out.strip().splitlines()
    assert len(summary) == 2 and "completed, 0 collisions, 0 lane departures" in summary[0]
    metrics = json.loads((a / "metrics.json").read_text())
    assert metrics["completed"] and metrics["lane_changes"] == 2
    log = pq.read_table(a / "log.parquet")
    for column in ("t", "x", "y", "yaw", "speed", "steer", "lane_index", "intention", "d_o",
                   "lateral_error", "active_controller"):
        assert column in log.column_names
    assert log.num_rows == int(round(metrics["sim_time_s"] / 0.05)) + 1
    other = pq.read_table(b / "log.parquet").to_pydict()
    for name, column in log.to_pydict().items():  # NaN-aware: est_* are NaN without a filter
        mine, theirs = np.asarray(column), np.asarray(other[name])
        assert (np.array_equal(mine, theirs, equal_nan=True) if mine.dtype.kind == "f"
                else np.array_equal(mine, theirs)), name
    assert (a / "trajectory.png").read_bytes()[:4] == b"\x89PNG"
    settings = json.loads((a / "settings.json").read_text())
    assert settings["seed"] == 4 and "near_distance_m" in settings["controller_params"]


def test_existing_files_in_the_output_folder_are_kept(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    assert main(["simulate", "--scenario", "nav-change-left", "--controller", "driver",
                 "--out", str(out)]) == 0
    assert (out / "notes.txt").read_text() == "mine" and (out / "metrics.json").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]  # no temporary left over


@pytest.mark.parametrize("args, message", [
    (["simulate", "--scenario", "paper-z", "--controller", "driver"], "unknown scenario"),
    (["simulate", "--scenario", "paper-a", "--controller", "pilot"], "unknown controller"),
    (["simulate", "--scenario", "paper-a", "--controller", "driver", "--seed", "-1"], "seed"),
    (["simulate", "--scenario", "paper-a"], "--controller"),
    (["fly"], "invalid choice"),
])
def test_bad_input_is_one_line_exit_2_and_writes_nothing(tmp_path, args, message):
    out = tmp_path / "out"
    proc = _run(*args, "--out", str(out)) if args[0] == "simulate" else _run(*args)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0] and "Traceback" not in proc.stderr
    assert not out.exists()


@pytest.mark.parametrize("body, message", [
    ('[road]\nlane_width_m = -3.5\nsegments = [{kind = "straight", length_m = 300}]\n',
     "lane_width_m"),
    ('desired_speed_kmh = -40\n[road]\nsegments = [{kind = "straight", length_m = 300}]\n',
     "desired_speed_kmh"),
    ('[road]\nsegments = [{kind = "straight", length_m = 300}]\n'
     '[[obstacles]]\nlane = 0\ndistance_m = -20\n', "distance_m"),
    ("[road\n", "malformed"),
    ('road_friction = 0\n[road]\nsegments = [{kind = "straight", length_m = 300}]\n',
     "road_friction must be in (0, 1.5]"),
    # a start in a 40 m curve at 80 km/h, 12 m/s^2, on snow: no steady state to start from
    ('desired_speed_kmh = 80\nroad_friction = 0.3\nvehicle_model = "nonlinear"\n[road]\n'
     'segments = [{kind = "arc", radius_m = 40, length_m = 300}]\n',
     "the start cannot be trimmed: no steady state of the nonlinear plant"),
])
def test_bad_scenario_files(tmp_path, body, message):
    path = tmp_path / "s.toml"
    path.write_text(body)
    out = tmp_path / "out"
    proc = _run("simulate", "--scenario", str(path), "--controller", "driver", "--out", str(out))
    assert proc.returncode == 2 and message in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and not out.exists()


@pytest.mark.slow
def test_demo_runs_the_whole_pipeline_and_says_where_its_report_is(tmp_path, capsys):
    assert main(["demo", "--out", str(tmp_path / "demo"), "--quiet"]) == 0
    out = capsys.readouterr().out
    report = tmp_path / "demo" / "report"
    assert str(report / "report.html") in out
    rows = list(csv.DictReader(open(report / "metrics.csv")))
    runs = {(r["controller"], r["perception"], r["faults"]) for r in rows if r["reference"] == "0"}
    fault = "policy-saturated:start=10,duration=2"
    assert runs == {("arbiter", "cnn", ""), ("arbiter", "truth", ""), ("arbiter", "truth", fault),
                    ("arbiter-learned-only", "truth", fault)}
    by = {(r["controller"], r["perception"], r["faults"]): r for r in rows}
    cnn = by[("arbiter", "cnn", "")]  # the network drives the scenario (docs/perception.md)
    assert cnn["collisions"] == "0" and cnn["lane_departures"] == "0"
    assert cnn["completed"] == "True"
    guarded, alone = by[("arbiter", "truth", fault)], by[("arbiter-learned-only", "truth", fault)]
    assert guarded["collisions"] == "0" and guarded["lane_departures"] == "0"
    assert int(alone["lane_departures"]) + int(alone["collisions"]) > 0
    cameras = tmp_path / "demo" / "paper-a" / "cameras.png"
    assert str(cameras) in out and cameras.read_bytes()[:4] == b"\x89PNG"
    # a second demo replaces its own report, nothing else
    assert main(["demo", "--out", str(tmp_path / "demo"), "--quiet"]) == 0


def test_compare_writes_the_report(tmp_path, capsys):
    out = tmp_path / "cmp"
    # the nonlinear-tyre plant: the car the NMPC's model (with its understeer) stands for; on
    # the kinematic bicycle, which turns harder, its lane change at 60 km/h exceeds R79's 1 m/s^2
    assert main(["compare", "--scenarios", "nav-change-left", "--controllers", "nmpc", "lstm",
                 "--seeds", "1", "--quiet", "--set", "plant.model=nonlinear",
                 "--out", str(out)]) == 0
    assert str(out / "report.html") in capsys.readouterr().out
    rows = list(csv.DictReader(open(out / "metrics.csv")))
    assert [(r["controller"], r["reference"]) for r in rows] == [("nmpc", "0"), ("lstm", "0"),
                                                                ("driver", "1")]
    assert float(rows[0]["dtw_to_driver_m"]) > 0 and rows[2]["dtw_to_driver_m"] == "0.0"
    changes = list(csv.DictReader(open(out / "lane_changes.csv")))
    assert {c["controller"] for c in changes} == {"nmpc", "lstm"}
    assert next(c for c in changes if c["controller"] == "nmpc")["passed"] == "True"
    md = (out / "report.md").read_text()
    for title in ("## Safety", "## Tracking", "## Ranking", "## UN R79", "figures/"):
        assert title in md
    assert "<table>" in (out / "report.html").read_text()
    assert (out / "figures" / "nav-change-left.png").read_bytes()[:4] == b"\x89PNG"


@pytest.mark.parametrize("args, message", [
    (["--controllers", "pilot"], "unknown controller 'pilot'"),
    (["--controllers", "nmpc", "--faults", "nmpc-fail"], "acts inside the arbiter"),
    (["--controllers", "arbiter", "--faults", "smoke"], "unknown fault 'smoke'"),
    (["--scenarios", "paper-z"], "unknown scenario"),
])
def test_compare_bad_input(tmp_path, args, message):
    out = tmp_path / "cmp"
    base = ["compare", "--seeds", "1", "--out", str(out)]
    if "--scenarios" not in args:
        base += ["--scenarios", "paper-a"]
    proc = _run(*base, *args)
    assert proc.returncode == 2 and message in proc.stderr, proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and not out.exists()


def test_compare_keeps_an_existing_folder(tmp_path):
    out = tmp_path / "cmp"
    out.mkdir()
    (out / "mine.txt").write_text("keep")
    proc = _run("compare", "--scenarios", "paper-a", "--seeds", "1", "--out", str(out))
    assert proc.returncode == 2 and "not an empty folder" in proc.stderr
    assert (out / "mine.txt").read_text() == "keep"


def test_simulate_with_faults(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["simulate", "--scenario", "paper-a", "--controller", "arbiter", "--estimator",
                 "kf", "--faults", "policy-wrong-sign:start=10,duration=2", "--out",
                 str(out)]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["collisions"] == 0 and metrics["lane_departures"] == 0
    assert 0.5 < metrics["time_on_learned_fraction"] < 1.0 and metrics["arbiter_switches"] >= 2
    settings = json.loads((out / "settings.json").read_text())
    assert settings["faults"]["resolved"][0]["start_s"] == 10.0
    assert settings["arbiter"]["mode"] == "simplex"
    proc = _run("simulate", "--scenario", "paper-a", "--controller", "lstm", "--faults",
                "policy-saturated", "--out", str(tmp_path / "bad"))
    assert proc.returncode == 2 and "acts inside the arbiter" in proc.stderr
    assert not (tmp_path / "bad").exists()


@pytest.mark.slow
def test_bench_reports_the_realtime_factor(tmp_path, capsys):
    path = tmp_path / "bench.json"
    assert main(["bench", "--repeats", "1", "--json", str(path)]) == 0
    figures = json.loads(path.read_text())
    assert figures["sim_realtime_factor"] > 0 and figures["sim_scenario"] == "paper-a"
    assert json.loads(capsys.readouterr().out) == figures
    from hybrid_drive.analysis.docs_tables import BENCH_ROWS

    missing = [k for keys, _ in BENCH_ROWS for k in keys if k not in figures]
    assert not missing, f"the docs' bench table names keys the bench lacks: {missing}"


def test_simulate_with_noisy_perception_writes_the_perceived_map(tmp_path, capsys):
    out = tmp_path / "noisy"
    assert main(["simulate", "--scenario", "nav-change-right", "--controller", "driver",
                 "--perception", "noisy", "--seed", "2", "--out", str(out)]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["perception"] == "noisy" and metrics["completed"]
    settings = json.loads((out / "settings.json").read_text())
    assert settings["perception"]["mode"] == "noisy"
    assert settings["perception"]["noise"]["line_sigma_px"] == 3.0
    assert settings["perception"]["calibration"]["middle"]["extrinsics"]["height_m"] == 1.8
    log = pq.read_table(out / "log.parquet").to_pydict()
    assert "offset_perceived" in log and "offset_true" in log


def test_simulate_rejects_an_unknown_perception_mode(capsys):
    assert main(["simulate", "--scenario", "paper-a", "--controller", "driver",
                 "--perception", "lidar"]) == 2
    assert "invalid choice: 'lidar'" in capsys.readouterr().err


def test_simulate_with_the_kalman_filter_reports_raw_and_estimate_errors(tmp_path):
    out = tmp_path / "kf"
    assert main(["simulate", "--scenario", "paper-b", "--controller", "driver", "--perception",
                 "noisy", "--out", str(out)]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["estimator"] == "kf"  # the default with noisy perception
    for key in ("estimate_rms_offset_m", "raw_rms_offset_m", "estimate_rms_heading_rad",
                "raw_rms_heading_rad", "nis_in_bounds_fraction"):
        assert metrics[key] is not None, key
    assert metrics["estimate_rms_offset_m"] < 0.5 * metrics["raw_rms_offset_m"]
    settings = json.loads((out / "settings.json").read_text())
    assert settings["estimator"]["settings"]["gate"] == 9.21
    log = pq.read_table(out / "log.parquet").to_pydict()
    assert "est_offset" in log and "kf_nis" in log


def test_estimator_none_and_bad_combinations(tmp_path, capsys):
    out = tmp_path / "none"
    assert main(["simulate", "--scenario", "paper-b", "--controller", "driver", "--perception",
                 "noisy", "--estimator", "none", "--out", str(out)]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["estimator"] == "none" and metrics["estimate_rms_offset_m"] is None
    assert metrics["raw_rms_offset_m"] > 0.01
    assert main(["simulate", "--scenario", "paper-b", "--controller", "driver", "--perception",
                 "state", "--estimator", "kf"]) == 2
    assert "needs camera perception" in capsys.readouterr().err


def test_train_policy_bad_input(tmp_path, capsys):
    assert main(["train", "policy", "--out", str(tmp_path / "p.bin")]) == 2
    assert "must end in .pt" in capsys.readouterr().err
    assert main(["train", "policy", "--out", str(tmp_path / "p.pt"), "--recovery-fraction",
                 "2"]) == 2
    assert "recovery_fraction" in capsys.readouterr().err
    assert main(["train", "policy", "--out", str(tmp_path / "p.pt"), "--lane-change-weight",
                 "-1"]) == 2
    assert "lane_change_weight" in capsys.readouterr().err
    assert not (tmp_path / "p.pt").exists()


def test_lstm_with_missing_weights_is_one_line(tmp_path, monkeypatch, capsys):
    import hybrid_drive.models.lstm_policy as lp

    monkeypatch.setattr(lp, "DEFAULT_WEIGHTS", tmp_path / "gone.pt")
    assert main(["simulate", "--scenario", "paper-a", "--controller", "lstm"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not found" in err[0]


def test_simulate_reports_the_distance_to_the_driver(tmp_path):
    out = tmp_path / "nmpc"
    assert main(["simulate", "--scenario", "nav-change-left", "--controller", "nmpc",
                 "--out", str(out)]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["dtw_to_driver_m"] > 0 and metrics["frechet_to_driver_m"] > 0


def test_compare_against_a_baseline_perception(tmp_path, capsys):
    """--baseline-perception runs every run again on the baseline and reports the ratio of
    the RMS errors to target; the baseline runs are not rows of the report."""
    out = tmp_path / "cmp"
    assert main(["compare", "--scenarios", "nav-change-left", "--controllers", "nmpc",
                 "--seeds", "1", "--perception", "noisy", "--baseline-perception", "truth",
                 "--no-reference", "--quiet", "--out", str(out)]) == 0
    rows = list(csv.DictReader(open(out / "metrics.csv")))
    assert [(r["controller"], r["perception"]) for r in rows] == [("nmpc", "noisy")]
    ratio = float(rows[0]["rms_error_ratio_to_baseline"])
    base = float(rows[0]["baseline_rms_lateral_error_m"])
    assert ratio == pytest.approx(float(rows[0]["rms_lateral_error_m"]) / base)
    assert 0.5 < ratio < 2.0  # noisy labels through the filter track about as truth does
    assert "RMS error / baseline's" in (out / "report.md").read_text()


@pytest.mark.parametrize("args, message", [
    (["simulate", "--scenario", "paper-a", "--controller", "nmpc", "--set", "nmpc.horizn=3"],
     "unknown configuration key 'nmpc.horizn'"),
    (["simulate", "--scenario", "paper-a", "--controller", "nmpc", "--set",
      "nmpc.horizon_steps=1"], "nmpc.horizon_steps = 1"),
    (["compare", "--scenarios", "paper-a", "--set", "arbiter.emergency=perhaps"],
     "arbiter.emergency=perhaps: expected true or false"),
    (["demo", "--set", "vehicle.mass_kg=heavy"], "vehicle.mass_kg=heavy: expected a number"),
    (["simulate", "--scenario", "paper-a", "--controller", "lqr", "--set", "plant.friction=-1"],
     "plant.friction = -1.0: plant friction must be in (0, 1.5]"),
    (["simulate", "--scenario", "paper-a", "--controller", "lqr", "--set",
      "vehicle.mass_kg=-1500"], "vehicle.mass_kg = -1500.0: vehicle mass_kg must be a positive"),
    (["simulate", "--scenario", "paper-a", "--controller", "nmpc", "--config", "nowhere.toml"],
     "config file not found: nowhere.toml"),
])
def test_bad_settings_are_one_line_exit_2_and_write_nothing(tmp_path, args, message):
    out = tmp_path / "out"
    proc = _run(*args, "--out", str(out))
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0] and "Traceback" not in proc.stderr
    assert not out.exists()


def test_settings_from_a_file_and_set_reach_the_run_and_its_settings_json(tmp_path, capsys):
    config = tmp_path / "run.toml"
    config.write_text("[nmpc]\nhorizon_steps = 12\n[tracker]\nconfirm_ticks = 4\n")
    out = tmp_path / "run"
    assert main(["simulate", "--scenario", "lane-keep-straight", "--controller", "nmpc",
                 "--config", str(config), "--set", "nmpc.horizon_steps=15",
                 "--set", "vehicle.mass_kg=1700", "--out", str(out)]) == 0
    recorded = json.loads((out / "settings.json").read_text())["config"]
    assert recorded["nmpc"]["horizon_steps"] == 15  # --set after --config
    assert recorded["tracker"]["confirm_ticks"] == 4 and recorded["vehicle"]["mass_kg"] == 1700
    assert set(recorded["explicit"]) == {"nmpc.horizon_steps", "tracker.confirm_ticks",
                                         "vehicle.mass_kg"}
    log = pq.read_table(out / "log.parquet").to_pydict()
    assert len(log["diag_predicted_offset_m"][5]) == 15 + 1  # the plan has the set horizon


def test_config_prints_toml_that_reads_back(tmp_path, capsys):
    assert main(["config", "--set", "lqr.max_offset_m=0.7"]) == 0
    text = capsys.readouterr().out
    assert "[lqr]\n" in text and "max_offset_m = 0.7\n" in text
    path = tmp_path / "again.toml"
    path.write_text(text)
    assert main(["config", "--config", str(path)]) == 0
    assert capsys.readouterr().out == text
