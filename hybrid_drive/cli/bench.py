"""``hybrid-drive bench``: performance figures as JSON."""

from __future__ import annotations

import json
from pathlib import Path

from ._common import InputError, positive_int


def _cmd_bench(args) -> int:
    from ..bench import run_bench, run_env_bench, run_sweep_bench
    from ..sweep import BackendError

    if args.sweep and args.env:
        raise InputError("--sweep and --env each pick one part of the bench; give one")
    if args.env:
        figures = run_env_bench(repeats=args.repeats or 5)
    elif args.sweep:
        try:
            figures = run_sweep_bench(repeats=args.repeats or 3)
        except BackendError as exc:
            raise InputError(str(exc)) from None
    else:
        figures = run_bench(repeats=args.repeats or 5)
    text = json.dumps(figures, indent=2)
    print(text)
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        tmp = args.json.with_name(f".{args.json.name}.tmp")
        tmp.write_text(text + "\n")
        tmp.replace(args.json)
    return 0


def add_commands(sub) -> None:
    """Add this module's commands to the ``hybrid-drive`` subparsers."""
    p = sub.add_parser("bench", help="performance figures as JSON")
    p.add_argument("--json", type=Path, default=None, help="also write the JSON to this file")
    p.add_argument("--repeats", type=positive_int, default=None,
                   help="repetitions per figure; medians are reported (default 5; 3 with "
                        "--sweep)")
    p.add_argument("--sweep", action="store_true",
                   help="only the sweep's throughput: local and Ray backends, 1 and 2 workers")
    p.add_argument("--env", action="store_true",
                   help="only the Gymnasium environment's step against simulate's tick")
    p.set_defaults(func=_cmd_bench)
