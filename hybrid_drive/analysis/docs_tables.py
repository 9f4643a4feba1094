"""The results tables of ``docs/``, regenerated from the outputs that measure them.

A table in a page sits between two markers::

    <!-- generated: NAME from `COMMAND`; hybrid-drive docs ... rewrites it -->
    | ... |
    <!-- end: NAME -->

:func:`rewrite_block` replaces what is between them. :func:`bench_table` renders
``hybrid-drive bench --json`` output (the rows and their meanings are :data:`BENCH_ROWS`);
:func:`report_table` copies a section's table from a ``compare`` or ``sweep`` report
(``report.md``). So no figure in the docs is typed by hand: ``hybrid-drive docs bench`` and
``hybrid-drive docs report`` rewrite them.
"""

from __future__ import annotations

import re
from pathlib import Path

#: (keys shown together, meaning) per row of the bench table; the unit follows the key's
#: suffix (:func:`_unit`). A key the bench did not report shows as "-".
BENCH_ROWS = (
    (("sim_realtime_factor", "sim_realtime_factor_min"),
     "simulated s per wall s (median / min), driver on `paper-a`, `--perception state` "
     "(target 1,000)"),
    (("sim_realtime_factor_truth", "sim_realtime_factor_noisy"),
     "the same through the three cameras' labels and eq. 2-6 every tick"),
    (("labels_us", "geometry_us"),
     "exact labels of three views / the basic cognitive map from them, per tick"),
    (("kf_step_us",), "one step of the lane-state Kalman filter"),
    (("nmpc_solve_ms_median", "nmpc_solve_ms_p99"),
     "fast NMPC (real-time iteration), every tick of a closed-loop `paper-a` run (targets "
     "0.3 / 1 ms)"),
    (("mpc_horizon",), "the NMPC's and the linear MPC's horizon: steps x step"),
    (("nmpc_ipopt_ms_median", "nmpc_speedup_vs_ipopt"),
     "the same NMPC with IPOPT (the reference), and the fast one's speed-up over it"),
    (("nmpc_dynamic_solve_ms_median", "nmpc_dynamic_solve_ms_p99"),
     "the fast NMPC on the dynamic single-track prediction model (`nmpc.model = \"dynamic\"`), "
     "the same runs"),
    (("lmpc_solve_ms_median",),
     "OSQP linear MPC on its default dynamic single-track model, same horizon (target 0.1 ms)"),
    (("lmpc_kinematic_solve_ms_median",),
     "the linear MPC on the kinematic bicycle (`lmpc.model = \"kinematic\"`), the same runs"),
    (("lstm_step_ms", "lstm_stateful_step_ms"),
     "one tick of the `lstm` controller (ring buffer of 20 maps, batch 1; target 0.5 ms) / "
     "the same network carrying its hidden state"),
    (("render_fps", "render_fps_2proc"),
     "320x240 images per second, one process / two at once"),
    (("matmul_gflops", "matmul_gflops_bf16"),
     "torch 2048 x 2048 matrix multiply, float32 / bfloat16: the attainable rates, same run"),
    (("perception_arch",), "the network of the perception figures (the committed default)"),
    (("perception_gflop_per_image",), "its floating-point operations per image"),
    (("perception_imgs_per_s", "perception_imgs_per_s_onnx", "perception_imgs_per_s_bf16"),
     "images per second at batch 32: PyTorch float32 / ONNX Runtime / PyTorch bfloat16"),
    (("perception_frame_ms", "perception_frame_ms_onnx", "perception_frame_ms_bf16"),
     "one tick's three views, uint8 images to X (target 5 ms)"),
    (("perception_frame_ms_paper",), "the same for the paper's network, float32"),
    (("perception_efficiency", "perception_efficiency_onnx", "perception_efficiency_bf16"),
     "achieved FLOP/s at batch 32 over the matrix multiply's of the same arithmetic "
     "(target 0.6)"),
    (("sim_realtime_factor_cnn",),
     "the driver on `paper-a` with `--perception cnn` (rendering and the network every tick)"),
    (("control_tick_ms_p99", "control_tick_ms_median", "control_tick_ms_max"),
     "the whole car-side stack for one tick (`Pipeline.step`: three 320x240 images, the "
     "network in float32, the filter, the obstacle tracker, the arbiter with LSTM, NMPC, "
     "emergency NMPC and check), `paper-a` replayed; target p99 10 ms"),
    (("control_tick_ms_p99_bf16", "control_tick_ms_median_bf16", "control_tick_ms_max_bf16"),
     "the same with the network in bfloat16 (what `--perception cnn` runs here)"),
    (("control_tick_ms_p99_onnx", "control_tick_ms_median_onnx", "control_tick_ms_max_onnx"),
     "the same with the network on ONNX Runtime"),
    (("control_tick_ms_p99_without_cnn", "control_tick_ms_median_without_cnn"),
     "the same ticks without the network (hold, eq. 2-6, filter, Algorithms 1-2, arbiter)"),
    (("env_step_us", "env_simulate_tick_us", "env_step_vs_simulate_tick"),
     "the Gymnasium environment's step (`map`, truth) / `simulate`'s tick of the same run "
     "/ ratio (target <= 2)"),
)

