"""``hybrid-drive compare``: a grid of runs (scenarios x controllers x seeds [x faults]) and the
report that compares them (:mod:`hybrid_drive.analysis.report`).

Every run of the grid is simulated in a worker process (``jobs`` of them, spawned, so torch and
CasADi start clean), reduced to its metrics, its UN R79 lane-change checks and a trace of the
signals the figures need; the driver model drives each scenario and seed once more without
faults as the reference of the human-likeness measures (DTW and Frechet distance).
"""

from __future__ import annotations

import dataclasses
import math
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from multiprocessing import get_context

import numpy as np

from ..runs import RunRequest

#: Log columns kept for the figures.
TRACE_COLUMNS = ("t", "s", "d", "lateral_error", "steer", "steer_cmd", "lat_accel", "speed")


@dataclass
class GridRun:
    """One finished run of a grid: its request, metrics, R79 checks and trace."""

    request: RunRequest
    metrics: dict
    r79: list
    trace: dict
    reference: bool = False


def grid_requests(scenarios, controllers, seeds: int, faults=("",), perception: str = "truth",
                  estimator: str | None = None, config=None) -> list[RunRequest]:
    """The requests of the grid, scenario-major, every one with the settings ``config``
    (a :class:`~hybrid_drive.config.RunConfig`; None: the defaults)."""
    from ..config import RunConfig

    config = config or RunConfig()
    return [RunRequest(sc, c, seed, perception, estimator, f, config)
            for sc in scenarios for f in faults for c in controllers for seed in range(seeds)]


def trace_of(log: dict) -> dict:
    """The signals of a run log the report's figures need (:data:`TRACE_COLUMNS`, and the
    arbiter's two candidate commands where logged)."""
    trace = {k: np.asarray(log[k], dtype=float) for k in TRACE_COLUMNS}
    for key in ("diag_learned_steer", "diag_mpc_steer"):
        if key in log:
            trace[key] = np.asarray(log[key], dtype=float)
    return trace


def summarize(run) -> tuple[dict, list, dict]:
    """A finished :class:`~hybrid_drive.runs.Run` as (metrics without the R79 list, R79
    checks per lane change, trace)."""
    from .metrics import run_metrics

    metrics = run_metrics(run.result)
    r79 = metrics.pop("r79_lane_changes")
    return metrics, r79, trace_of(run.result.log)


def _run(request: RunRequest, reference: bool = False) -> GridRun:
    from ..runs import run_by_name

    return GridRun(request, *summarize(run_by_name(request)), reference)


def _run_packed(args):
    return _run(*args)


def run_grid(requests: list[RunRequest], jobs: int = 1, reference: bool = True,
             progress: bool = True, baseline: str | None = None) -> list[GridRun]:
    """Simulate ``requests`` (and the driver references) with a progress bar.

    Parameters
    ----------
    requests : list of RunRequest
    jobs : int
        Worker processes (1: in this process).
    reference : bool
        Also drive each (scenario, seed, perception, estimator) with the driver model, without
        faults, and add ``dtw_to_driver_m`` and ``frechet_to_driver_m`` to every run.
    progress : bool
    baseline : str, optional
        A perception mode (say ``truth``): every request is also run on it (its default
        estimator), and each run gets ``baseline_rms_lateral_error_m`` and
        ``rms_error_ratio_to_baseline`` (its RMS error to target over the baseline's); the
        baseline runs themselves are not returned.

    Returns
    -------
    list of GridRun
        The runs in request order, then the references.
    """
    from tqdm import tqdm

    from .metrics import driver_similarity

    work = [(r, False) for r in requests]
    keys = {}
    if reference:
        for r in requests:
            key = (r.scenario, r.seed, r.perception, r.estimator)
            if key not in keys:
                keys[key] = dataclasses.replace(r, controller="driver", faults="")
        work += [(r, True) for r in keys.values()]
    n_main = len(work)
    if baseline is not None:
        work += [(dataclasses.replace(r, perception=baseline, estimator=None), False)
                 for r in requests]
    bar = tqdm(total=len(work), desc="compare", unit="run", disable=not progress)
    if jobs <= 1:
        done = []
        for item in work:
            done.append(_run(*item))
            bar.update()
    else:
        from ..runs import single_threaded

        # one thread per worker: the workers share the cores (two torch pools on two cores
        # slow the network by an order of magnitude)
        with ProcessPoolExecutor(jobs, mp_context=get_context("spawn"),
                                 initializer=single_threaded) as pool:
            done = []
            for out in pool.map(_run_packed, work):
                done.append(out)
                bar.update()
    bar.close()
    for g, base in zip(done[:len(requests)], done[n_main:]):
        rms, ref = g.metrics.get("rms_lateral_error_m"), base.metrics.get("rms_lateral_error_m")
        g.metrics["baseline_rms_lateral_error_m"] = ref
        g.metrics["rms_error_ratio_to_baseline"] = (
            rms / ref if rms is not None and ref and math.isfinite(rms) and math.isfinite(ref)
            else math.nan)
    done = done[:n_main]
    if reference:
        refs = {(g.request.scenario, g.request.seed, g.request.perception, g.request.estimator): g
                for g in done if g.reference}
        for g in done:
            r = g.request
            ref = refs[(r.scenario, r.seed, r.perception, r.estimator)]
            g.metrics.update(driver_similarity(g.trace, ref.trace))
    return done


def scalar_row(g: GridRun) -> dict:
    """One ``metrics.csv`` row: the request and the scalar metrics (fallback reasons as
    ``reason:ticks`` joined by spaces)."""
    r = g.request
    row = {"scenario": r.scenario, "controller": r.controller, "seed": r.seed,
           "faults": r.faults, "perception": r.perception,
           "estimator": r.estimator or "default", "reference": int(g.reference)}
    return {**row, **scalar_metrics(g.metrics)}


def scalar_metrics(metrics: dict) -> dict:
    """The scalar metrics of a run for a table: dicts (fallback reasons) as ``key:value``
    joined by spaces, lists left out, None as NaN; scenario, controller and seed left out."""
    row = {}
    for key, value in metrics.items():
        if key in ("scenario", "controller", "seed"):
            continue
        if isinstance(value, dict):
            row[key] = " ".join(f"{k}:{v}" for k, v in value.items())
        elif isinstance(value, (list, tuple)):
            continue
        elif value is None:
            row[key] = math.nan
        else:
            row[key] = value
    return row
