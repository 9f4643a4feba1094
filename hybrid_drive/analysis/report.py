"""The compare report: tables and figures a control engineer expects, in Markdown and HTML.

Written by :func:`write_report` into a new folder, atomically (a temporary sibling renamed at
the end): ``metrics.csv`` (one row per run), ``lane_changes.csv`` (UN R79 per lane change),
``report.md``, ``report.html`` and ``figures/*.png``.

Tables (medians over seeds, per controller; per fault spec when the grid has faults):

- safety: runs, collisions, lane departures, completed share, time on the learned policy,
  switches, minimal-risk activations, fallback reasons;
- tracking and smoothness: RMS error to the D_o lane centre, steering-rate RMS, lateral-jerk
  RMS, largest lateral acceleration, SAE J2944 reversal rate (0.6 Hz, 3 degrees);
- human-likeness: DTW and Frechet distance to the driver model on the same scenario and seed;
- UN R79 lane-change test: changes, passed, largest filtered lateral acceleration and jerk,
  longest manoeuvre, per controller and scenario;
- ranking: smoothness (mean rank of steering-rate RMS, lateral-jerk RMS and reversal rate) and
  human-likeness (mean rank of DTW and Frechet), lower is better.

Figures, per scenario (first seed, no faults where there are runs without): trajectories
against the ideal curve (the D_o lane centre), steering and steering rate over time, lateral
acceleration and jerk, and the steering signal's spectrum (Welch).
"""

from __future__ import annotations

import csv
import html
import math
import os
import shutil
import tempfile
from collections import defaultdict
from pathlib import Path

import numpy as np

from .compare import GridRun, scalar_row


def _median(values) -> float:
    vals = [v for v in values if v is not None and isinstance(v, (int, float))
            and math.isfinite(v)]
    return float(np.median(vals)) if vals else math.nan


def _fmt(value, digits: int = 3) -> str:
    if isinstance(value, str):
        return value
    if isinstance(value, (bool, np.bool_)):
        return "yes" if value else "no"
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    return f"{value:.{digits}g}"


def label(g: GridRun, runs: list[GridRun]) -> str:
    """The controller's name, with the perception mode when the runs mix modes."""
    if len({x.request.perception for x in runs}) > 1:
        return f"{g.request.controller} ({g.request.perception})"
    return g.request.controller


def _groups(runs: list[GridRun], by_faults: bool):
    groups = defaultdict(list)
    for g in runs:
        if g.reference:
            continue
        name = label(g, runs)
        key = (name, g.request.faults) if by_faults else (name,)
        groups[key].append(g)
    return groups


def safety_table(runs: list[GridRun], by_faults: bool) -> tuple[list[str], list[list]]:
    """Header and rows of the safety table."""
    head = ["controller"] + (["faults"] if by_faults else []) + [
        "runs", "collisions", "lane departures", "completed", "time on learned",
        "switches (median)", "minimal-risk activations", "fallback reasons (ticks)"]
    rows = []
    for key, gs in _groups(runs, by_faults).items():
        reasons: dict[str, int] = defaultdict(int)
        for g in gs:
            for k, v in g.metrics["fallback_reasons"].items():
                reasons[k] += v
        top = ", ".join(f"{k} {v}" for k, v in sorted(reasons.items(), key=lambda kv: -kv[1])[:4])
        m = [g.metrics for g in gs]
        rows.append(list(key) + _safety_sums(m) + [
            f"{np.mean([x['time_on_learned_fraction'] for x in m]):.1%}",
            _median([x["arbiter_switches"] for x in m]),
            sum(x["minimal_risk_activations"] for x in m), top or "-"])
    return head, rows


def _safety_sums(metrics: list[dict]) -> list:
    """Runs, collisions, lane departures (sums) and the share completed of a group's runs."""
    return [len(metrics), sum(x["collisions"] for x in metrics),
            sum(x["lane_departures"] for x in metrics),
            f"{np.mean([x['completed'] for x in metrics]):.0%}"]


_SMOOTH = (("rms_lateral_error_m", "RMS error [m]"),
           ("rms_error_ratio_to_baseline", "RMS error / baseline's"),
           ("steering_rate_rms_radps", "steering rate RMS [rad/s]"),
           ("lateral_jerk_rms_mps3", "lateral jerk RMS [m/s^3]"),
           ("max_lateral_accel_mps2", "max lateral accel [m/s^2]"),
           ("steering_reversal_rate_per_min", "reversals [1/min]"),
           ("dtw_to_driver_m", "DTW to driver [m]"),
           ("frechet_to_driver_m", "Frechet to driver [m]"))


