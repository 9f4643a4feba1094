"""Sweeps: many scenario x parameter x fault x controller x seed runs, on this machine or on
a Ray cluster, into a resumable Parquet data set (``hybrid-drive sweep``).

- :mod:`~hybrid_drive.sweep.spec`: the sweep file, validated and expanded into tasks;
- :mod:`~hybrid_drive.sweep.execute`: one task -> one row, in a worker;
- :mod:`~hybrid_drive.sweep.backends`: the local process pool and Ray;
- :mod:`~hybrid_drive.sweep.store`: the result folder (one Parquet file per finished run);
- :mod:`~hybrid_drive.sweep.runner`: resume, run, report.

Ray is imported only by the ``ray`` backend.
"""

from .backends import BACKENDS, BackendError
from .runner import SweepError, SweepOutcome, grid_runs, run_sweep, write_sweep_report
from .spec import PARAMETERS, SpecError, SweepSpec, SweepTask, load_spec, spec_from_dict
from .store import TIMING_COLUMNS, read_rows

__all__ = ["BACKENDS", "BackendError", "PARAMETERS", "SpecError", "SweepError", "SweepOutcome",
           "SweepSpec", "SweepTask", "TIMING_COLUMNS", "grid_runs", "load_spec", "read_rows",
           "run_sweep", "spec_from_dict", "write_sweep_report"]
