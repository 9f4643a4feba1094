"""Our controllers on highway-env's car, beside its own lane change."""

import json
import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("highway_env")

from hybrid_drive.envs.highway import HIGHWAY_LANE_WIDTH_M, highway_lane_change  # noqa: E402


def test_highway_envs_own_change_is_fast_and_breaks_r79():
    run = highway_lane_change("highway-env", 40 / 3.6)
    m = run.metrics()
    assert run.d[0] == pytest.approx(0.5 * HIGHWAY_LANE_WIDTH_M)       # right lane's centre
    assert run.d[-1] == pytest.approx(1.5 * HIGHWAY_LANE_WIDTH_M, abs=0.05)  # left lane's
    assert m["lane_change_s"] < 2.5 and m["max_lateral_accel_mps2"] > 2.0
    assert not m["r79_passed"]


def test_our_driver_changes_lane_on_highway_envs_car_within_r79():
    run = highway_lane_change("driver", 40 / 3.6)
    m = run.metrics()
    before = run.d[run.t < 2.0]  # it keeps its lane until the command (motor noise aside)
    assert np.all(np.abs(before - 0.5 * HIGHWAY_LANE_WIDTH_M) < 0.1)
    assert run.d[-1] == pytest.approx(1.5 * HIGHWAY_LANE_WIDTH_M, abs=0.1)
    assert m["r79_passed"] and 2.0 < m["lane_change_s"] < 8.0


def test_the_command_writes_its_table_and_refuses_bad_input(tmp_path):
    out = tmp_path / "hw"
    run = [sys.executable, "-m", "hybrid_drive.cli", "highway", "--quiet", "--speeds", "40"]
    proc = subprocess.run([*run, "--controllers", "highway-env", "lqr", "--out", str(out)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    rows = json.loads((out / "highway.json").read_text())
    assert [r["driver"] for r in rows] == ["highway-env", "lqr"]
    assert "| highway-env | 40 |" in (out / "report.md").read_text()
    bad = subprocess.run([*run, "--controllers", "pilot", "--out", str(tmp_path / "b")],
                         capture_output=True, text=True, timeout=300)
    assert bad.returncode == 2 and "unknown controller 'pilot'" in bad.stderr
    assert len(bad.stderr.strip().splitlines()) == 1 and not (tmp_path / "b").exists()
