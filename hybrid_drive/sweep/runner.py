"""``hybrid-drive sweep``: run a sweep file on a backend into a result folder, resumably, and
build the compare report from the results.

A new sweep needs a new or empty folder; ``resume=True`` continues one whose ``sweep.json``
holds the same spec, running only the runs that have no row yet (a run that raised has one,
and is not run again). Rows are written by the main process as the runs finish, one file each,
so Ctrl-C or a dead worker loses no finished run.
"""

from __future__ import annotations

import json
import math
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path

from . import store
from .backends import BACKENDS, run_local, run_ray
from .execute import execute_run


class SweepError(ValueError):
    """A sweep that cannot start (folder, resume, backend); the message says why."""


@dataclass
class SweepOutcome:
    """What a call of :func:`run_sweep` did.

    Attributes
    ----------
    total : int
        Runs of the spec.
    skipped : int
        Runs that already had a row (``resume``).
    finished : int
        Rows written by this call (errors included).
    errors : int
        Of all rows in the folder, those with ``status = "error"``.
    lost : list of int
        Indices of runs whose worker died on every try (left for ``--resume``).
    wall_s : float
        Seconds the backend ran (start-up included).
    """

    total: int
    skipped: int
    finished: int = 0
    errors: int = 0
    lost: list = field(default_factory=list)
    wall_s: float = math.nan


def prepare_folder(folder: Path, spec, tasks: list, resume: bool) -> dict[int, str]:
    """Check ``folder`` for a new or resumed sweep; returns the finished run keys by index.

    Raises
    ------
    SweepError
        A non-empty folder without ``resume``; ``resume`` of a folder that is not this spec's.
    """
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise SweepError(f"--out {folder} exists and is not a folder")
    has_content = folder.is_dir() and any(folder.iterdir())
    if not resume:
        if has_content:
            raise SweepError(f"--out {folder} is not empty; --resume continues the sweep "
                             f"in it, or choose a new folder")
        store.write_spec(folder, spec.to_dict(), spec.digest(), len(tasks))
        return {}
    if not has_content:
        raise SweepError(f"--resume: {folder} holds no sweep to resume")
    digest = store.read_spec_digest(folder)
    if digest is None:
        raise SweepError(f"--resume: {folder / store.SPEC_FILE} is missing or unreadable")
    if digest != spec.digest():
        raise SweepError(f"--resume: the spec differs from the one this sweep started with "
                         f"({folder / store.SPEC_FILE}); use a new --out for a new spec")
    store.clean_temporary(folder)
    return store.finished_keys(folder)


def run_sweep(spec, folder: Path, backend: str = "local", jobs: int = 2,
              address: str | None = None, resume: bool = False, progress: bool = True,
              run_fn=execute_run) -> SweepOutcome:
    """Run the spec's pending runs on ``backend`` and write their rows into ``folder``.

    Parameters
    ----------
    spec : SweepSpec
    folder : Path
    backend : {"local", "ray"}
    jobs : int
        Worker processes (local) or CPUs of the local Ray; with ``address``, the most runs in
        flight per round (0: the cluster's CPUs).
    address : str, optional
        Ray cluster address (``ray`` only).
    resume : bool
    progress : bool
        A tqdm bar of the runs.
    run_fn : callable
        Task -> row; :func:`~hybrid_drive.sweep.execute.execute_run` (the tests give one that
        raises or kills its worker).

    Raises
    ------
    SweepError, BackendError, SpecError
    KeyboardInterrupt
        Ctrl-C: the rows of finished runs are on disk; ``resume`` continues.
    """
    from tqdm import tqdm

    if backend not in BACKENDS:
        raise SweepError(f"--backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
    if address and backend != "ray":
        raise SweepError("--address applies to --backend ray only")
    tasks = spec.tasks()
    done = prepare_folder(folder, spec, tasks, resume)
    pending = [t for t in tasks if done.get(t.index) != t.key]
    outcome = SweepOutcome(total=len(tasks), skipped=len(tasks) - len(pending))
    bar = tqdm(total=len(tasks), initial=outcome.skipped, desc="sweep", unit="run",
               disable=not progress)

    def on_row(row: dict) -> None:
        store.write_row(folder, row)
        outcome.finished += 1
        bar.update()

    start = time.perf_counter()
    try:
        if pending:
            if backend == "local":
                lost = run_local(pending, jobs, run_fn, on_row)
            else:
                lost = run_ray(pending, jobs, run_fn, on_row, address)
            outcome.lost = lost.indices
    finally:
        outcome.wall_s = time.perf_counter() - start
        bar.close()
    status = store.read_rows(folder, ["status"])
    outcome.errors = sum(1 for s in status["status"].to_pylist() if s == "error") \
        if "status" in status.column_names else 0
    return outcome


def grid_runs(folder: Path) -> list:
    """The folder's finished ``ok`` rows as the compare report's
    :class:`~hybrid_drive.analysis.compare.GridRun` (the variant as the scenario)."""
    import numpy as np

    from ..analysis.compare import GridRun
    from ..runs import RunRequest

    table = store.read_rows(folder)
    if table.num_rows == 0 or "status" not in table.column_names:
        return []
    traces = [c for c in table.column_names if c.startswith("trace_")]
    out = []
    for row in table.to_pylist():
        if row["status"] != "ok":
            continue
        estimator = None if row["estimator"] == "default" else row["estimator"]
        request = RunRequest(row["variant"], row["controller"], row["seed"], row["perception"],
                             estimator, row["faults"])
        trace = {c[len("trace_"):]: np.asarray(row[c], dtype=float) for c in traces
                 if row[c] is not None}
        out.append(GridRun(request, json.loads(row["metrics_json"]),
                           json.loads(row["r79_json"]), trace))
    return out


def write_sweep_report(folder: Path, command: str = "", max_figures: int = 12) -> Path:
    """``results.parquet`` and the compare report (``report/``) of the finished runs, each
    replacing the earlier one whole."""
    from ..analysis.report import write_report

    folder = Path(folder)
    store.write_results(folder)
    final = folder / "report"
    fresh = folder / ".report.new"
    old = folder / ".report.old"
    for path in (fresh, old):
        shutil.rmtree(path, ignore_errors=True)
    write_report(grid_runs(folder), fresh, command, max_figures)
    if final.exists():
        final.rename(old)
    fresh.rename(final)
    shutil.rmtree(old, ignore_errors=True)
    return final
