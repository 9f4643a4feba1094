"""``hybrid-drive sweep``: a sweep file's runs, locally or on a Ray cluster."""

from __future__ import annotations

import os
import sys
from pathlib import Path

from ._common import InputError, non_negative_int


def _interrupt(signum, frame):
    raise KeyboardInterrupt


def _cmd_sweep(args) -> int:
    import signal

    from ..sweep import BackendError, SpecError, SweepError, load_spec, run_sweep
    from ..sweep import write_sweep_report

    # SIGTERM (a scheduler, a plain kill) stops the sweep as Ctrl-C does: workers stopped,
    # finished rows kept
    previous = signal.signal(signal.SIGTERM, _interrupt)
    try:
        spec = load_spec(args.spec)
        jobs = args.jobs
        if jobs is None:
            jobs = 0 if args.address else os.cpu_count() or 1
        elif jobs == 0 and not args.address:
            raise SweepError("--jobs 0 applies to --address only (all the cluster's CPUs)")
        outcome = run_sweep(spec, args.out, args.backend, jobs, args.address, args.resume,
                            progress=not args.quiet)
    except (SpecError, SweepError, BackendError) as exc:
        raise InputError(str(exc)) from None
    except KeyboardInterrupt:
        print(f"hybrid-drive sweep: interrupted; the finished runs are in {args.out / 'runs'}; "
              f"'--resume' continues", file=sys.stderr)
        return 130
    finally:
        signal.signal(signal.SIGTERM, previous)
    command = "hybrid-drive " + " ".join(sys.argv[1:]) if sys.argv[1:2] == ["sweep"] else ""
    report = write_sweep_report(args.out, command)
    lost = (f"; {len(outcome.lost)} runs lost to dead workers (run again with --resume)"
            if outcome.lost else "")
    if outcome.restarts:
        lost += f"; workers died {outcome.restarts} times, their runs were run again"
    print(f"hybrid-drive sweep: {outcome.total} runs ({outcome.skipped} done before, "
          f"{outcome.finished} now in {outcome.wall_s:.1f} s, {outcome.errors} raised: "
          f"status and error columns){lost}; results: {args.out / 'results.parquet'}, "
          f"report: {report / 'report.html'}")
    return 1 if outcome.lost else 0


def add_commands(sub) -> None:
    """Add this module's commands to the ``hybrid-drive`` subparsers."""
    p = sub.add_parser("sweep", help="a sweep file's runs (scenarios x parameters x faults x "
                                     "controllers x seeds) on this machine or a Ray cluster, "
                                     "into a resumable Parquet data set and a report")
    p.add_argument("--spec", type=Path, required=True,
                   help="sweep file (.toml or .json; keys: docs/sweeps.md)")
    p.add_argument("--out", type=Path, required=True,
                   help="new (or empty) folder; with --resume, the sweep's folder")
    p.add_argument("--backend", choices=["local", "ray"], default="local",
                   help="local: a process pool here (default); ray: one Ray task per run")
    p.add_argument("--address", default=None,
                   help="Ray cluster address (HOST:PORT, ray://HOST:PORT or auto); without "
                        "it --backend ray starts a local Ray")
    p.add_argument("--jobs", type=non_negative_int, default=None,
                   help="worker processes, or the local Ray's CPUs (default: this machine's "
                        "CPUs); with --address, the runs to keep going (default 0: all the "
                        "cluster's CPUs)")
    p.add_argument("--resume", action="store_true",
                   help="continue the sweep in --out: only the runs without a row")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_sweep)
