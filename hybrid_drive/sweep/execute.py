"""One sweep run in a worker: a :class:`~hybrid_drive.sweep.spec.SweepTask` becomes a row.

The same function runs on both backends (a local process or a Ray task), so the same task
gives the same row on either; only :data:`~hybrid_drive.sweep.store.TIMING_COLUMNS` measure the
machine. A run that raises becomes a row with ``status = "error"`` and the exception in
``error``; it does not stop the sweep.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np

from ..runs import single_threaded
from .store import TIMING_COLUMNS

#: Driver-reference traces this worker has computed, by what defines them (a worker that runs
#: several controllers on one scenario and seed drives the reference once).
_REFERENCES: dict[str, dict] = {}
_MAX_REFERENCES = 32


def settings_columns(task) -> dict:
    """The columns that say which run a row is."""
    r = task.request
    row = {"run_index": task.index, "run_key": task.key, "scenario": task.scenario_name,
           "variant": task.variant, "controller": r.controller, "seed": r.seed,
           "perception": r.perception, "estimator": r.estimator or "default",
           "faults": r.faults}
    for key, value in task.parameters.items():
        # windows [earliest, latest] as text, so one column has one type
        if key.endswith("reveal_time_s"):
            value = json.dumps(value)
        elif isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        row[f"param.{key}"] = value
    return row


def _reference(task) -> dict:
    """The trace of the driver model on the task's scenario variant and seed, no faults."""
    from ..analysis.compare import trace_of
    from ..runs import run_by_name

    request = dataclasses.replace(task.request, controller="driver", faults="")
    key = json.dumps({"scenario": task.scenario_name, "parameters": task.parameters,
                      "seed": request.seed, "perception": request.perception,
                      "estimator": request.estimator}, sort_keys=True, default=str)
    if key not in _REFERENCES:
        if len(_REFERENCES) >= _MAX_REFERENCES:
            _REFERENCES.pop(next(iter(_REFERENCES)))
        _REFERENCES[key] = trace_of(run_by_name(request).result.log)
    return _REFERENCES[key]


def execute_run(task) -> dict:
    """Simulate one task and return its row (:mod:`hybrid_drive.sweep.store`)."""
    from ..analysis.compare import scalar_metrics, summarize
    from ..analysis.metrics import driver_similarity
    from ..outputs import to_jsonable
    from ..runs import run_by_name, run_settings

    single_threaded()
    row = settings_columns(task)
    request_json = {"scenario": to_jsonable(task.request.scenario),
                    **{k: v.to_dict() if k == "config" else to_jsonable(v)
                       for k, v in vars(task.request).items() if k != "scenario"}}
    try:
        run = run_by_name(task.request)
        metrics, r79, trace = summarize(run)
        if task.reference:
            metrics.update(driver_similarity(trace, _reference(task)))
    except Exception as exc:  # recorded, and the sweep goes on (the module docstring)
        return {**row, "status": "error", "error": f"{type(exc).__name__}: {exc}",
                "settings_json": json.dumps({"request": request_json})}
    settings = {"request": request_json, "sim": to_jsonable(run.result.settings),
                **to_jsonable(run_settings(run))}
    row.update({"status": "ok", "error": "", **scalar_metrics(metrics),
                "metrics_json": json.dumps(to_jsonable(
                    {k: v for k, v in metrics.items() if k not in TIMING_COLUMNS})),
                "r79_json": json.dumps(to_jsonable(r79)),
                "settings_json": json.dumps(settings)})
    for name, values in trace.items():
        row[f"trace_{name}"] = np.asarray(values, dtype=np.float32).tolist()
    return row
