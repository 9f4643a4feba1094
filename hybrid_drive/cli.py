"""The ``hybrid-drive`` command line (its contract: docs/design.md, "The command line").

Bad input (unknown names, malformed files, impossible values) ends with one line on stderr that
names the problem and exit code 2, before anything is written.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
from pathlib import Path

EXIT_BAD_INPUT = 2


class InputError(Exception):
    """Bad input from the user; the message is printed as is."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2, no usage dump
        raise InputError(message)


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
    from .config import RunConfig

    from .analysis.metrics import driver_similarity, run_metrics
    from .outputs import write_run
    from .runs import RunRequest, run_by_name, run_settings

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
    from .analysis.compare import grid_requests, run_grid
    from .analysis.report import write_report
    from .registry import controller_names
    from .faults import FaultSpecError, check_controller, parse_faults
    from .sim import ScenarioError, load_scenario

    out = args.out
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise InputError(f"--out {out} exists and is not an empty folder")
    known = controller_names()
    for name in args.controllers:
        if name not in known:
            raise InputError(f"unknown controller {name!r} (available: {', '.join(known)})")
    try:
        for name in args.scenarios:
            load_scenario(name)
        for spec in args.faults or ():
            for controller in args.controllers:
                check_controller(parse_faults(spec), controller)
    except (ScenarioError, FaultSpecError) as exc:
        raise InputError(str(exc)) from None
    faults = list(args.faults) if args.faults else [""]
    if args.faults and not args.no_fault_free:
        faults = [""] + faults
    if args.perception == "state" and any(faults):
        raise InputError("--faults needs camera perception (truth, noisy or cnn)")
    requests = grid_requests(args.scenarios, args.controllers, args.seeds, faults,
                             args.perception, args.estimator, _config(args))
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


def _interrupt(signum, frame):
    raise KeyboardInterrupt


def _cmd_sweep(args) -> int:
    import signal

    from .sweep import BackendError, SpecError, SweepError, load_spec, run_sweep
    from .sweep import write_sweep_report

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


def _cmd_scenarios(args) -> int:
    from .sim import BUILTIN_SCENARIOS

    for name, sc in BUILTIN_SCENARIOS.items():
        print(f"{name:28s} {sc.description}")
    return 0


def _config(args):
    """The run's :class:`~hybrid_drive.config.RunConfig`: ``--config FILE``, then the
    perception flags of ``simulate`` (``cnn.*`` keys), then every ``--set`` in order."""
    from .config import ConfigError, RunConfig, load_config, parse_assignment

    try:
        config = load_config(args.config) if args.config is not None else RunConfig()
        flags = {}
        for flag, key in (("weights", "cnn.weights"), ("scene_class", "cnn.scene_class"),
                          ("condition", "cnn.condition"), ("arch", "cnn.arch"),
                          ("cnn_precision", "cnn.precision")):
            value = getattr(args, flag, None)
            if value is not None:
                if args.perception != "cnn":
                    raise InputError(f"--{flag.replace('_', '-')} applies to --perception cnn "
                                     f"only")
                flags[key] = str(value)
        config = config.with_values(flags)
        return config.with_values(dict(parse_assignment(a) for a in args.set or ()))
    except ConfigError as exc:
        raise InputError(str(exc)) from None


def _cmd_simulate(args) -> int:
    metrics = _run_one(args.scenario, args.controller, args.seed, args.out, args.perception,
                       args.estimator, _config(args), "; ".join(args.faults or ()))
    print(_summary(metrics, args.out))
    return 0


DEMO_FAULT = "policy-saturated:start=10,duration=2"


