"""The run commands: ``demo``, ``config``, ``scenarios``, ``simulate`` and ``compare``."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

from ..models.settings import ARCHITECTURES, PRECISIONS
from ._common import (InputError, add_config_flags, non_negative_int, positive_int,
                      run_config)


def _summary(metrics: dict, out_dir: Path | None) -> str:
    state = "completed" if metrics["completed"] else "NOT completed"
    where = f" -> {out_dir}" if out_dir is not None else ""
    return (f"{metrics['scenario']} / {metrics['controller']} / seed {metrics['seed']}: {state}, "
            f"{metrics['collisions']} collisions, {metrics['lane_departures']} lane departures, "
            f"{metrics['lane_changes']} lane changes, RMS error to target "
            f"{metrics['rms_lateral_error_m']:.2f} m, {metrics['sim_time_s']:.1f} s simulated in "
            f"{metrics['wall_time_s']:.2f} s{where}")


def _run_one(scenario_name: str, controller_name: str, seed: int, out_dir: Path | None,
             perception_name: str = "truth", estimator_name: str | None = None,
             config=None, faults: str = ""):
    """Load, simulate and (optionally) write one run; returns its metrics.

    ``config`` is the run's :class:`~hybrid_drive.config.RunConfig`; ``faults`` is a
    ``--faults`` spec."""
    from ..analysis.metrics import driver_similarity, run_metrics
    from ..config import RunConfig
    from ..outputs import write_run
    from ..runs import RunRequest, run_by_name, run_settings

    if out_dir is not None and out_dir.exists() and not out_dir.is_dir():
        raise InputError(f"--out {out_dir} exists and is not a folder")
    request = RunRequest(scenario_name, controller_name, seed, perception_name, estimator_name,
                         faults, config or RunConfig())
    try:
        run = run_by_name(request)
        metrics = run_metrics(run.result)
        if controller_name != "driver":
            # the same scenario, seed, perception and estimator driven by the driver model,
            # without faults
            reference = run_by_name(dataclasses.replace(request, controller="driver",
                                                        faults=""))
            metrics.update(driver_similarity(run.result.log, reference.result.log))
    except ValueError as exc:  # scenario, controller, policy, perception, fault errors
        raise InputError(str(exc)) from None
    metrics["perception"] = run.perception.name
    metrics["estimator"] = run.estimator.name if run.estimator is not None else "none"
    metrics["faults"] = faults
    if out_dir is not None:
        write_run(run.result, metrics, out_dir, run_settings(run))
    return metrics


DEFAULT_COMPARE_CONTROLLERS = ("driver", "deepdriving", "lqr", "lmpc", "nmpc", "lstm",
                               "arbiter")


def _cmd_compare(args) -> int:
    from ..analysis.compare import grid_requests, run_grid
    from ..analysis.report import write_report
    from ..registry import check_controller_name
    from ..faults import check_controller, parse_faults
    from ..sim import load_scenario

    out = args.out
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise InputError(f"--out {out} exists and is not an empty folder")
    try:
        for name in args.controllers:
            check_controller_name(name)
        for name in args.scenarios:
            load_scenario(name)
        for spec in args.faults or ():
            for controller in args.controllers:
                check_controller(parse_faults(spec), controller)
    except ValueError as exc:  # scenario, controller, policy file, fault spec
        raise InputError(str(exc)) from None
    faults = list(args.faults) if args.faults else [""]
    if args.faults and not args.no_fault_free:
        faults = [""] + faults
    if args.perception == "state" and any(faults):
        raise InputError("--faults needs camera perception (truth, noisy or cnn)")
    requests = grid_requests(args.scenarios, args.controllers, args.seeds, faults,
                             args.perception, args.estimator, run_config(args))
    try:
        runs = run_grid(requests, jobs=args.jobs, reference=not args.no_reference,
                        progress=not args.quiet, baseline=args.baseline_perception)
    except ValueError as exc:
        raise InputError(str(exc)) from None
    command = "hybrid-drive " + " ".join(sys.argv[1:]) if sys.argv[1:2] == ["compare"] else ""
    write_report(runs, out, command)
    collisions = sum(g.metrics["collisions"] for g in runs if not g.reference)
    departures = sum(g.metrics["lane_departures"] for g in runs if not g.reference)
    print(f"hybrid-drive compare: {len(requests)} runs ({len(runs) - len(requests)} driver "
          f"references), {collisions} collisions, {departures} lane departures; report: "
          f"{out / 'report.html'} (and report.md, metrics.csv, lane_changes.csv)")
    return 0


def _cmd_scenarios(args) -> int:
    from ..sim import BUILTIN_SCENARIOS

    for name, sc in BUILTIN_SCENARIOS.items():
        print(f"{name:28s} {sc.description}")
    return 0


def _cmd_simulate(args) -> int:
    metrics = _run_one(args.scenario, args.controller, args.seed, args.out, args.perception,
                       args.estimator, run_config(args), "; ".join(args.faults or ()))
    print(_summary(metrics, args.out))
    return 0


def _cmd_config(args) -> int:
    from ..config import to_toml

    print(to_toml(run_config(args)), end="")
    return 0


def _cmd_demo(args) -> int:
    from ..demo import DemoError, run_demo
    from ..models.perception_cnn import PerceptionError

    config = run_config(args)
    try:
        outcome = run_demo(args.out, args.seed, config, progress=not args.quiet, say=print)
    except (DemoError, PerceptionError) as exc:
        raise InputError(str(exc)) from None
    cameras = (f"; the three camera views with the exact labels and the CNN's reading: "
               f"{outcome.cameras}" if outcome.cameras is not None else "")
    print(f"report: {outcome.report / 'report.html'} (and report.md, metrics.csv, "
          f"lane_changes.csv, figures/){cameras}")
    return 0


def add_commands(sub) -> None:
    """Add this module's commands to the ``hybrid-drive`` subparsers."""
    p = sub.add_parser("demo", help="the main job on the built-in defaults")
    p.add_argument("--out", type=Path, default=Path("hybrid-drive-demo"),
                   help="output folder (default: ./hybrid-drive-demo)")
    p.add_argument("--seed", type=non_negative_int, default=0)
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    add_config_flags(p)
    p.set_defaults(func=_cmd_demo)

    p = sub.add_parser("config", help="the resolved run configuration (every section.key and "
                                      "its value) as TOML")
    add_config_flags(p)
    p.set_defaults(func=_cmd_config)

    p = sub.add_parser("scenarios", help="list the built-in scenarios")
    p.set_defaults(func=_cmd_scenarios)

    p = sub.add_parser("simulate", help="one closed-loop run")
    p.add_argument("--scenario", required=True, help="built-in name or a .toml / .json file")
    p.add_argument("--controller", required=True, help="registered controller name")
    p.add_argument("--perception", choices=["state", "truth", "noisy", "cnn"], default="truth",
                   help="perception mode: truth (default; exact labels of the scene through the "
                        "paper's geometry), noisy (the same with a seeded error model), cnn "
                        "(the three cameras rendered and read by the perception network) or "
                        "state (no cameras: the map from the car's state, fastest)")
    p.add_argument("--estimator", choices=["none", "kf"], default=None,
                   help="lane-state filter between perception and control (default: kf with "
                        "noisy or cnn perception, none otherwise)")
    from ..sim.scenery import CONDITIONS, SCENE_CLASSES

    p.add_argument("--weights", type=Path, default=None,
                   help="perception weights for --perception cnn (default: the committed ones)")
    p.add_argument("--arch", choices=ARCHITECTURES, default=None,
                   help="whose committed weights --perception cnn loads without --weights: the "
                        "row-anchor network (default) or the paper's regression network")
    p.add_argument("--scene-class", choices=SCENE_CLASSES, default=None,
                   help="scenery the cameras see with --perception cnn (default highway)")
    p.add_argument("--condition", choices=CONDITIONS, default=None,
                   help="weather / light with --perception cnn (default clear)")
    p.add_argument("--cnn-precision", choices=PRECISIONS, default=None,
                   help="arithmetic of the network with --perception cnn (default auto: bf16 "
                        "where the CPU has bfloat16 kernels, else fp32)")
    p.add_argument("--faults", action="append", metavar="SPEC",
                   help="inject faults, e.g. 'dropout:views=left,start=10,duration=2' "
                        "(kinds and keys: docs/arbiter-and-faults.md); repeatable")
    p.add_argument("--seed", type=non_negative_int, default=0)
    p.add_argument("--out", type=Path, default=None,
                   help="folder for metrics.json, log.parquet, trajectory.png, settings.json")
    add_config_flags(p)
    p.set_defaults(func=_cmd_simulate)

    p = sub.add_parser("compare", help="a grid of runs and the report comparing the "
                                       "controllers (Markdown, HTML, CSV, figures)")
    p.add_argument("--scenarios", nargs="+", required=True, metavar="SCENARIO")
    p.add_argument("--controllers", nargs="+", default=list(DEFAULT_COMPARE_CONTROLLERS),
                   metavar="CONTROLLER",
                   help=f"default: {' '.join(DEFAULT_COMPARE_CONTROLLERS)}")
    p.add_argument("--seeds", type=positive_int, default=3, help="seeds 0..N-1 (default 3)")
    p.add_argument("--faults", action="append", metavar="SPEC",
                   help="a fault spec; each one given is a column of the grid (repeatable); "
                        "the fault-free runs are added unless --no-fault-free")
    p.add_argument("--no-fault-free", action="store_true",
                   help="with --faults: only the faulty runs")
    p.add_argument("--perception", choices=["state", "truth", "noisy", "cnn"], default="truth")
    p.add_argument("--estimator", choices=["none", "kf"], default=None)
    p.add_argument("--baseline-perception", choices=["state", "truth", "noisy", "cnn"],
                   default=None,
                   help="also run every run on this perception and report each RMS error to "
                        "target over the baseline's (e.g. cnn against truth)")
    p.add_argument("--jobs", type=positive_int, default=1,
                   help="worker processes (default 1; 2 on this 2-core machine)")
    p.add_argument("--no-reference", action="store_true",
                   help="no driver-model reference runs (no DTW / Frechet)")
    p.add_argument("--out", type=Path, required=True, help="new (or empty) folder")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    add_config_flags(p)
    p.set_defaults(func=_cmd_compare)
