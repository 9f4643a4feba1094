"""``hybrid-drive train``: the LSTM policy, a perception network, the perception loop."""

from __future__ import annotations

from pathlib import Path

from ..models.settings import ANCHOR_KINDS, ARCHITECTURES, POLICY_PLANTS, POLICY_RUNS, PRECISIONS
from ..sim.vehicle import VEHICLE_MODELS
from ._common import InputError, Parser, build, non_negative_int, positive_int, require_suffix


def _cmd_train_policy(args) -> int:
    from ..models.train_policy import PolicyTrainSettings, train_policy

    settings = build(PolicyTrainSettings, runs_per_scenario=args.runs, epochs=args.epochs,
                     seed=args.seed, recovery_fraction=args.recovery_fraction,
                     lane_change_weight=args.lane_change_weight, plants=tuple(args.plants))
    require_suffix(args.out, ".pt")
    report = train_policy(args.out, settings, resume=args.resume, progress=not args.quiet)
    print(f"wrote {args.out} and {args.out.with_suffix('.json')}: {report['train_windows']} "
          f"training windows, best validation loss {report['best_validation_loss']:.4f} "
          f"{report['loss_unit']}, {report['wall_time_s']:.0f} s")
    return 0


def _cmd_train_perception(args) -> int:
    from ..dataset import DatasetError
    from ..models.perception_cnn import PerceptionError
    from ..models.train_perception import PerceptionTrainSettings, train_perception

    settings = build(PerceptionTrainSettings, arch=args.arch, anchors=args.anchors,
                     epochs=args.epochs,
                     max_minutes=args.max_minutes, shared=not args.per_view,
                     obstacle_weight=args.obstacle_weight, precision=args.precision,
                     seed=args.seed)
    require_suffix(args.out, ".pt")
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
    from ..dataset import DatasetError
    from ..models.perception_cnn import PerceptionError
    from ..models.perception_loop import LoopRecipe, train_perception_loop

    recipe = build(LoopRecipe, base_frames=args.base_frames, loop_frames=args.loop_frames,
                   rounds=args.rounds, base_epochs=args.base_epochs,
                   round_epochs=args.round_epochs, base_minutes=args.base_minutes,
                   round_minutes=args.round_minutes, anchors=args.anchors, seed=args.seed,
                   loop_plants=tuple(args.loop_plants))
    require_suffix(args.out, ".pt")
    if args.work.exists() and not args.work.is_dir():
        raise InputError(f"--work {args.work} exists and is not a folder")
    try:
        meta = train_perception_loop(args.work, args.out, recipe, progress=not args.quiet,
                                     init=args.init)
    except (DatasetError, PerceptionError) as exc:
        raise InputError(str(exc)) from None
    minutes = sum(s["seconds"] for s in meta["stages"]) / 60
    last = meta["history"][-1]
    print(f"wrote {args.out} and {args.out.with_suffix('.json')}: {len(meta['stages'])} "
          f"stages in {minutes:.1f} min, validation lane points "
          f"{last['lane_point_error_px_median']:.2f} px (median)")
    return 0


def _cmd_train_imitation(args) -> int:
    from ..envs.imitation import ImitationSettings, train_imitation
    from ..registry import check_controller_name
    from ..sim import ScenarioError, load_scenario

    scenarios = tuple(args.scenarios or ImitationSettings().scenarios)
    settings = build(ImitationSettings, expert=args.expert, scenarios=scenarios,
                     episodes=args.episodes, rounds=args.rounds, perception=args.perception,
                     epochs=args.epochs, seed=args.seed)
    if args.out.suffix not in (".onnx", ".pt"):
        raise InputError(f"--out must end in .onnx or .pt, got {args.out.name!r}")
    try:
        check_controller_name(args.expert)
        for name in scenarios:
            load_scenario(name)
    except (ScenarioError, ValueError) as exc:
        raise InputError(str(exc)) from None
    report = train_imitation(args.out, settings, progress=not args.quiet)
    last = report["rounds"][-1]
    print(f"wrote {args.out} and {args.out.with_suffix('.json')}: {last['samples']} samples in "
          f"{len(report['rounds'])} rounds, training RMS {last['train_rms_rad']:.4f} rad, "
          f"{report['wall_time_s'] / 60:.1f} min")
    return 0