#: The rows of the environment's bench (``hybrid-drive bench --env``).
ENV_BENCH_ROWS = (
    (("env_step_us", "env_simulate_tick_us", "env_step_vs_simulate_tick"),
     "the Gymnasium environment's step (`map`, truth, `paper-a`) / `simulate`'s tick of the "
     "same run with the same commands / ratio (target <= 2)"),
    (("python_loop_ns",), "one iteration of a plain Python loop, the machine's speed"),
)

#: The rows of the sweep bench (``hybrid-drive bench --sweep``).
SWEEP_BENCH_ROWS = (
    (("sweep_workload",), "the runs each configuration drives"),
    (("sweep_local_runs_per_s_1", "sweep_local_runs_per_s_2", "sweep_local_speedup_2"),
     "runs/s of the whole command (pool start included), local pool: 1 worker / 2 / ratio"),
    (("sweep_ray_runs_per_s_1", "sweep_ray_runs_per_s_2", "sweep_ray_speedup_2"),
     "the same with Ray (its start included)"),
    (("sweep_local_steady_runs_per_s_1", "sweep_local_steady_runs_per_s_2",
      "sweep_local_steady_speedup_2"),
     "runs/s after every worker's first run, local pool: 1 worker / 2 / ratio"),
    (("sweep_ray_steady_runs_per_s_1", "sweep_ray_steady_runs_per_s_2",
      "sweep_ray_steady_speedup_2"), "the same with Ray"),
    (("sweep_ray_startup_s",), "Ray's start-up (it starts its workers then) [s]"),
    (("sweep_ray_overhead_per_run_ms_1", "sweep_ray_overhead_per_run_ms_2"),
     "Ray's worker time per run over the local pool's, from the steady rates, 1 / 2 workers"),
)

#: (row label, key of ``overall`` (or ``beside``: the 0-10 m range bin; ``ROAD/KEY``: that key
#: of ``by_road``'s row ROAD), format (a share in percent, pixels, a ratio, radians), target,
#: the paper's RVD figure) per row of the held-out perception table.
PERCEPTION_ROWS = (
    ("boundary precision at 5 px", "boundary_precision_5px", "pct", ">= 95 %", "87.1-99.9 %"),
    ("boundary recall at 5 px", "boundary_recall_5px", "pct", "", ""),
    ("boundary precision at 10 px", "boundary_precision_10px", "pct", "", ""),
    ("median lane-point error [px]", "lane_point_error_px_median", "px", "<= 1.5", ""),
    ("heading read (slope on the true)", "heading_read_slope", "ratio", "0.95-1.05", ""),
    ("heading bias in left curves [rad]", "left curve/heading_bias_rad_median", "rad", "", ""),
    ("heading bias in right curves [rad]", "right curve/heading_bias_rad_median", "rad", "", ""),
    ("free-space F1", "free_space_f1", "pct", ">= 97 %", "95.6-99.0 %"),
    ("free-space F1 of the exact labels (ceiling)", "free_space_f1_labels", "pct", "", ""),
    ("obstacle detection within 60 m", "obstacle_detection_near", "pct", ">= 97 %", ""),
    ("obstacles beside the car (0-10 m) detected", "beside", "pct", "", ""),
    ("false alarms (obstacle-free views)", "obstacle_false_alarm_rate", "pct", "<= 1 %", ""),
    ("false alarms placed within 60 m", "obstacle_false_alarm_rate_near", "pct", "", ""),
    ("obstacle flag accuracy (all ranges)", "obstacle_accuracy", "pct", "", ""),
    ("median contact-row error [px]", "obstacle_error_px_median", "px", "<= 0.5", ""),
    ("median distance error (detections)", "obstacle_rel_error_median", "pct", "", ""),
)


class DocsError(ValueError):
    """A page without the block's markers, or an input without the table asked for."""


def _unit(key: str) -> str:
    if "_us" in key:
        return " us"
    if "_ms" in key:
        return " ms"
    if key.endswith("_ns"):
        return " ns"
    return ""


