"""The sweep's results: a Parquet data set, one file per finished run, written as runs finish.

Layout of a sweep folder::

    sweep.json              the resolved spec, its digest and the number of runs
    runs/part-IIIIII.parquet  one row per finished run (I: the run's index), written to a
                            temporary name and renamed, so a file is there whole or not at all
    results.parquet         every row in index order without the traces (rewritten at the end)
    report/                 the compare report of the finished runs

A row holds the run's settings (``run_index``, ``run_key``, ``scenario``, ``variant``,
``controller``, ``seed``, ``perception``, ``estimator``, ``faults``, one ``param.KEY`` column
per parameter, ``settings_json`` with everything resolved), its status (``ok`` or ``error``
with ``error`` the exception), its scalar metrics, ``metrics_json`` and ``r79_json`` (the whole
metrics and UN R79 checks, for the report) and ``trace_*`` lists (the report's figures).
``pyarrow.dataset.dataset(folder / "runs")``, pandas or DuckDB read the folder as it grows.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

#: Columns that measure this machine, not the run: the only ones that may differ between two
#: sweeps of the same spec (on either backend).
TIMING_COLUMNS = ("wall_time_s",)

SPEC_FILE = "sweep.json"
RUNS_DIR = "runs"
RESULTS_FILE = "results.parquet"


def part_path(folder: Path, index: int) -> Path:
    """Where the row of run ``index`` lives."""
    return Path(folder) / RUNS_DIR / f"part-{index:06d}.parquet"


def write_row(folder: Path, row: dict) -> Path:
    """Write one run's row atomically (temporary name in the same folder, then rename)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    path = part_path(folder, row["run_index"])
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    table = pa.Table.from_pylist([row])
    pq.write_table(table, tmp)
    os.replace(tmp, path)
    return path


def read_rows(folder: Path, columns: list[str] | None = None):
    """Every finished row as one ``pyarrow.Table`` in run-index order (schemas unified: an
    error row lacks the metric columns), one row per run.

    Parameters
    ----------
    folder : Path
        The sweep folder.
    columns : list of str, optional
        Only these columns and ``run_index`` (those a file lacks come back null).
    """
    import pyarrow as pa
    import pyarrow.compute as pc
    import pyarrow.parquet as pq

    files = sorted((Path(folder) / RUNS_DIR).glob("part-*.parquet"))
    if not files:
        return pa.table({"run_index": pa.array([], pa.int64())})
    tables = []
    for f in files:
        t = pq.read_table(f)
        if columns is not None:
            wanted = ["run_index", *(c for c in columns if c != "run_index")]
            t = t.select([c for c in wanted if c in t.column_names])
        tables.append(t)
    table = pa.concat_tables(tables, promote_options="permissive")
    order = pc.sort_indices(table, [("run_index", "ascending")])
    return table.take(order)


def finished_keys(folder: Path) -> dict[int, str]:
    """Run index -> run key of every row on disk (what ``--resume`` skips)."""
    table = read_rows(folder, ["run_index", "run_key"])
    if table.num_rows == 0:
        return {}
    return dict(zip(table["run_index"].to_pylist(), table["run_key"].to_pylist()))


def clean_temporary(folder: Path) -> None:
    """Remove half-written row files an interrupted sweep left."""
    for f in (Path(folder) / RUNS_DIR).glob(".part-*.tmp"):
        f.unlink(missing_ok=True)


def write_spec(folder: Path, spec_dict: dict, digest: str, runs: int) -> None:
    """Record the resolved spec (atomically)."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    tmp = folder / f".{SPEC_FILE}.tmp"
    tmp.write_text(json.dumps({"digest": digest, "runs": runs, "spec": spec_dict}, indent=2)
                   + "\n")
    os.replace(tmp, folder / SPEC_FILE)


def read_spec_digest(folder: Path) -> str | None:
    """The digest recorded in ``sweep.json``; None if there is none or it is unreadable."""
    try:
        return json.loads((Path(folder) / SPEC_FILE).read_text())["digest"]
    except (OSError, ValueError, KeyError, TypeError):
        return None


def write_results(folder: Path) -> Path:
    """``results.parquet``: every row in index order without the traces (atomically)."""
    import pyarrow.parquet as pq

    table = read_rows(folder)
    table = table.drop_columns([c for c in table.column_names if c.startswith("trace_")])
    path = Path(folder) / RESULTS_FILE
    tmp = path.with_name(f".{path.name}.tmp")
    pq.write_table(table, tmp)
    os.replace(tmp, path)
    return path