def _cmd_demo(args) -> int:
    from .analysis.compare import run_grid
    from .analysis.report import write_report
    from .runs import RunRequest

    out = args.out
    report = out / "report"
    if out.exists() and not out.is_dir():
        raise InputError(f"--out {out} exists and is not a folder")
    if report.exists() and (not report.is_dir() or (any(report.iterdir())
                                                    and not (report / "report.md").exists())):
        raise InputError(f"{report} exists and does not hold an earlier demo report")
    print("hybrid-drive demo: the whole pipeline on the paper's scenario (a) (two lanes, "
          "40 km/h, stopped cars appear ahead): three rendered cameras -> perception CNN -> "
          "eq. 2-6 -> Kalman filter -> Algorithms 1-2 -> LSTM and NMPC side by side -> "
          "Simplex arbiter; then the same on exact camera labels, and with a fault injected "
          f"into the learned policy ({DEMO_FAULT}), guarded and unguarded.")
    seed, config = args.seed, _config(args)
    requests = [RunRequest("paper-a", "arbiter", seed, "cnn", "kf", "", config),
                RunRequest("paper-a", "arbiter", seed, "truth", "kf", "", config),
                RunRequest("paper-a", "arbiter", seed, "truth", "kf", DEMO_FAULT, config),
                RunRequest("paper-a", "arbiter-learned-only", seed, "truth", "kf", DEMO_FAULT,
                           config)]
    runs = run_grid(requests, jobs=2, progress=not args.quiet)
    for g in runs:
        if g.reference:
            continue
        r, m = g.request, g.metrics
        state = "completed" if m["completed"] else "NOT completed"
        print(f"  {r.scenario} / {r.controller} / {r.perception} perception"
              f"{' / faults ' + r.faults if r.faults else ''}: {state}, {m['collisions']} "
              f"collisions, {m['lane_departures']} lane departures, "
              f"{m['time_on_learned_fraction']:.0%} of ticks on the LSTM, "
              f"{m['arbiter_switches']} switches, {m['minimal_risk_activations']} minimal-risk "
              f"manoeuvres")
        if r.perception == "cnn" and (m["collisions"] or m["lane_departures"]):
            print("    the perception network misread the scene (its accuracy and closed-loop "
                  "figures: docs/perception.md); the arbiter checks paths against the lanes "
                  "and obstacles perception reports, and cannot avoid what it does not")
    if report.exists() and any(report.iterdir()):
        import shutil

        shutil.rmtree(report)  # an earlier demo's report (checked above)
    command = "hybrid-drive demo" + (f" --seed {seed}" if seed else "")
    write_report(runs, report, command)
    cameras = out / "paper-a" / "cameras.png"
    _demo_cameras(seed, cameras, _load_perception(None))
    print(f"report: {report / 'report.html'} (and report.md, metrics.csv, lane_changes.csv, "
          f"figures/); the three camera views with the exact labels and the CNN's reading: "
          f"{cameras}")
    return 0


def _demo_cameras(seed: int, out: Path, model) -> None:
    """The three camera views of paper-a at the tick the first obstacle is 50 m ahead or less,
    with the exact labels and the perception network's reading of the same images."""
    import cv2
    import numpy as np

    from .analysis.perception_eval import draw_prediction
    from .registry import make_controller
    from .models.perception_cnn import outputs_to_percepts
    from .sim import BUILTIN_SCENARIOS, simulate
    from .sim.labels import exact_labels
    from .sim.render import Renderer
    from .sim.scenery import make_scenery

    seen = []

    def observe(record):
        if not seen and record.cmap.o_c <= 50.0:
            seen.append(record)

    result = simulate(BUILTIN_SCENARIOS["paper-a"], make_controller("driver"), seed=seed,
                      observer=observe)
    if not seen:
        return
    record = seen[0]
    from .camera import CameraRig

    rig = CameraRig()
    scenery = make_scenery(result.road, "highway", "clear", np.random.default_rng(seed),
                           traffic=False)
    images = Renderer(rig, scenery).render(record.scene, np.random.default_rng(0))
    truth = exact_labels(record.scene, rig)
    pred = outputs_to_percepts(model.outputs(images), model.arch)[0]
    sheet = np.hstack([draw_prediction(images[v], truth, pred, v) for v in range(3)])
    cv2.putText(sheet, f"paper-a t = {record.t:.1f} s, O_C = {record.cmap.o_c:.1f} m", (8, 16),
                cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1, cv2.LINE_AA)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.stem}.tmp.png")
    if not cv2.imwrite(str(tmp), sheet):
        raise OSError(f"cannot write {out}")
    tmp.replace(out)


def _cmd_bench(args) -> int:
    from .bench import run_bench, run_sweep_bench
    from .sweep import BackendError

    if args.sweep:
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