def _number(value) -> str:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return str(value)
    if abs(value) >= 1000:
        return f"{value:,.1f}"
    return f"{value:.4g}" if abs(value) < 1 else f"{value:.3g}" if abs(value) < 10 \
        else f"{value:.1f}"


def bench_part(figures: dict) -> tuple[str, tuple] | None:
    """(the ``hybrid-drive bench`` flag, the table's rows) of one bench output: ``--sweep``
    (:data:`SWEEP_BENCH_ROWS`), the whole bench (:data:`BENCH_ROWS`, which holds the
    environment's figures too) or ``--env`` (:data:`ENV_BENCH_ROWS`), told apart by a key only
    that part writes; None for anything else."""
    for key, flag, rows in (("sweep_workload", " --sweep", SWEEP_BENCH_ROWS),
                            ("sim_realtime_factor", "", BENCH_ROWS),
                            ("env_step_us", " --env", ENV_BENCH_ROWS)):
        if key in figures:
            return flag, rows
    return None


def bench_table(figures: dict) -> str:
    """The bench table (Markdown) of one ``hybrid-drive bench --json`` output
    (:func:`bench_part`)."""
    lines = ["| figure | value | meaning |", "|---|---|---|"]
    _, rows = bench_part(figures) or ("", ENV_BENCH_ROWS)
    for keys, meaning in rows:
        shown = " / ".join("-" if figures.get(k) is None else _number(figures[k]) + _unit(k)
                           for k in keys)
        lines.append(f"| {' / '.join(f'`{k}`' for k in keys)} | {shown} | {meaning} |")
    machine = figures.get("machine")
    if isinstance(machine, dict):
        lines.append("")
        lines.append(f"{machine.get('cpus', '?')} CPUs, Python {machine.get('python', '?')}, "
                     f"{machine.get('platform', '?')}; medians over "
                     f"{figures.get('repeats', '?')} repeats.")
    return "\n".join(lines)


def perception_table(evaluations: list[tuple[str, dict]]) -> str:
    """The held-out perception table (Markdown): one column per ``(label, perception.json)``
    of ``hybrid-drive evaluate perception``, then the target and the paper's figure."""
    head = "| figure (all rows of the table) | " + " | ".join(label for label, _ in evaluations)
    lines = [head + " | target | paper (RVD) |",
             "|---" * (len(evaluations) + 3) + "|"]
    for label, key, kind, target, paper in PERCEPTION_ROWS:
        cells = []
        for _, report in evaluations:
            if key == "beside":
                near = [b for b in report.get("range_errors", ()) if b["range_m"][0] == 0.0]
                value = near[0]["detection_rate"] if near else None
            elif "/" in key:
                road, name = key.split("/")
                value = report.get("by_road", {}).get(road, {}).get(name)
            else:
                value = report.get("overall", {}).get(key)
            formats = {"pct": lambda v: f"{100 * v:.1f} %", "px": lambda v: f"{v:.2f}",
                       "ratio": lambda v: f"{v:.3f}", "rad": lambda v: f"{v:+.4f}"}
            cells.append("-" if value is None else formats[kind](value))
        lines.append(f"| {label} | " + " | ".join(cells) + f" | {target} | {paper} |")
    return "\n".join(lines)


#: Aggregations of :func:`sweep_table`: over the rows of a group.
AGGREGATIONS = ("count", "sum", "median", "mean", "min", "max", "share")


def parse_metric(text: str) -> tuple[str, str, str]:
    """``LABEL=COLUMN:AGG`` -> (label, column, aggregation).

    Raises
    ------
    DocsError
    """
    label, sep, rest = text.partition("=")
    column, colon, agg = rest.partition(":")
    if not (sep and colon and label and column) or agg not in AGGREGATIONS:
        raise DocsError(f"--metric {text!r}: expected LABEL=COLUMN:AGG with AGG one of "
                        f"{', '.join(AGGREGATIONS)}")
    return label, column, agg