def tracking_table(runs: list[GridRun], by_faults: bool) -> tuple[list[str], list[list]]:
    """Header and rows of the tracking, smoothness and human-likeness table (medians)."""
    shown = [(k, t) for k, t in _SMOOTH
             if k != "rms_error_ratio_to_baseline" or any(k in g.metrics for g in runs)]
    head = ["controller"] + (["faults"] if by_faults else []) + [t for _, t in shown]
    rows = []
    for key, gs in _groups(runs, by_faults).items():
        rows.append(list(key) + [_median([g.metrics.get(k) for g in gs]) for k, _ in shown])
    return head, rows


def ranking_table(runs: list[GridRun]) -> tuple[list[str], list[list]]:
    """Smoothness and human-likeness ranks of the controllers over the runs without faults
    (all runs if every run has faults)."""
    plain = [g for g in runs if not g.reference and not g.request.faults] or \
        [g for g in runs if not g.reference]
    groups = _groups(plain, False)
    names = [k[0] for k in groups]
    med = {k: {m: _median([g.metrics.get(m) for g in gs]) for m, _ in _SMOOTH}
           for k, gs in zip(names, groups.values())}

    def ranks(metric):
        vals = [med[n][metric] for n in names]
        order = np.argsort([v if math.isfinite(v) else math.inf for v in vals], kind="stable")
        out = np.empty(len(names))
        out[order] = np.arange(1, len(names) + 1)
        return dict(zip(names, out))

    smooth = [ranks(m) for m in ("steering_rate_rms_radps", "lateral_jerk_rms_mps3",
                                 "steering_reversal_rate_per_min")]
    human = [ranks(m) for m in ("dtw_to_driver_m", "frechet_to_driver_m")]
    rows = [[n, float(np.mean([r[n] for r in smooth])), float(np.mean([r[n] for r in human]))]
            for n in names]
    rows.sort(key=lambda r: r[1] + r[2])
    return ["controller", "smoothness rank", "human-likeness rank"], rows


def r79_rows(runs: list[GridRun]) -> list[dict]:
    """One row per lane change of every run (``lane_changes.csv``)."""
    out = []
    for g in runs:
        if g.reference:
            continue
        r = g.request
        for i, lc in enumerate(g.r79):
            out.append({"scenario": r.scenario, "controller": r.controller,
                        "label": label(g, runs), "perception": r.perception, "seed": r.seed,
                        "faults": r.faults, "change": i, **lc})
    return out


def r79_table(runs: list[GridRun]) -> tuple[list[str], list[list]]:
    """UN R79 per controller and scenario."""
    groups = defaultdict(list)
    for row in r79_rows(runs):
        groups[(row["label"], row["scenario"], row["faults"])].append(row)
    head = ["controller", "scenario", "faults", "lane changes", "passed", "max accel [m/s^2]",
            "max jerk [m/s^3]", "longest manoeuvre [s]", "all continuous"]
    rows = []
    for (c, sc, f), rs in sorted(groups.items()):
        rows.append([c, sc, f or "-", len(rs), sum(r["passed"] for r in rs),
                     max(r["max_lateral_accel_mps2"] for r in rs),
                     max(r["max_lateral_jerk_mps3"] for r in rs),
                     max(r["manoeuvre_s"] for r in rs), all(r["continuous"] for r in rs)])
    return head, rows


# --- figures --------------------------------------------------------------------------------

#: Lateral room of the trajectory figure beyond the D_o lane centres the runs aim at [m].
TRAJECTORY_MARGIN_M = 5.0


def _figure_runs(runs: list[GridRun]) -> dict:
    """Per scenario, the first seed's run of every controller and the driver reference; with
    up to three fault specs each faulty run too, with more only the runs without faults."""
    out: dict = defaultdict(dict)
    specs = {g.request.faults for g in runs if g.request.faults}
    for g in runs:
        r = g.request
        name = "driver (reference)" if g.reference else label(g, runs)
        if r.faults and not g.reference:
            if len(specs) > 3:
                continue
            name = f"{name}, {r.faults}"
        have = out[r.scenario].get(name)
        better = have is None or (bool(have.request.faults) and not r.faults) or (
            have.request.faults == r.faults and r.seed < have.request.seed)
        if better:
            out[r.scenario][name] = g
    return out