def _cmd_dataset_generate(args) -> int:
    from .dataset import GenerateSettings, generate_dataset

    try:
        settings = GenerateSettings(frames=args.frames, seed=args.seed,
                                    scene_classes=tuple(args.scenes),
                                    conditions=tuple(args.conditions),
                                    augment_fraction=args.augment_fraction,
                                    drive_s=args.drive_s,
                                    frame_interval_s=args.frame_interval,
                                    perturb_fraction=args.perturb_fraction,
                                    loop_controllers=tuple(args.loop_controllers or ()),
                                    loop_weights=(str(args.loop_weights)
                                                  if args.loop_weights else None))
    except ValueError as exc:
        raise InputError(str(exc)) from None
    try:
        n = generate_dataset(args.out, settings, progress=not args.quiet)
    except FileExistsError as exc:
        raise InputError(str(exc)) from None
    print(f"wrote {n} frames ({3 * n} images) to {args.out}")
    return 0


def _open_dataset(path: Path):
    from .dataset import DatasetError, open_dataset

    try:
        return open_dataset(path)
    except DatasetError as exc:
        raise InputError(str(exc)) from None


def _cmd_dataset_show(args) -> int:
    from .dataset import DatasetError
    from .dataset.show import show_frame

    recording = _open_dataset(args.data)
    try:
        show_frame(recording, args.index, args.out)
    except (DatasetError, IndexError, ValueError) as exc:
        raise InputError(str(exc)) from None
    print(f"wrote {args.out}")
    return 0


def _cmd_dataset_check(args) -> int:
    from collections import Counter

    from .dataset import DatasetError

    recording = _open_dataset(args.data)
    try:
        recording.verify_images(progress=not args.quiet)
    except DatasetError as exc:
        raise InputError(str(exc)) from None
    table = recording.table
    print(f"{args.data}: {len(recording)} frames, "
          f"{'labelled' if recording.labelled else 'no labels'}, "
          f"{'with' if 'mask_left' in table else 'without'} free-space masks, images "
          f"{recording.rig.image_size[0]}x{recording.rig.image_size[1]}")
    for key in ("scene_class", "condition"):
        if key in table:
            counts = Counter(str(v) for v in table[key])
            print(f"  {key}: " + ", ".join(f"{k} {n}" for k, n in sorted(counts.items())))
    return 0


def _cmd_train_policy(args) -> int:
    from .models.train_policy import PolicyTrainSettings, train_policy

    try:
        settings = PolicyTrainSettings(runs_per_scenario=args.runs, epochs=args.epochs,
                                       seed=args.seed, recovery_fraction=args.recovery_fraction,
                                       lane_change_weight=args.lane_change_weight)
    except ValueError as exc:
        raise InputError(str(exc)) from None
    if args.out.suffix != ".pt":
        raise InputError(f"--out {args.out} must end in .pt")
    report = train_policy(args.out, settings, resume=args.resume, progress=not args.quiet)
    print(f"wrote {args.out} and {args.out.with_suffix('.json')}: {report['train_windows']} "
          f"training windows, best validation loss {report['best_validation_loss']:.4f} "
          f"{report['loss_unit']}, {report['wall_time_s']:.0f} s")
    return 0


def _cmd_train_perception(args) -> int:
    from .dataset import DatasetError
    from .models.perception_cnn import PerceptionError
    from .models.train_perception import PerceptionTrainSettings, train_perception

    try:
        settings = PerceptionTrainSettings(arch=args.arch, epochs=args.epochs,
                                           max_minutes=args.max_minutes,
                                           shared=not args.per_view,
                                           precision=args.precision, seed=args.seed)
    except ValueError as exc:
        raise InputError(str(exc)) from None
    if args.out.suffix != ".pt":
        raise InputError(f"--out {args.out} must end in .pt")
    try:
        report = train_perception(args.data, args.out, settings, resume=args.resume,
                                  progress=not args.quiet, init=args.init)
    except (DatasetError, PerceptionError) as exc:
        raise InputError(str(exc)) from None
    last = report["history"][-1]
    print(f"wrote {args.out} and {args.out.with_suffix('.json')}: {report['train_images']} "
          f"training images, {len(report['history'])} epochs ({report['stopped']}), "
          f"validation: lane points {last['lane_point_error_px_median']:.2f} px, obstacle "
          f"distance {100 * last['obstacle_rel_error_median']:.1f} % (medians), "
          f"{report['wall_time_s'] / 60:.1f} min")
    return 0