def sweep_table(folder: Path, by: list[str], metrics: list[tuple[str, str, str]],
                where: dict | None = None) -> str:
    """A table of a sweep's finished ``ok`` rows (those whose ``where`` columns have the given
    text, if any): one row per combination of the ``by`` columns (in the sweep's order), one
    column per ``(label, column, aggregation)``; NaN values are left out of a median, mean,
    min or max; ``share`` is the mean of a flag in %.

    Raises
    ------
    DocsError
        No results, or a column the results lack.
    """
    import numpy as np

    from ..sweep.store import read_rows

    table = read_rows(Path(folder))
    if table.num_rows == 0 or "status" not in table.column_names:
        raise DocsError(f"{folder} holds no sweep results")
    where = where or {}
    missing = [c for c in [*by, *(m[1] for m in metrics), *where]
               if c not in table.column_names]
    if missing:
        raise DocsError(f"the results in {folder} have no column {missing[0]!r}")
    rows = [r for r in table.to_pylist() if r["status"] == "ok"
            and all(str(r[c]) == v for c, v in where.items())]
    groups: dict[tuple, list] = {}
    for r in rows:
        groups.setdefault(tuple(r[c] for c in by), []).append(r)
    lines = ["| " + " | ".join([*by, *(m[0] for m in metrics)]) + " |",
             "|---" * (len(by) + len(metrics)) + "|"]
    for key, members in groups.items():
        cells = [str(k) if k not in ("", None) else "none" for k in key]
        for _, column, agg in metrics:
            values = [r[column] for r in members]
            if agg == "count":
                cells.append(str(len(values)))
                continue
            x = np.array([np.nan if v is None else float(v) for v in values])
            if agg == "sum":
                cells.append(_number(float(np.nansum(x))).removesuffix(".0"))
            elif agg == "share":
                cells.append(f"{100 * float(np.nanmean(x)):.1f} %")
            else:
                x = x[np.isfinite(x)]
                value = getattr(np, agg)(x) if x.size else None
                cells.append("-" if value is None else _number(float(value)))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def recipe_table(meta: dict) -> str:
    """The stage times (Markdown) of ``hybrid-drive train perception-loop``, from the
    weights' JSON (its ``stages`` and ``recipe``).

    Raises
    ------
    DocsError
        A JSON without stages (weights not made by the recipe).
    """
    stages = meta.get("stages")
    if not stages:
        raise DocsError("the weights' JSON has no stages (not made by train perception-loop)")
    recipe = meta.get("recipe", {})
    epochs = {0: recipe.get("base_epochs")}
    lines = ["| stage | minutes |", "|---|---|"]
    for st in stages:
        name = st["stage"]
        if name.endswith("training") and recipe:
            n = epochs[0] if name.startswith("round 0") else recipe.get("round_epochs")
            # the epochs are a most: the clock budget may end a round first
            name = (f"{name} ({st['epochs']} of at most {n} epochs)" if "epochs" in st
                    else f"{name} (at most {n} epochs)")
        lines.append(f"| {name}{' (skipped: resumed)' if st.get('skipped') else ''} | "
                     f"{st['seconds'] / 60:.1f} |")
    lines.append(f"| **all** | {sum(st['seconds'] for st in stages) / 60:.1f} |")
    return "\n".join(lines)


def report_table(report_md: Path, section: str) -> str:
    """The first table under the heading ``## SECTION`` of a compare / sweep ``report.md``,
    with the paragraph before it.

    Raises
    ------
    DocsError
        No such file, heading or table.
    """
    try:
        text = Path(report_md).read_text(encoding="utf-8")
    except OSError as exc:
        raise DocsError(f"cannot read {report_md}: {exc}") from None
    m = re.search(rf"^## {re.escape(section)}\n(.*?)(?=^## |\Z)", text, re.M | re.S)
    if m is None:
        raise DocsError(f"{report_md} has no section '## {section}'")
    body = m.group(1).strip()
    if "\n|" not in "\n" + body:
        raise DocsError(f"section '{section}' of {report_md} holds no table")
    return body


def rewrite_block(page: Path, name: str, text: str, source: str) -> None:
    """Replace the generated block ``name`` of ``page`` with ``text`` (atomically).

    Raises
    ------
    DocsError
        The page lacks the block's markers.
    """
    page = Path(page)
    try:
        content = page.read_text(encoding="utf-8")
    except OSError as exc:
        raise DocsError(f"cannot read {page}: {exc}") from None
    pattern = re.compile(rf"^<!-- generated: {re.escape(name)} .*?-->\n.*?^<!-- end: "
                         rf"{re.escape(name)} -->$", re.M | re.S)
    if not pattern.search(content):
        raise DocsError(f"{page} has no block '<!-- generated: {name} ... -->' ... "
                        f"'<!-- end: {name} -->'")
    block = (f"<!-- generated: {name} from {source}; do not edit by hand -->\n{text.strip()}\n"
             f"<!-- end: {name} -->")
    new = pattern.sub(lambda _: block, content, count=1)
    tmp = page.with_name(f".{page.name}.tmp")
    tmp.write_text(new, encoding="utf-8")
    tmp.replace(page)
