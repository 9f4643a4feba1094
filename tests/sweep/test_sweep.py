"""Running sweeps: both backends give the same rows, nothing finished is lost or duplicated
when the sweep or a worker is killed, a run that raises is recorded, bad input exits 2."""

import json
import math
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from hybrid_drive.cli import main
from hybrid_drive.runs import RunRequest, run_by_name
from hybrid_drive.sweep import (TIMING_COLUMNS, BackendError, SweepError, read_rows, run_sweep,
                                spec_from_dict, write_sweep_report)
from hybrid_drive.sweep.store import RUNS_DIR

import sweep_helpers

SHORT = """name = "short"
desired_speed_kmh = 40
duration_s = 6
[road]
lanes = 2
segments = [{kind = "straight", length_m = 150}]
[[obstacles]]
lane = 0
distance_m = 35
reveal_time_s = [0.5, 1.5]
"""


@pytest.fixture(scope="module")
def short(tmp_path_factory) -> str:
    path = tmp_path_factory.mktemp("scenario") / "short.toml"
    path.write_text(SHORT)
    return str(path)


def _spec(short, **extra):
    return spec_from_dict({"scenarios": [short], "controllers": ["lqr", "driver"],
                           "seeds": 2, "parameters": {"road.lane_width_m": [3.25, 3.75]},
                           **extra})


def _comparable(folder):
    """The rows without the timing columns, NaN as None (NaN != NaN)."""
    rows = read_rows(folder).to_pylist()
    return [{k: None if isinstance(v, float) and math.isnan(v) else v
             for k, v in r.items() if k not in TIMING_COLUMNS} for r in rows]


@pytest.fixture(scope="module")
def local_sweep(short, tmp_path_factory):
    folder = tmp_path_factory.mktemp("local") / "out"
    outcome = run_sweep(_spec(short), folder, "local", jobs=2, progress=False)
    return folder, outcome


def test_a_local_sweep_records_every_run_with_its_settings_and_metrics(short, local_sweep):
    folder, outcome = local_sweep
    assert (outcome.total, outcome.finished, outcome.errors, outcome.lost) == (8, 8, 0, [])
    rows = read_rows(folder).to_pylist()
    assert [r["run_index"] for r in rows] == list(range(8))
    assert {r["status"] for r in rows} == {"ok"}
    row = rows[2]  # width 3.25, driver, seed 0
    assert (row["controller"], row["seed"], row["param.road.lane_width_m"]) == ("driver", 0, 3.25)
    settings = json.loads(row["settings_json"])
    assert settings["request"]["scenario"]["road"]["lane_width_m"] == 3.25
    # the row is the run: the same metrics as the run made directly
    spec = _spec(short)
    direct = run_by_name(RunRequest(spec.tasks()[2].request.scenario, "driver", 0))
    assert row["rms_lateral_error_m"] == pytest.approx(
        float((direct.result.log["lateral_error"] ** 2).mean() ** 0.5), rel=1e-9)
    assert row["lane_changes"] == 1 and row["collisions"] == 0
    # the driver is its own reference: zero distance to itself
    assert row["dtw_to_driver_m"] == 0.0


@pytest.mark.slow
def test_the_ray_backend_gives_the_same_rows(short, local_sweep, tmp_path):
    folder, _ = local_sweep
    outcome = run_sweep(_spec(short), tmp_path / "ray", "ray", jobs=2, progress=False)
    assert (outcome.finished, outcome.errors, outcome.lost) == (8, 0, [])
    assert outcome.startup_s > 0
    assert _comparable(tmp_path / "ray") == _comparable(folder)


def test_the_report_takes_a_lane_change_that_never_finished(local_sweep, tmp_path):
    from hybrid_drive.sweep.store import write_row

    (row,) = [r for r in read_rows(local_sweep[0]).to_pylist() if r["run_index"] == 0]
    r79 = json.loads(row["r79_json"])
    assert r79, "the run has a lane change"
    r79[0]["manoeuvre_s"] = None  # as JSON stores a NaN
    write_row(tmp_path / "out", {**row, "r79_json": json.dumps(r79)})
    report = write_sweep_report(tmp_path / "out")
    assert "| lqr |" in (report / "report.md").read_text()