def write_figures(runs: list[GridRun], folder: Path, max_figures: int | None = None
                  ) -> list[tuple[str, str]]:
    """The figures, of the first ``max_figures`` scenarios (all: None); returns (scenario,
    file name) pairs."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from scipy import signal

    folder.mkdir(parents=True, exist_ok=True)
    written = []
    chosen = list(_figure_runs(runs).items())[:max_figures]
    for index, (scenario, by_name) in enumerate(chosen):
        safe = scenario.replace("/", "_") if len(scenario) <= 80 and "[" not in scenario \
            else f"scenario-{index:03d}"
        fig, axes = plt.subplots(5, 1, figsize=(10, 14))
        ideal_drawn = False
        ideal_range = []
        for name, g in by_name.items():
            tr = g.trace
            dt = float(np.median(np.diff(tr["t"]))) if tr["t"].size > 1 else 0.05
            lw = 2.0 if "driver" in name else 1.2
            axes[0].plot(tr["s"], tr["d"], lw=lw, label=name)
            ideal = tr["d"] - tr["lateral_error"]
            if np.isfinite(ideal).any():
                ideal_range += [float(np.nanmin(ideal)), float(np.nanmax(ideal))]
            if not ideal_drawn:
                axes[0].plot(tr["s"], ideal, "k--", lw=1, label="ideal (D_o lane centre)")
                ideal_drawn = True
            axes[1].plot(tr["t"], np.degrees(tr["steer"]), lw=1, label=name)
            axes[2].plot(tr["t"][1:], np.degrees(np.diff(tr["steer"]) / dt), lw=1, label=name)
            axes[3].plot(tr["t"], tr["lat_accel"], lw=1, label=name)
            axes[3].plot(tr["t"][1:], np.diff(tr["lat_accel"]) / dt * 0.1, lw=0.6, alpha=0.5)
            if tr["steer"].size > 32:
                f, p = signal.welch(tr["steer"], fs=1.0 / dt, nperseg=min(256, tr["steer"].size))
                axes[4].semilogy(f, p + 1e-16, lw=1, label=name)
        title = f"{scenario}: trajectories"
        if ideal_range:  # a trace that leaves the road must not squash the others flat
            low, high = min(ideal_range) - TRAJECTORY_MARGIN_M, max(ideal_range) + \
                TRAJECTORY_MARGIN_M
            if any(np.nanmax(np.abs(np.clip(g.trace["d"], -1e6, 1e6) - 0.5 * (low + high)))
                   > 0.5 * (high - low) for g in by_name.values()):
                title += " (a trace runs off these axes)"
            axes[0].set_ylim(low, high)
        axes[0].set(xlabel="s [m]", ylabel="d [m]", title=title)
        axes[1].set(xlabel="t [s]", ylabel="road-wheel angle [deg]", title="steering")
        axes[2].set(xlabel="t [s]", ylabel="[deg/s]", title="steering rate")
        axes[3].set(xlabel="t [s]", ylabel="[m/s^2]",
                    title="lateral acceleration (thin: jerk / 10 [m/s^3])")
        axes[4].set(xlabel="frequency [Hz]", ylabel="PSD [rad^2/Hz]",
                    title="steering spectrum (Welch)")
        for ax in axes:
            ax.grid(alpha=0.3)
        axes[0].legend(fontsize=7, ncol=3)
        fig.tight_layout()
        name = f"{safe}.png"
        fig.savefig(folder / name, dpi=90)
        plt.close(fig)
        written.append((scenario, name))
    return written


# --- documents ------------------------------------------------------------------------------

def _md_table(head, rows) -> str:
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(_fmt(v) for v in row) + " |" for row in rows]
    return "\n".join(lines)


def _html_table(head, rows) -> str:
    cells = "".join(f"<th>{html.escape(h)}</th>" for h in head)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(_fmt(v))}</td>" for v in row) + "</tr>"
                   for row in rows)
    return f"<table><thead><tr>{cells}</tr></thead><tbody>{body}</tbody></table>"


def scenario_table(runs: list[GridRun]) -> tuple[list[str], list[list]]:
    """Header and rows of the per-scenario safety table (runs without the references)."""
    head = ["scenario", "controller", "runs", "collisions", "lane departures", "completed",
            "lane changes done / begun", "time on learned", "RMS error [m]",
            "RMS error / baseline's"]
    groups: dict = defaultdict(list)
    for g in runs:
        if not g.reference:
            groups[(g.request.scenario, label(g, runs), g.request.faults)].append(g)
    rows = []
    for (scenario, name, faults), gs in groups.items():
        m = [g.metrics for g in gs]
        rows.append([scenario, name + (f", {faults}" if faults else ""), *_safety_sums(m),
                     f"{sum(x['lane_changes'] for x in m)} / "
                     f"{sum(x['lane_changes_started'] for x in m)}",
                     f"{np.mean([x['time_on_learned_fraction'] for x in m]):.1%}",
                     _median([x.get("rms_lateral_error_m") for x in m]),
                     _median([x.get("rms_error_ratio_to_baseline") for x in m])])
    return head, rows


def sections(runs: list[GridRun]) -> list[tuple[str, str, tuple]]:
    """(title, note, (header, rows)) of the report's tables."""
    by_faults = any(g.request.faults for g in runs)
    return [
        ("Safety", "Sums over seeds; time on learned is the mean share of ticks.",
         safety_table(runs, by_faults)),
        ("Safety by scenario", "Sums over seeds; RMS errors are medians over seeds (the "
         "baseline's ratio only with compare --baseline-perception).", scenario_table(runs)),
        ("Tracking, smoothness and human-likeness", "Medians over seeds.",
         tracking_table(runs, by_faults)),
        ("Ranking", "Mean rank over the runs without faults; 1 is best.", ranking_table(runs)),
        ("UN R79 lane-change test (ACSF category C)",
         "Filtered lateral acceleration <= 1 m/s^2, jerk <= 5 m/s^3, manoeuvre < 5 s, one "
         "continuous movement; an emergency avoidance may rightly break them. Per lane change "
         "in lane_changes.csv.", r79_table(runs)),
    ]


