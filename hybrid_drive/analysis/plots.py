"""Figures of a run: the trajectory over the road, like the paper's figure of simulated tracks."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def plot_trajectory(result, path: Path) -> None:
    """Draw road, lane markings, obstacles and the driven path to a PNG.

    Two panels: along the road (s, d), stretched sideways so that lane changes show as in the
    paper's figure (sec. V-B), and the same run in world coordinates at equal scale.

    Parameters
    ----------
    result : hybrid_drive.sim.RunResult
    path : pathlib.Path
        Output PNG file.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Polygon, Rectangle

    road, log = result.road, result.log
    s_log, d_log = log["s"], log["d"]
    s_lo = max(0.0, float(s_log.min()) - 20.0) if s_log.size else 0.0
    s_hi = min(road.length, float(s_log.max()) + 40.0) if s_log.size else road.length
    width = road.lanes * road.lane_width

    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(11, 7), gridspec_kw={"height_ratios": [1, 2]})
    fig.suptitle(f"{result.scenario.name} - {result.controller} - seed {result.seed}")
    ax1.add_patch(Rectangle((s_lo, 0.0), s_hi - s_lo, width, color="0.85", zorder=0))
    for k, kind in enumerate(road.markings):
        style = "-" if kind == "solid" else (0, (6, 6))
        ax1.plot([s_lo, s_hi], [k * road.lane_width] * 2, color="k", lw=1, linestyle=style)
    for ob in result.obstacles:
        if ob.revealed:
            spec = ob.spec
            ax1.add_patch(Rectangle((ob.s - spec.length_m / 2, road.lane_centre_d(spec.lane)
                                     - spec.width_m / 2), spec.length_m, spec.width_m,
                                    color="tab:red", zorder=3))
    ax1.plot(s_log, d_log, color="tab:blue", lw=1.5, label="driven path (CG)", zorder=4)
    target = d_log - log["lateral_error"]
    ax1.plot(s_log, target, color="tab:green", lw=1, linestyle="--", label="target D_o", zorder=4)
    ax1.set_xlim(s_lo, s_hi)
    ax1.set_ylim(-1.0, width + 1.0)
    ax1.set_xlabel("s along the road [m]")
    ax1.set_ylabel("d from right edge [m]")
    ax1.legend(loc="upper right", fontsize=8)

    s_grid = np.linspace(s_lo, s_hi, 400)
    ax2.fill(*_band(road, s_grid, 0.0, width), color="0.85", zorder=0)
    for k, kind in enumerate(road.markings):
        x, y = road.to_cartesian(s_grid, k * road.lane_width)
        ax2.plot(x, y, color="k", lw=0.8, linestyle="-" if kind == "solid" else (0, (6, 6)))
    for ob in result.obstacles:
        if ob.revealed:
            spec = ob.spec
            ss = np.array([ob.s - spec.length_m / 2, ob.s + spec.length_m / 2])
            c = road.lane_centre_d(spec.lane)
            xs, ys = _band(road, ss, c - spec.width_m / 2, c + spec.width_m / 2)
            ax2.add_patch(Polygon(np.column_stack([xs, ys]), color="tab:red", zorder=3))
    ax2.plot(log["x"], log["y"], color="tab:blue", lw=1.2, zorder=4)
    ax2.set_aspect("equal", adjustable="datalim")
    ax2.set_xlabel("x [m]")
    ax2.set_ylabel("y [m]")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _band(road, s: np.ndarray, d_lo: float, d_hi: float):
    """Outline of the strip between two lateral positions along ``s``, world coordinates."""
    x1, y1 = road.to_cartesian(s, d_lo)
    x2, y2 = road.to_cartesian(s[::-1], d_hi)
    return np.concatenate([x1, x2]), np.concatenate([y1, y2])