def _cmd_train_perception_loop(args) -> int:
    from .dataset import DatasetError
    from .models.perception_cnn import PerceptionError
    from .models.perception_loop import LoopRecipe, train_perception_loop

    try:
        recipe = LoopRecipe(base_frames=args.base_frames, loop_frames=args.loop_frames,
                            rounds=args.rounds, base_epochs=args.base_epochs,
                            round_epochs=args.round_epochs, base_minutes=args.base_minutes,
                            round_minutes=args.round_minutes, seed=args.seed)
    except ValueError as exc:
        raise InputError(str(exc)) from None
    if args.out.suffix != ".pt":
        raise InputError(f"--out {args.out} must end in .pt")
    if args.work.exists() and not args.work.is_dir():
        raise InputError(f"--work {args.work} exists and is not a folder")
    try:
        meta = train_perception_loop(args.work, args.out, recipe, progress=not args.quiet)
    except (DatasetError, PerceptionError) as exc:
        raise InputError(str(exc)) from None
    minutes = sum(s["seconds"] for s in meta["stages"]) / 60
    last = meta["history"][-1]
    print(f"wrote {args.out} and {args.out.with_suffix('.json')}: {len(meta['stages'])} "
          f"stages in {minutes:.1f} min, validation lane points "
          f"{last['lane_point_error_px_median']:.2f} px (median)")
    return 0


def _load_perception(weights: Path | None, rig=None, precision: str = "fp32",
                     arch: str = "rows"):
    from .models.perception_cnn import PerceptionError, load_perception

    try:
        return load_perception(weights, rig, precision, arch)
    except PerceptionError as exc:
        raise InputError(str(exc)) from None


def _cmd_evaluate_perception(args) -> int:
    from .analysis.perception_eval import evaluate_perception, markdown_tables, write_report
    from .dataset import DatasetError
    from .models.perception_cnn import PerceptionError

    recording = _open_dataset(args.data)
    model = _load_perception(args.weights, recording.rig, args.precision, args.arch)
    if args.out.exists() and not args.out.is_dir():
        raise InputError(f"--out {args.out} exists and is not a folder")
    try:
        report, samples = evaluate_perception(recording, model, progress=not args.quiet)
    except (DatasetError, PerceptionError) as exc:
        raise InputError(str(exc)) from None
    report["weights"] = str(args.weights or f"committed ({args.arch})")
    report["data"] = str(args.data)
    report["precision"] = model.precision
    write_report(report, args.out, samples)
    print(markdown_tables(report))
    print(f"wrote {args.out}/perception.json, perception.md, obstacle_errors.png and "
          f"{len(samples)} sample sheets in samples/")
    return 0


def _cmd_export(args) -> int:
    from .models.export import ExportError, export_onnx

    if args.out.suffix != ".onnx":
        raise InputError(f"--out {args.out} must end in .onnx")
    model = _load_perception(args.weights, arch=args.arch)
    try:
        diff = export_onnx(model, args.out)
    except ExportError as exc:
        raise InputError(str(exc)) from None
    print(f"wrote {args.out}: ONNX Runtime matches PyTorch within {diff:.2e} (largest "
          f"difference of the outputs, relative to their magnitude, at least "
          f"{model.arch.width / 2:g} px for the lane points and 1 for the rest)")
    return 0


def _non_negative_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {value}")
    return value


def _positive_int(text: str) -> int:
    value = _non_negative_int(text)
    if value == 0:
        raise argparse.ArgumentTypeError("must be >= 1, got 0")
    return value


def _add_config_flags(p) -> None:
    p.add_argument("--config", type=Path, default=None, metavar="FILE",
                   help="run settings from a TOML file, one table per section ([nmpc], "
                        "[arbiter], ...; keys: hybrid-drive config, docs/design.md)")
    p.add_argument("--set", action="append", metavar="SECTION.KEY=VALUE",
                   help="set one run setting, e.g. nmpc.horizon_steps=30 (after --config; "
                        "repeatable)")