def write_report(runs: list[GridRun], out: Path, command: str = "",
                 max_figures: int | None = None, title: str = "hybrid-drive compare",
                 extra_sections: tuple = ()) -> Path:
    """Write the report folder (module docstring); returns ``out``. ``max_figures`` caps the
    scenarios drawn (all: None; a sweep has many variants); ``extra_sections`` are more
    (title, note, (header, rows)) tables after those of :func:`sections`.

    Raises
    ------
    OSError
        If ``out`` exists and is not an empty folder (nothing a user had is touched).
    """
    out = Path(out)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise OSError(f"--out {out} exists and is not an empty folder")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        rows = [scalar_row(g) for g in runs]
        keys = list(dict.fromkeys(k for row in rows for k in row))
        with open(tmp / "metrics.csv", "w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=keys)
            writer.writeheader()
            writer.writerows(rows)
        lc = r79_rows(runs)
        with open(tmp / "lane_changes.csv", "w", newline="") as fh:
            fields = list(lc[0]) if lc else ["scenario", "controller", "seed", "faults"]
            writer = csv.DictWriter(fh, fieldnames=fields)
            writer.writeheader()
            writer.writerows(lc)
        figures = write_figures(runs, tmp / "figures", max_figures)
        secs = sections(runs) + list(extra_sections)
        md = [f"# {title}", ""]
        if command:
            md += [f"`{command}`", ""]
        body = [f"<h1>{html.escape(title)}</h1>"]
        if command:
            body.append(f"<p><code>{html.escape(command)}</code></p>")
        for title, note, (head, table_rows) in secs:
            md += [f"## {title}", "", note, "", _md_table(head, table_rows), ""]
            body += [f"<h2>{html.escape(title)}</h2>", f"<p>{html.escape(note)}</p>",
                     _html_table(head, table_rows)]
        md += ["## Figures", ""]
        body.append("<h2>Figures</h2>")
        drawn = len({g.request.scenario for g in runs})
        if len(figures) < drawn:
            cap = f"The first {len(figures)} of {drawn} scenarios."
            md += [cap, ""]
            body.append(f"<p>{cap}</p>")
        for scenario, name in figures:
            md += [f"### {scenario}", "", f"![{scenario}](figures/{name})", ""]
            body += [f"<h3>{html.escape(scenario)}</h3>",
                     f'<img src="figures/{html.escape(name)}" alt="{html.escape(scenario)}">']
        (tmp / "report.md").write_text("\n".join(md) + "\n")
        style = ("body{font-family:sans-serif;max-width:1200px;margin:auto}"
                 "table{border-collapse:collapse;font-size:13px}"
                 "td,th{border:1px solid #bbb;padding:3px 6px}img{max-width:100%}")
        (tmp / "report.html").write_text(
            f"<!doctype html><html><head><meta charset='utf-8'><title>{html.escape(title)}"
            f"</title><style>{style}</style></head><body>{''.join(body)}</body></html>\n")
        if out.exists():
            out.rmdir()
        os.replace(tmp, out)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return out
