"""Policies from files (``policy:FILE``): TorchScript and ONNX, alone and behind the arbiter,
and the one-line refusals of files that cannot be used."""

import json
import subprocess
import sys

import numpy as np
import pytest
import torch
from torch import nn

from hybrid_drive.models.external_policy import FilePolicy, PolicyFileError
from hybrid_drive.models.lstm_policy import D_O_FEATURE, FEATURES, N_FEATURES
from hybrid_drive.registry import make_controller

SPEED, HEADING = FEATURES.index("speed"), FEATURES.index("heading")
OFFSET_GAIN, HEADING_GAIN = 0.02, 0.6  # [rad/m], [-]: towards the target lane's centre


def _law(c: torch.Tensor) -> torch.Tensor:
    return (OFFSET_GAIN * c[:, D_O_FEATURE:D_O_FEATURE + 1]
            - HEADING_GAIN * c[:, HEADING:HEADING + 1])


class MapPolicy(nn.Module):
    """Steer towards D_o (the lateral offset to the target) with heading damping, on one map."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return _law(x)


class SequencePolicy(nn.Module):
    """The same on the last map of a sequence (an ONNX graph)."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return _law(x[:, -1])


class NaNWhenMoving(nn.Module):
    """Finite at rest (the load check), NaN once the car moves."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        speed = x[:, SPEED:SPEED + 1]
        return torch.where(speed > 1.0, torch.full_like(speed, float("nan")),
                           torch.zeros_like(speed))


class TooFar(nn.Module):
    """Commands 1 rad, beyond any car's steering limit."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.ones_like(x[:, :1])


def _torchscript(tmp_path, module, observation="map", name="policy.pt", **spec):
    path = tmp_path / name
    torch.jit.trace(module, torch.zeros(1, N_FEATURES)).save(str(path))
    path.with_suffix(".json").write_text(json.dumps({"observation": observation, **spec}))
    return path


def _onnx(tmp_path, module, observation="map-sequence", name="policy.onnx", declared=None):
    """``module`` exported for ``observation``; the JSON names ``declared`` (default: the
    same)."""
    path = tmp_path / name
    shape = (1, 21) if observation == "map" else (1, 20, 21)
    torch.onnx.export(module, (torch.zeros(shape),), str(path), input_names=["obs"],
                      output_names=["steer"], dynamo=False)
    path.with_suffix(".json").write_text(json.dumps({"observation": declared or observation}))
    return path


def _run(*args):
    return subprocess.run([sys.executable, "-m", "hybrid_drive.cli", *args],
                          capture_output=True, text=True, timeout=600)


def test_torchscript_and_onnx_policies_compute_their_graphs(tmp_path):
    x = np.random.default_rng(0).normal(size=(1, 20, N_FEATURES)).astype(np.float32)
    ts = FilePolicy(_torchscript(tmp_path, MapPolicy()))
    onnx = FilePolicy(_onnx(tmp_path, SequencePolicy()))
    want = OFFSET_GAIN * x[0, -1, D_O_FEATURE] - HEADING_GAIN * x[0, -1, HEADING]
    assert ts(x[:, -1]) == pytest.approx(want, rel=1e-6)
    assert onnx(x) == pytest.approx(want, rel=1e-6)


@pytest.mark.parametrize("writer", [_torchscript, _onnx])
def test_a_file_policy_drives_the_lane_change(tmp_path, drive, writer):
    path = writer(tmp_path, MapPolicy() if writer is _torchscript else SequencePolicy())
    result = drive(f"policy:{path}", "paper-c", 0)
    assert result.completed and result.collisions == 0 and result.lane_departures == 0
    assert len(result.lane_changes) >= 1
    assert result.controller == f"policy:{path}"