def test_one_worker_gives_the_same_rows_as_two(short, local_sweep, tmp_path):
    folder, _ = local_sweep
    run_sweep(_spec(short), tmp_path / "one", "local", jobs=1, progress=False)
    assert _comparable(tmp_path / "one") == _comparable(folder)


def test_a_run_that_raises_is_recorded_and_the_sweep_goes_on(short, tmp_path):
    outcome = run_sweep(_spec(short), tmp_path / "out", "local", jobs=2, progress=False,
                        run_fn=sweep_helpers.failing_on_seed_1)
    assert (outcome.finished, outcome.errors) == (8, 4)
    rows = read_rows(tmp_path / "out").to_pylist()
    for r in rows:
        if r["seed"] == 1:
            assert r["status"] == "error"
            assert r["error"].startswith("UnknownControllerError: unknown controller "
                                         "'no-such-controller'")
        else:
            assert r["status"] == "ok" and r["rms_lateral_error_m"] > 0
    report = (write_sweep_report(tmp_path / "out") / "report.md").read_text()
    failed = report.split("## Runs that raised")[1].split("##")[0]
    assert failed.count("UnknownControllerError") == 4
    assert "| lqr | 2 |" in report  # the runs that did not raise are reported
    # resume does not run the recorded failures again
    again = run_sweep(_spec(short), tmp_path / "out", "local", jobs=2, progress=False,
                      resume=True)
    assert (again.skipped, again.finished) == (8, 0)


@pytest.mark.parametrize("backend", ["local", pytest.param("ray", marks=pytest.mark.slow)])
def test_a_killed_worker_loses_no_run(short, local_sweep, tmp_path, monkeypatch, backend):
    monkeypatch.setenv("HYBRID_DRIVE_TEST_MARKER", str(tmp_path / "died"))
    if backend == "ray":  # Ray ships the helper by value; its workers cannot import tests/
        import ray

        ray.cloudpickle.register_pickle_by_value(sweep_helpers)
    outcome = run_sweep(_spec(short), tmp_path / "out", backend, jobs=2, progress=False,
                        run_fn=sweep_helpers.dying_once)
    assert (tmp_path / "died").exists()  # the worker did die
    assert (outcome.finished, outcome.errors, outcome.lost) == (8, 0, [])
    if backend == "local":
        assert outcome.restarts == 1
    assert _comparable(tmp_path / "out") == _comparable(local_sweep[0])