def _cmd_config(args) -> int:
    from .config import to_toml

    print(to_toml(_config(args)), end="")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``hybrid-drive``."""
    parser = _Parser(prog="hybrid-drive",
                     description="The CMA model of Chen et al. as a classical-control hybrid.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    p = sub.add_parser("demo", help="the main job on the built-in defaults")
    p.add_argument("--out", type=Path, default=Path("hybrid-drive-demo"),
                   help="output folder (default: ./hybrid-drive-demo)")
    p.add_argument("--seed", type=_non_negative_int, default=0)
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    _add_config_flags(p)
    p.set_defaults(func=_cmd_demo)

    p = sub.add_parser("config", help="the resolved run configuration (every section.key and "
                                      "its value) as TOML")
    _add_config_flags(p)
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
    from .sim.scenery import CONDITIONS, SCENE_CLASSES

    p.add_argument("--weights", type=Path, default=None,
                   help="perception weights for --perception cnn (default: the committed ones)")
    p.add_argument("--arch", choices=["rows", "paper"], default=None,
                   help="whose committed weights --perception cnn loads without --weights: the "
                        "row-anchor network (default) or the paper's regression network")
    p.add_argument("--scene-class", choices=SCENE_CLASSES, default=None,
                   help="scenery the cameras see with --perception cnn (default highway)")
    p.add_argument("--condition", choices=CONDITIONS, default=None,
                   help="weather / light with --perception cnn (default clear)")
    p.add_argument("--cnn-precision", choices=["auto", "fp32", "bf16"], default=None,
                   help="arithmetic of the network with --perception cnn (default auto: bf16 "
                        "where the CPU has bfloat16 kernels, else fp32)")
    p.add_argument("--faults", action="append", metavar="SPEC",
                   help="inject faults, e.g. 'dropout:views=left,start=10,duration=2' "
                        "(kinds and keys: docs/arbiter-and-faults.md); repeatable")
    p.add_argument("--seed", type=_non_negative_int, default=0)
    p.add_argument("--out", type=Path, default=None,
                   help="folder for metrics.json, log.parquet, trajectory.png, settings.json")
    _add_config_flags(p)
    p.set_defaults(func=_cmd_simulate)

    p = sub.add_parser("compare", help="a grid of runs and the report comparing the "
                                       "controllers (Markdown, HTML, CSV, figures)")
    p.add_argument("--scenarios", nargs="+", required=True, metavar="SCENARIO")
    p.add_argument("--controllers", nargs="+", default=list(DEFAULT_COMPARE_CONTROLLERS),
                   metavar="CONTROLLER",
                   help=f"default: {' '.join(DEFAULT_COMPARE_CONTROLLERS)}")
    p.add_argument("--seeds", type=_positive_int, default=3, help="seeds 0..N-1 (default 3)")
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
    p.add_argument("--jobs", type=_positive_int, default=1,
                   help="worker processes (default 1; 2 on this 2-core machine)")
    p.add_argument("--no-reference", action="store_true",
                   help="no driver-model reference runs (no DTW / Frechet)")
    p.add_argument("--out", type=Path, required=True, help="new (or empty) folder")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    _add_config_flags(p)
    p.set_defaults(func=_cmd_compare)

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
    p.add_argument("--jobs", type=_non_negative_int, default=None,
                   help="worker processes, or the local Ray's CPUs (default: this machine's "
                        "CPUs); with --address, the runs to keep going (default 0: all the "
                        "cluster's CPUs)")
    p.add_argument("--resume", action="store_true",
                   help="continue the sweep in --out: only the runs without a row")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_sweep)

    p = sub.add_parser("dataset", help="make, check and look at RVD-like data sets")
    dsub = p.add_subparsers(dest="dataset_command", required=True, parser_class=_Parser)
    g = dsub.add_parser("generate", help="simulate drives and write an RVD-like data set")
    g.add_argument("--out", type=Path, required=True, help="new (or empty) folder")
    g.add_argument("--frames", type=_positive_int, required=True,
                   help="number of frames (three images each), recovery views included")
    g.add_argument("--seed", type=_non_negative_int, default=0)
    g.add_argument("--conditions", nargs="+", choices=CONDITIONS, default=list(CONDITIONS),
                   metavar="CONDITION", help=f"conditions to cover ({', '.join(CONDITIONS)}; "
                                             "default: all)")
    g.add_argument("--scenes", nargs="+", choices=SCENE_CLASSES, default=list(SCENE_CLASSES),
                   metavar="SCENE", help=f"scene classes to cover ({', '.join(SCENE_CLASSES)}; "
                                         "default: all)")
    g.add_argument("--augment-fraction", type=float, default=0.2,
                   help="share of frames that are recovery views by viewpoint transformation "
                        "(default 0.2)")
    g.add_argument("--drive-s", type=float, default=30.0,
                   help="longest recorded stretch of one drive [s]; more frames take more "
                        "drives (default 30)")
    g.add_argument("--frame-interval", type=float, default=0.5,
                   help="time between recorded frames of a drive [s] (default 0.5)")
    g.add_argument("--perturb-fraction", type=float, default=0.0,
                   help="share of frames rendered with the car moved anywhere across the road "
                        "and yawed up to 0.15 rad, with exact labels (default 0)")
    g.add_argument("--loop-controllers", nargs="+", metavar="CONTROLLER",
                   help="closed-loop (DAgger) mode: these controllers drive, in turn, on the "
                        "network's reading of the cameras; frames keep exact labels")
    g.add_argument("--loop-weights", type=Path,
                   help="closed-loop mode: the perception weights in the loop (default: the "
                        "committed ones)")
    g.add_argument("--quiet", action="store_true", help="no progress bar")
    g.set_defaults(func=_cmd_dataset_generate)
    s = dsub.add_parser("show", help="draw a frame's labels over its three images")
    s.add_argument("data", type=Path, help="data-set folder")
    s.add_argument("--index", type=_non_negative_int, required=True, help="frame index")
    s.add_argument("--out", type=Path, required=True, help="PNG file to write")
    s.set_defaults(func=_cmd_dataset_show)
    c = dsub.add_parser("check", help="validate a data set or a recording (decoding every "
                                      "image) and summarise it")
    c.add_argument("data", type=Path, help="data-set folder")
    c.add_argument("--quiet", action="store_true", help="no progress bar")
    c.set_defaults(func=_cmd_dataset_check)

    p = sub.add_parser("train", help="train a learned model")
    tsub = p.add_subparsers(dest="train_command", required=True, parser_class=_Parser)
    tp = tsub.add_parser("policy", help="the LSTM steering policy from driver-model data")
    tp.add_argument("--out", type=Path, required=True, help="weights file (.pt)")
    tp.add_argument("--runs", type=_positive_int, default=10,
                    help="training drives per built-in scenario (default 10)")
    tp.add_argument("--epochs", type=_positive_int, default=12, help="most epochs (default 12)")
    tp.add_argument("--recovery-fraction", type=float, default=0.5,
                    help="share of drives with the steering disturbance (default 0.5)")
    tp.add_argument("--lane-change-weight", type=float, default=1.0,
                    help="loss weight of the windows in a lane change, |D_o| > 0.5 m "
                         "(default 1.0)")
    tp.add_argument("--seed", type=_non_negative_int, default=0)
    tp.add_argument("--resume", action="store_true", help="continue from OUT.ckpt")
    tp.add_argument("--quiet", action="store_true", help="no progress bars")
    tp.set_defaults(func=_cmd_train_policy)
    tc = tsub.add_parser("perception", help="the perception CNN from an RVD-like data set")
    tc.add_argument("--data", type=Path, nargs="+", required=True,
                    help="data-set folder(s), pooled")
    tc.add_argument("--out", type=Path, required=True, help="weights file (.pt)")
    tc.add_argument("--arch", choices=["rows", "paper"], default="rows",
                    help="the row-anchor network (default) or the paper's regression network")
    tc.add_argument("--init", type=Path, help="weights of the same network to start from")
    tc.add_argument("--epochs", type=_positive_int, default=4, help="most epochs (default 4)")
    tc.add_argument("--max-minutes", type=float, default=27.0,
                    help="wall-clock budget of the training loop (default 27)")
    tc.add_argument("--per-view", action="store_true",
                    help="one network per camera instead of one shared network")
    tc.add_argument("--precision", choices=["auto", "bf16", "fp32"], default="auto",
                    help="forward pass of the training: bf16 autocast where the CPU has "
                         "bfloat16 kernels (auto, default), or bf16 / fp32")
    tc.add_argument("--seed", type=_non_negative_int, default=0)
    tc.add_argument("--resume", action="store_true", help="continue from OUT.ckpt")
    tc.add_argument("--quiet", action="store_true", help="no progress bars")
    tc.set_defaults(func=_cmd_train_perception)
    tl = tsub.add_parser("perception-loop", help="the committed row-anchor weights: data, "
                                                 "training and DAgger rounds in one resumable "
                                                 "command")
    tl.add_argument("--work", type=Path, required=True,
                    help="folder of the stages (data sets, round weights); kept for --resume")
    tl.add_argument("--out", type=Path, required=True, help="weights file (.pt)")
    from .models.perception_loop import LoopRecipe  # its defaults, for the help (no torch)

    recipe = LoopRecipe()
    for flag, kind, what in (
            ("base-frames", _positive_int, "frames of the base data set"),
            ("loop-frames", _positive_int, "frames of each closed-loop round"),
            ("rounds", _non_negative_int, "DAgger rounds after the first training"),
            ("base-epochs", _positive_int, "epochs of round 0"),
            ("round-epochs", _positive_int, "epochs of each later round"),
            ("base-minutes", float, "training budget of round 0"),
            ("round-minutes", float, "training budget of each later round")):
        default = getattr(recipe, flag.replace("-", "_"))
        tl.add_argument(f"--{flag}", type=kind, default=default,
                        help=f"{what} (default {default:g})")
    tl.add_argument("--seed", type=_non_negative_int, default=recipe.seed)
    tl.add_argument("--quiet", action="store_true", help="no progress bars")
    tl.set_defaults(func=_cmd_train_perception_loop)

    p = sub.add_parser("evaluate", help="evaluate a learned model")
    esub = p.add_subparsers(dest="evaluate_command", required=True, parser_class=_Parser)
    ep = esub.add_parser("perception", help="the paper's free-space, lane-boundary and "
                                            "obstacle tables on a data set")
    ep.add_argument("--data", type=Path, required=True, help="labelled data-set folder")
    ep.add_argument("--weights", type=Path, default=None,
                    help="perception weights (default: the committed ones of --arch)")
    ep.add_argument("--arch", choices=["rows", "paper"], default="rows",
                    help="the row-anchor network (default) or the paper's, without --weights")
    ep.add_argument("--out", type=Path, default=Path("perception-eval"),
                    help="folder for perception.json, perception.md, obstacle_errors.png and "
                         "samples/ (default ./perception-eval)")
    ep.add_argument("--precision", choices=["auto", "fp32", "bf16"], default="auto",
                    help="arithmetic of the network's forward pass (default auto: bf16 where "
                         "the CPU has bfloat16 kernels, as in the closed loop)")
    ep.add_argument("--quiet", action="store_true", help="no progress bar")
    ep.set_defaults(func=_cmd_evaluate_perception)

    p = sub.add_parser("export", help="export the perception network to ONNX (checked against "
                                      "PyTorch with ONNX Runtime)")
    p.add_argument("--weights", type=Path, default=None,
                   help="perception weights (default: the committed ones of --arch)")
    p.add_argument("--arch", choices=["rows", "paper"], default="rows",
                   help="the row-anchor network (default) or the paper's, without --weights")
    p.add_argument("--out", type=Path, required=True, help="ONNX file to write (.onnx)")
    p.set_defaults(func=_cmd_export)

    p = sub.add_parser("bench", help="performance figures as JSON")
    p.add_argument("--json", type=Path, default=None, help="also write the JSON to this file")
    p.add_argument("--repeats", type=_positive_int, default=None,
                   help="repetitions per figure; medians are reported (default 5; 3 with "
                        "--sweep)")
    p.add_argument("--sweep", action="store_true",
                   help="only the sweep's throughput: local and Ray backends, 1 and 2 workers")
    p.set_defaults(func=_cmd_bench)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit code."""
    try:
        args = build_parser().parse_args(argv)
        return args.func(args)
    except InputError as exc:
        print(f"hybrid-drive: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except OSError as exc:
        print(f"hybrid-drive: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("hybrid-drive: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