def add_commands(sub) -> None:
    """Add this module's commands to the ``hybrid-drive`` subparsers."""
    p = sub.add_parser("train", help="train a learned model")
    tsub = p.add_subparsers(dest="train_command", required=True, parser_class=Parser)
    tp = tsub.add_parser("policy", help="the LSTM steering policy from driver-model data")
    tp.add_argument("--out", type=Path, required=True, help="weights file (.pt)")
    tp.add_argument("--runs", type=positive_int, default=POLICY_RUNS,
                    help=f"training drives per built-in scenario (default {POLICY_RUNS})")
    tp.add_argument("--epochs", type=positive_int, default=12, help="most epochs (default 12)")
    tp.add_argument("--recovery-fraction", type=float, default=0.5,
                    help="share of drives with the steering disturbance (default 0.5)")
    tp.add_argument("--lane-change-weight", type=float, default=1.0,
                    help="loss weight of the windows in a lane change, |D_o| > 0.5 m "
                         "(default 1.0)")
    tp.add_argument("--plants", nargs="+", choices=VEHICLE_MODELS, default=list(POLICY_PLANTS),
                    help="plants the drives are driven on, in turn; one named twice gets twice "
                         f"the drives (default {' '.join(POLICY_PLANTS)})")
    tp.add_argument("--seed", type=non_negative_int, default=0)
    tp.add_argument("--resume", action="store_true", help="continue from OUT.ckpt")
    tp.add_argument("--quiet", action="store_true", help="no progress bars")
    tp.set_defaults(func=_cmd_train_policy)
    tc = tsub.add_parser("perception", help="the perception CNN from an RVD-like data set")
    tc.add_argument("--data", type=Path, nargs="+", required=True,
                    help="data-set folder(s), pooled")
    tc.add_argument("--out", type=Path, required=True, help="weights file (.pt)")
    tc.add_argument("--arch", choices=ARCHITECTURES, default="rows",
                    help="the row-anchor network (default) or the paper's regression network")
    tc.add_argument("--anchors", choices=ANCHOR_KINDS, default="paint",
                    help="row anchors trained on the painted boundaries, read with the map's "
                         "curvature (default), or on the labels' tangent lines")
    tc.add_argument("--init", type=Path, help="weights of the same network to start from")
    tc.add_argument("--epochs", type=positive_int, default=4, help="most epochs (default 4)")
    tc.add_argument("--max-minutes", type=float, default=27.0,
                    help="wall-clock budget of the training loop (default 27)")
    tc.add_argument("--obstacle-weight", type=float, default=1.0,
                    help="weight of the obstacle's loss terms, the lanes' being 1 (row-anchor "
                         "network; default 1)")
    tc.add_argument("--per-view", action="store_true",
                    help="one network per camera instead of one shared network")
    tc.add_argument("--precision", choices=PRECISIONS, default="auto",
                    help="forward pass of the training: bf16 autocast where the CPU has "
                         "bfloat16 kernels (auto, default), or bf16 / fp32")
    tc.add_argument("--seed", type=non_negative_int, default=0)
    tc.add_argument("--resume", action="store_true", help="continue from OUT.ckpt")
    tc.add_argument("--quiet", action="store_true", help="no progress bars")
    tc.set_defaults(func=_cmd_train_perception)
    tl = tsub.add_parser("perception-loop", help="the committed row-anchor weights: data, "
                                                 "training and DAgger rounds in one resumable "
                                                 "command")
    tl.add_argument("--work", type=Path, required=True,
                    help="folder of the stages (data sets, round weights); kept for --resume")
    tl.add_argument("--out", type=Path, required=True, help="weights file (.pt)")
    from ..models.perception_loop import LoopRecipe  # its defaults, for the help (no torch)

    recipe = LoopRecipe()
    for flag, kind, what in (
            ("base-frames", positive_int, "frames of the base data set"),
            ("loop-frames", positive_int, "frames of each closed-loop round"),
            ("rounds", non_negative_int, "DAgger rounds after the first training"),
            ("base-epochs", positive_int, "epochs of round 0"),
            ("round-epochs", positive_int, "epochs of each later round"),
            ("base-minutes", float, "training budget of round 0"),
            ("round-minutes", float, "training budget of each later round")):
        default = getattr(recipe, flag.replace("-", "_"))
        tl.add_argument(f"--{flag}", type=kind, default=default,
                        help=f"{what} (default {default:g})")
    tl.add_argument("--init", type=Path,
                    help="row-anchor weights round 0 starts from (default: from scratch)")
    tl.add_argument("--anchors", choices=ANCHOR_KINDS, default=recipe.anchors,
                    help=f"what the row anchors are trained on (default {recipe.anchors})")
    tl.add_argument("--loop-plants", nargs="+", choices=VEHICLE_MODELS,
                    default=list(recipe.loop_plants), metavar="PLANT",
                    help="the simulated cars the DAgger rounds' drives take turns on "
                         f"({', '.join(VEHICLE_MODELS)}; default: the kinematic bicycle)")
    tl.add_argument("--seed", type=non_negative_int, default=recipe.seed)
    tl.add_argument("--quiet", action="store_true", help="no progress bars")
    tl.set_defaults(func=_cmd_train_perception_loop)
    ti = tsub.add_parser("imitation", help="a policy cloned from a controller through the "
                                           "Gymnasium environment (DAgger), as ONNX")
    ti.add_argument("--out", type=Path, required=True,
                    help="policy file (.onnx, or .pt for TorchScript); its JSON goes beside it")
    ti.add_argument("--expert", default="nmpc", help="the controller cloned (default nmpc)")
    ti.add_argument("--scenarios", nargs="+", default=None,
                    help="scenarios of the drives (default: paper-a, paper-c, paper-f, "
                         "curved-highway, nav-change-left, nav-change-right, "
                         "iso3888-double-lane-change)")
    ti.add_argument("--episodes", type=positive_int, default=2,
                    help="drives per scenario and round (default 2)")
    ti.add_argument("--rounds", type=non_negative_int, default=3,
                    help="DAgger rounds after the expert's own drives (default 3)")
    ti.add_argument("--perception", choices=["truth", "noisy", "cnn"], default="noisy",
                    help="perception of the drives (default noisy)")
    ti.add_argument("--epochs", type=positive_int, default=30,
                    help="training epochs after each round (default 30)")
    ti.add_argument("--seed", type=non_negative_int, default=0)
    ti.add_argument("--quiet", action="store_true", help="no progress bars")
    ti.set_defaults(func=_cmd_train_imitation)
