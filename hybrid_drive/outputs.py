"""Writing a run's outputs atomically: metrics.json, log.parquet, trajectory.png, settings.json.

Everything is written into a fresh temporary folder beside the target and moved into place only
when complete, so a failure never leaves a half-written output folder, and files a user had in an
existing folder other than these four are left alone.
"""

from __future__ import annotations

import dataclasses
import enum
import json
import math
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np

OUTPUT_FILES = ("metrics.json", "log.parquet", "trajectory.png", "settings.json")


def to_jsonable(value):
    """Plain JSON data from dataclasses, enums, numpy values and tuples; NaN and inf become None."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: to_jsonable(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, enum.Enum):
        return value.name.lower()
    if isinstance(value, dict):
        return {str(k): to_jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return to_jsonable(value.tolist())
    if isinstance(value, (np.floating, float)):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    return value


def write_log(log: dict, path: Path) -> None:
    """Write a run log (one row per control tick) as Parquet."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    columns = {name: pa.array(values.tolist() if values.dtype == object else values)
               for name, values in log.items()}
    pq.write_table(pa.table(columns), path)


def write_run(result, metrics: dict, out_dir: Path, extra_settings: dict | None = None) -> None:
    """Write all outputs of a run into ``out_dir`` atomically.

    Parameters
    ----------
    result : hybrid_drive.sim.RunResult
    metrics : dict
        Content of ``metrics.json``.
    out_dir : pathlib.Path
        Target folder; created if missing, our four files replaced if present.
    extra_settings : dict, optional
        More resolved settings to record (e.g. the controller's parameters).
    """
    from .analysis.plots import plot_trajectory

    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise OSError(f"output path {out_dir} exists and is not a folder")
    parent = out_dir.parent
    parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.", dir=parent))
    try:
        settings = {"scenario": to_jsonable(result.scenario),
                    "simulation": to_jsonable(result.settings),
                    "controller": result.controller, "seed": result.seed,
                    **to_jsonable(extra_settings or {})}
        (tmp / "settings.json").write_text(json.dumps(settings, indent=2) + "\n")
        (tmp / "metrics.json").write_text(json.dumps(to_jsonable(metrics), indent=2) + "\n")
        write_log(result.log, tmp / "log.parquet")
        plot_trajectory(result, tmp / "trajectory.png")
        if not out_dir.exists():
            os.replace(tmp, out_dir)
            return
        for name in OUTPUT_FILES:
            os.replace(tmp / name, out_dir / name)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