def _default_sigint():
    # a test run in the background inherits an ignored SIGINT; the command must see Ctrl-C
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _run_cli(args):
    return subprocess.Popen([sys.executable, "-m", "hybrid_drive.cli", *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True, preexec_fn=_default_sigint)


def _count(folder: Path) -> int:
    runs = folder / RUNS_DIR
    return len(list(runs.glob("part-*.parquet"))) if runs.is_dir() else 0


@pytest.mark.slow
@pytest.mark.parametrize("how", ["kill", "interrupt", "terminate"])
def test_an_interrupted_sweep_resumes_without_losing_or_repeating_a_run(short, tmp_path, how):
    spec_file = tmp_path / "spec.json"
    spec_file.write_text(json.dumps({"scenarios": [short], "controllers": ["lqr", "nmpc"],
                                     "seeds": 20, "reference": False}))
    out = tmp_path / "out"
    proc = _run_cli(["sweep", "--spec", str(spec_file), "--out", str(out), "--quiet"])
    deadline = time.monotonic() + 300
    while _count(out) < 4 and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.02)
    if how == "kill":  # the sweep and its workers, no chance to clean up
        os.killpg(proc.pid, signal.SIGKILL)
    else:  # Ctrl-C, or a plain kill
        proc.send_signal(signal.SIGINT if how == "interrupt" else signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    before = _count(out)
    assert 4 <= before < 40, "the sweep was not stopped part-way"
    if how != "kill":
        assert proc.returncode == 130 and "'--resume' continues" in err
    kept = {p.name: p.read_bytes() for p in (out / RUNS_DIR).glob("part-*.parquet")}

    proc = _run_cli(["sweep", "--spec", str(spec_file), "--out", str(out), "--resume",
                     "--quiet"])
    stdout, err = proc.communicate(timeout=600)
    assert proc.returncode == 0, err
    assert f"40 runs ({before} done before, {40 - before} now" in stdout
    rows = read_rows(out).to_pylist()
    assert sorted(r["run_index"] for r in rows) == list(range(40))  # each run once
    assert {r["status"] for r in rows} == {"ok"}
    for name, data in kept.items():  # finished runs were not run again
        assert (out / RUNS_DIR / name).read_bytes() == data
    assert not list((out / RUNS_DIR).glob(".part-*"))
    assert (out / "results.parquet").is_file() and (out / "report" / "report.md").is_file()


def test_the_command_writes_results_and_report_and_refuses_a_used_folder(short, tmp_path,
                                                                          capsys):
    spec_file = tmp_path / "spec.toml"
    spec_file.write_text(f'scenarios = ["{short}"]\ncontrollers = ["lqr"]\nseeds = 2\n')
    out = tmp_path / "out"
    assert main(["sweep", "--spec", str(spec_file), "--out", str(out), "--quiet"]) == 0
    assert "2 runs (0 done before, 2 now" in capsys.readouterr().out
    report = (out / "report" / "report.md").read_text()
    assert "| lqr | 2 | 0 | 0 |" in report
    assert read_rows(out).num_rows == 2
    assert main(["sweep", "--spec", str(spec_file), "--out", str(out), "--quiet"]) == 2
    assert "is not empty; --resume continues" in capsys.readouterr().err
    spec_file.write_text(f'scenarios = ["{short}"]\ncontrollers = ["lqr"]\nseeds = 3\n')
    assert main(["sweep", "--spec", str(spec_file), "--out", str(out), "--resume",
                 "--quiet"]) == 2
    assert "the spec differs from the one this sweep started with" in capsys.readouterr().err
    assert read_rows(out).num_rows == 2


@pytest.mark.parametrize("text, match", [
    ('scenarios = ["paper-a"]\ncontrollers = ["lqr"]\nspeed = 3\n', "unknown key 'speed'"),
    ('scenarios = ["paper-a"]\ncontrollers = ["lqr"]\n[parameters]\nspeed_kmh = [0]\n',
     "speed_kmh = 0 make scenario 'paper-a' invalid"),
])
def test_an_invalid_spec_exits_2_and_writes_nothing(tmp_path, capsys, text, match):
    spec_file = tmp_path / "spec.toml"
    spec_file.write_text(text)
    assert main(["sweep", "--spec", str(spec_file), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and match in err
    assert not (tmp_path / "out").exists()


@pytest.fixture
def silent_port():
    """A port that accepts connections and never answers (not a Ray cluster)."""
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(8)
    yield server.getsockname()[1]
    server.close()


@pytest.mark.slow
def test_an_unreachable_ray_address_fails_within_seconds(short, tmp_path, capsys, silent_port):
    spec_file = tmp_path / "spec.toml"
    spec_file.write_text(f'scenarios = ["{short}"]\ncontrollers = ["lqr"]\n')
    closed = socket.socket()
    closed.bind(("127.0.0.1", 0))
    refused = closed.getsockname()[1]
    closed.close()
    for address, match in ((f"127.0.0.1:{refused}", "cannot reach the Ray cluster"),
                           (f"127.0.0.1:{silent_port}", "cannot join the Ray cluster"),
                           ("no-port", "--address must be HOST:PORT")):
        start = time.monotonic()
        code = main(["sweep", "--spec", str(spec_file), "--out", str(tmp_path / "out"),
                     "--backend", "ray", "--address", address, "--quiet"])
        elapsed = time.monotonic() - start
        err = capsys.readouterr().err
        assert code == 2 and match in err and err.count("\n") == 1, err
        assert elapsed < 15, f"{address}: {elapsed:.1f} s"
        assert not (tmp_path / "out").exists()


def test_backend_errors_are_named(short, tmp_path):
    with pytest.raises(SweepError, match="--backend must be one of local, ray"):
        run_sweep(_spec(short), tmp_path / "a", "dask")
    with pytest.raises(SweepError, match="--address applies to --backend ray only"):
        run_sweep(_spec(short), tmp_path / "b", "local", address="127.0.0.1:1")
    with pytest.raises(BackendError, match="--address must be HOST:PORT"):
        run_sweep(_spec(short), tmp_path / "c", "ray", address="::")


@pytest.fixture
def ray_cluster():
    """A one-node Ray cluster started as a user would (``ray start --head``)."""
    ray_cli = str(Path(sys.executable).with_name("ray"))
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    subprocess.run([ray_cli, "start", "--head", f"--port={port}", "--num-cpus=2",
                    "--include-dashboard=false", "--disable-usage-stats"],
                   check=True, capture_output=True, timeout=120)
    try:
        yield f"127.0.0.1:{port}"
    finally:
        subprocess.run([ray_cli, "stop", "--force"], capture_output=True, timeout=120)


@pytest.mark.slow
def test_a_sweep_joins_a_running_cluster(short, local_sweep, tmp_path, ray_cluster):
    code = main(["sweep", "--spec", str(_spec_file(tmp_path, short)), "--out",
                 str(tmp_path / "out"), "--backend", "ray", "--address", ray_cluster,
                 "--jobs", "0", "--quiet"])
    assert code == 0
    assert _comparable(tmp_path / "out") == _comparable(local_sweep[0])


def _spec_file(folder: Path, short: str) -> Path:
    """The sweep of :func:`_spec` as a file."""
    path = folder / "spec.json"
    path.write_text(json.dumps({"scenarios": [short], "controllers": ["lqr", "driver"],
                                "seeds": 2, "parameters": {"road.lane_width_m": [3.25, 3.75]}}))
    return path


def test_a_docs_table_aggregates_the_sweeps_rows(local_sweep, tmp_path):
    import numpy as np

    from hybrid_drive.analysis.docs_tables import DocsError, parse_metric, sweep_table

    folder, _ = local_sweep
    rows = read_rows(folder).to_pylist()
    table = sweep_table(folder, ["controller", "param.road.lane_width_m"], [
        parse_metric("runs=run_index:count"), parse_metric("collisions=collisions:sum"),
        parse_metric("RMS=rms_lateral_error_m:median"), parse_metric("done=completed:share")])
    lines = table.splitlines()
    assert lines[0] == "| controller | param.road.lane_width_m | runs | collisions | RMS | done |"
    assert len(lines) == 2 + 4  # 2 controllers x 2 widths
    lqr = [r for r in rows if r["controller"] == "lqr" and r["param.road.lane_width_m"] == 3.25]
    cells = [c.strip() for c in lines[2].split("|")[1:-1]]
    assert cells[:4] == ["lqr", "3.25", "2", str(sum(r["collisions"] for r in lqr))]
    assert float(cells[4]) == pytest.approx(
        float(np.median([r["rms_lateral_error_m"] for r in lqr])), rel=5e-3)
    assert cells[5] == f"{100 * np.mean([r['completed'] for r in lqr]):.1f} %"
    only = sweep_table(folder, ["param.road.lane_width_m"], [parse_metric("runs=run_index:count")],
                       where={"controller": "lqr"}).splitlines()
    assert [line.split("|")[2].strip() for line in only[2:]] == ["2", "2"]  # lqr's rows alone
    with pytest.raises(DocsError, match="no column 'speed'"):
        sweep_table(folder, ["speed"], [parse_metric("runs=run_index:count")])
    with pytest.raises(DocsError, match="no column 'speed'"):
        sweep_table(folder, ["controller"], [parse_metric("runs=run_index:count")],
                    where={"speed": "1"})
    with pytest.raises(DocsError, match="expected LABEL=COLUMN:AGG"):
        parse_metric("runs=run_index:mode")


def test_repeated_where_flags_all_filter():
    """``--where a=1 --where b=2`` keeps both conditions (the last one used to replace the
    others, so a page's table said it was filtered by scenario when it was not)."""
    from hybrid_drive.cli import build_parser

    args = build_parser().parse_args(
        ["docs", "sweep", "--results", "r", "--by", "controller", "--metric", "n=run_index:count",
         "--where", "scenario=curved-highway", "--where", "controller=nmpc", "seed=0",
         "--page", "p.md", "--block", "b"])
    assert args.where == ["scenario=curved-highway", "controller=nmpc", "seed=0"]
