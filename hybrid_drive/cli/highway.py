"""``hybrid-drive highway``: our controllers on highway-env's car beside its own lane change."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

from ._common import InputError

DEFAULT_DRIVERS = ("highway-env", "driver", "lqr", "lmpc", "nmpc", "lstm", "arbiter")


def _cell(value) -> str:
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return "-" if not math.isfinite(value) else f"{value:.3g}"
    return str(value)


def _cmd_highway(args) -> int:
    try:
        from ..envs.highway import OWN, highway_lane_change
    except ImportError as exc:
        raise InputError(f"hybrid-drive highway needs highway-env (pip install "
                         f"'hybrid-drive[peers]'): {exc}") from None
    from ..registry import check_controller_name

    out = args.out
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise InputError(f"--out {out} exists and is not an empty folder")
    for name in args.controllers:
        if name != OWN:
            try:
                check_controller_name(name)
            except ValueError as exc:
                raise InputError(str(exc)) from None
    for kmh in args.speeds:
        if not (math.isfinite(kmh) and 10 <= kmh <= 130):
            raise InputError(f"--speeds must be in [10, 130] km/h, got {kmh:g}")
    from tqdm import tqdm

    rows = []
    jobs = [(name, kmh) for kmh in args.speeds for name in args.controllers]
    for name, kmh in tqdm(jobs, desc="highway-env lane changes", disable=args.quiet):
        rows.append({"speed_kmh": kmh, **highway_lane_change(name, kmh / 3.6).metrics()})
    command = "hybrid-drive " + " ".join(sys.argv[1:]) if sys.argv[1:2] == ["highway"] else ""
    columns = (("driver", "driver"), ("speed_kmh", "speed [km/h]"),
               ("lane_change_s", "lane change [s]"), ("manoeuvre_s", "R79 manoeuvre [s]"),
               ("max_lateral_accel_mps2", "max lateral accel [m/s^2]"),
               ("max_lateral_jerk_mps3", "max lateral jerk [m/s^3]"),
               ("r79_passed", "R79 passed"))
    lines = ["# hybrid-drive highway", "", f"`{command}`" if command else "", "",
             "## Lane change on highway-env's car", "",
             "One left change on a straight two-lane road (4 m lanes) without traffic, "
             "commanded at 2 s; lane change: from the command to the target lane's centre "
             "within 0.2 m; R79: UN R79's lane-change test (filtered lateral acceleration "
             "<= 1 m/s^2, jerk <= 5 m/s^3, manoeuvre < 5 s, one movement).", "",
             "| " + " | ".join(h for _, h in columns) + " |",
             "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(_cell(r[k]) for k, _ in columns) + " |" for r in rows]
    out.mkdir(parents=True, exist_ok=True)
    (out / "highway.json").write_text(json.dumps(rows, indent=2) + "\n")
    (out / "report.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines[6:]))
    return 0


def add_commands(sub) -> None:
    """Add this module's commands to the ``hybrid-drive`` subparsers."""
    p = sub.add_parser("highway", help="our controllers on highway-env's car beside its own "
                                       "lane change (needs the .[peers] extra)")
    p.add_argument("--controllers", nargs="+", default=list(DEFAULT_DRIVERS),
                   help="highway-env (its own lane change) and our controllers, registered "
                        "names or policy:FILE (default: " + " ".join(DEFAULT_DRIVERS) + ")")
    p.add_argument("--speeds", nargs="+", type=float, default=[40.0, 90.0],
                   help="constant speeds [km/h] (default 40 90)")
    p.add_argument("--out", type=Path, required=True,
                   help="folder for report.md and highway.json (new or empty)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_highway)
