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
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

from . import store
from .backends import BACKENDS, run_local, run_ray, start_ray
from .execute import execute_run


LOCK_FILE = ".lock"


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
    restarts : int
        Worker pools replaced after a worker died (local backend).
    wall_s : float
        Seconds the backend ran (start-up included).
    startup_s : float
        Of those, the seconds Ray took to start or join (0 for the local backend).
    row_times_s : list of float
        When each row of this call arrived, seconds after the start.
    """

    total: int
    skipped: int
    finished: int = 0
    errors: int = 0
    lost: list = field(default_factory=list)
    restarts: int = 0
    wall_s: float = math.nan
    startup_s: float = 0.0
    row_times_s: list = field(default_factory=list)


def prepare_folder(folder: Path, spec, tasks: list, resume: bool) -> dict[int, str]:
    """Check ``folder`` for a new or resumed sweep (writing nothing but the removal of a
    resumed sweep's half-written files); returns the finished run keys by index.

    Raises
    ------
    SweepError
        A non-empty folder without ``resume``; ``resume`` of a folder that is not this spec's.
    """
    folder = Path(folder)  # a folder: _exclusive made sure of it
    has_content = folder.is_dir() and any(p.name != LOCK_FILE for p in folder.iterdir())
    if not resume:
        if has_content:
            raise SweepError(f"--out {folder} is not empty; --resume continues the sweep "
                             f"in it, or choose a new folder")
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
    if backend not in BACKENDS:
        raise SweepError(f"--backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
    if address and backend != "ray":
        raise SweepError("--address applies to --backend ray only")
    tasks = spec.tasks()
    with _exclusive(folder):
        return _run_locked(spec, tasks, Path(folder), backend, jobs, address, resume,
                           progress, run_fn)


@contextmanager
def _exclusive(folder: Path):
    """Hold ``folder``'s lock (``.lock``, flock): two sweeps never write one folder."""
    import fcntl

    folder = Path(folder)
    created = not folder.exists()
    if folder.exists() and not folder.is_dir():
        raise SweepError(f"--out {folder} exists and is not a folder")
    folder.mkdir(parents=True, exist_ok=True)
    lock = open(folder / LOCK_FILE, "a+")
    try:
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise SweepError(f"another sweep is running in {folder}") from None
        yield
    except BaseException:
        if {p.name for p in folder.iterdir()} <= {LOCK_FILE}:  # a sweep that never started
            lock.close()
            (folder / LOCK_FILE).unlink(missing_ok=True)
            if created:
                folder.rmdir()
        raise
    finally:
        lock.close()


def _run_locked(spec, tasks, folder, backend, jobs, address, resume, progress, run_fn):
    from tqdm import tqdm

    done = prepare_folder(folder, spec, tasks, resume)
    pending = [t for t in tasks if done.get(t.index) != t.key]
    outcome = SweepOutcome(total=len(tasks), skipped=len(tasks) - len(pending))
    bar = tqdm(total=len(tasks), initial=outcome.skipped, desc="sweep", unit="run",
               disable=not progress)

    def on_row(row: dict) -> None:
        store.write_row(folder, row)
        outcome.finished += 1
        outcome.row_times_s.append(time.perf_counter() - start)
        bar.update()

    start = time.perf_counter()
    # the backend is up before the folder is written: a sweep that cannot start leaves none
    session = start_ray(jobs, address) if backend == "ray" and pending else None
    outcome.startup_s = time.perf_counter() - start
    try:
        if not resume:
            store.write_spec(folder, spec.to_dict(), spec.digest(), len(tasks))
        if pending:
            if session is None:
                lost = run_local(pending, jobs, run_fn, on_row)
            else:
                lost = run_ray(pending, session, run_fn, on_row)
            outcome.lost, outcome.restarts = lost.indices, lost.restarts
    finally:
        outcome.wall_s = time.perf_counter() - start
        bar.close()
        if session is not None and session[2]:
            session[0].shutdown()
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
        # JSON keeps NaN (a lane change not finished) as null; the report's tables want NaN
        r79 = [{k: math.nan if v is None else v for k, v in lc.items()}
               for lc in json.loads(row["r79_json"])]
        out.append(GridRun(request, json.loads(row["metrics_json"]), r79, trace))
    return out


def write_sweep_report(folder: Path, command: str = "", max_figures: int = 12) -> Path:
    """``results.parquet`` and the compare report (``report/``) of the finished runs, with a
    table of the runs that raised, each replacing the earlier one whole."""
    from ..analysis.report import write_report

    folder = Path(folder)
    store.write_results(folder)
    final = folder / "report"
    fresh = folder / ".report.new"
    old = folder / ".report.old"
    for path in (fresh, old):
        shutil.rmtree(path, ignore_errors=True)
    failed = store.read_rows(folder, ["status", "variant", "controller", "seed", "faults",
                                      "error"]).to_pylist()
    failed = [[r["run_index"], r["variant"], r["controller"], r["seed"], r["faults"] or "-",
               r["error"]] for r in failed if r.get("status") == "error"]
    errors = ("Runs that raised", "Recorded with status = error; not in the tables above.",
              (["run", "scenario", "controller", "seed", "faults", "error"], failed))
    write_report(grid_runs(folder), fresh, command, max_figures, title="hybrid-drive sweep",
                 extra_sections=(errors,) if failed else ())
    if final.exists():
        final.rename(old)
    fresh.rename(final)
    shutil.rmtree(old, ignore_errors=True)
    return final