def test_behind_the_arbiter_from_the_command_line(tmp_path):
    path = _torchscript(tmp_path, MapPolicy())
    out = tmp_path / "run"
    proc = _run("simulate", "--scenario", "paper-a", "--controller", "arbiter", "--set",
                f"arbiter.learned=policy:{path}", "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["collisions"] == 0 and metrics["lane_departures"] == 0
    assert metrics["time_on_learned_fraction"] > 0.5  # the arbiter passed the file's policy


@pytest.mark.parametrize("module, reason", [(NaNWhenMoving(), "learned_nan"),
                                            (TooFar(), "learned_out_of_range")])
def test_a_bad_command_at_run_time_is_a_fault_the_arbiter_catches(tmp_path, drive, module,
                                                                  reason):
    path = _torchscript(tmp_path, module)
    result = drive("arbiter", "paper-f", 0, arbiter__learned=f"policy:{path}")
    assert result.collisions == 0 and result.lane_departures == 0 and result.completed
    reasons = set(result.log["diag_reason"])
    assert reason in reasons and "safe" not in reasons
    assert not (result.log["diag_arbiter_state"] == 0).any()


def test_a_nan_command_alone_holds_the_wheel(tmp_path, drive):
    path = _torchscript(tmp_path, NaNWhenMoving())
    result = drive(f"policy:{path}", "paper-a", 0)
    moving = result.log["speed"] > 1.0
    assert (result.log["diag_status"][moving] == 2).all()
    assert np.all(result.log["steer"] == 0.0)  # the angle held where it was


@pytest.mark.parametrize("make, message", [
    (lambda p: p / "none.pt", "not found"),
    (lambda p: _torchscript(p, MapPolicy(), observation="map-sequence"),
     r"one number for its map-sequence observation of shape \(1, 20, 21\)"),
    (lambda p: _torchscript(p, MapPolicy(), observation="cameras"), "observation must be"),
    (lambda p: _torchscript(p, MapPolicy(), action="brake"), "action must be"),
    (lambda p: _torchscript(p, MapPolicy(), extra=1), "unknown keys"),
    (lambda p: _onnx(p, SequencePolicy(), declared="map"), "does not take its map"),
])
def test_bad_files_are_refused_at_load(tmp_path, make, message):
    with pytest.raises(PolicyFileError, match=message):
        make_controller(f"policy:{make(tmp_path)}")


def test_bad_files_are_one_line_and_exit_2(tmp_path):
    no_json = _torchscript(tmp_path, MapPolicy(), name="a.pt")
    no_json.with_suffix(".json").unlink()
    garbage = tmp_path / "b.onnx"
    garbage.write_bytes(b"not a model")
    garbage.with_suffix(".json").write_text('{"observation": "map"}')
    nan = tmp_path / "c.pt"
    torch.jit.trace(NaNAlways(), torch.zeros(1, N_FEATURES)).save(str(nan))
    nan.with_suffix(".json").write_text('{"observation": "map"}')
    for path, message in ((no_json, "a.json not found"), (garbage, "not an ONNX file"),
                          (nan, "gives nan")):
        out = tmp_path / "out"
        for args in (["simulate", "--scenario", "paper-a", "--controller", f"policy:{path}",
                      "--out", str(out)],
                     ["compare", "--scenarios", "paper-a", "--controllers", f"policy:{path}",
                      "--out", str(out)]):
            proc = _run(*args)
            lines = proc.stderr.strip().splitlines()
            assert proc.returncode == 2 and len(lines) == 1, proc.stderr
            assert message in lines[0] and "Traceback" not in proc.stderr
            assert not out.exists()


class NaNAlways(nn.Module):
    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x[:, :1] * float("nan")


def test_a_sweep_resolves_policy_files_against_its_folder(tmp_path):
    from hybrid_drive.sweep import SpecError, load_spec

    _onnx(tmp_path, SequencePolicy(), name="p.onnx")
    (tmp_path / "s.toml").write_text('scenarios = ["paper-a"]\n'
                                     'controllers = ["nmpc", "policy:p.onnx"]\n')
    spec = load_spec(tmp_path / "s.toml")
    assert spec.controllers == ["nmpc", f"policy:{tmp_path / 'p.onnx'}"]
    (tmp_path / "t.toml").write_text('scenarios = ["paper-a"]\ncontrollers = ["policy:q.onnx"]\n')
    with pytest.raises(SpecError, match="controllers: policy file .*q.onnx not found"):
        load_spec(tmp_path / "t.toml")


class AtTheLimit(nn.Module):
    """Commands the steering limit itself, in float32 (a clipped policy's saturation)."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.full_like(x[:, :1], 0.61)


def test_a_float32_command_at_the_limit_is_not_out_of_range(tmp_path, drive):
    path = _torchscript(tmp_path, AtTheLimit())
    result = drive("arbiter", "paper-a", 0, arbiter__learned=f"policy:{path}")
    assert "learned_out_of_range" not in set(result.log["diag_reason"])
    assert result.collisions == 0 and result.lane_departures == 0
