"""``hybrid-drive dataset``: generate, show and check RVD-like data sets."""

from __future__ import annotations

from pathlib import Path

from ._common import InputError, Parser, build, non_negative_int, open_data, positive_int


def _cmd_dataset_generate(args) -> int:
    from ..dataset import GenerateSettings, generate_dataset

    settings = build(GenerateSettings, frames=args.frames, seed=args.seed,
                     scene_classes=tuple(args.scenes), conditions=tuple(args.conditions),
                     augment_fraction=args.augment_fraction, drive_s=args.drive_s,
                     frame_interval_s=args.frame_interval,
                     perturb_fraction=args.perturb_fraction,
                     loop_controllers=tuple(args.loop_controllers or ()),
                     loop_weights=str(args.loop_weights) if args.loop_weights else None,
                     loop_plants=tuple(args.loop_plants or ()))
    try:
        n = generate_dataset(args.out, settings, progress=not args.quiet)
    except FileExistsError as exc:
        raise InputError(str(exc)) from None
    print(f"wrote {n} frames ({3 * n} images) to {args.out}")
    return 0


def _cmd_dataset_show(args) -> int:
    from ..dataset import DatasetError
    from ..dataset.show import show_frame

    recording = open_data(args.data)
    try:
        show_frame(recording, args.index, args.out)
    except (DatasetError, IndexError, ValueError) as exc:
        raise InputError(str(exc)) from None
    print(f"wrote {args.out}")
    return 0


def _cmd_dataset_check(args) -> int:
    from collections import Counter

    from ..dataset import DatasetError

    recording = open_data(args.data)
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


def add_commands(sub) -> None:
    """Add this module's commands to the ``hybrid-drive`` subparsers."""
    from ..sim.scenery import CONDITIONS, SCENE_CLASSES
    from ..sim.vehicle import VEHICLE_MODELS

    p = sub.add_parser("dataset", help="make, check and look at RVD-like data sets")
    dsub = p.add_subparsers(dest="dataset_command", required=True, parser_class=Parser)
    g = dsub.add_parser("generate", help="simulate drives and write an RVD-like data set")
    g.add_argument("--out", type=Path, required=True, help="new (or empty) folder")
    g.add_argument("--frames", type=positive_int, required=True,
                   help="number of frames (three images each), recovery views included")
    g.add_argument("--seed", type=non_negative_int, default=0)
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
    g.add_argument("--loop-plants", nargs="+", choices=VEHICLE_MODELS, metavar="PLANT",
                   help="closed-loop mode: the simulated cars the drives take turns on "
                        f"({', '.join(VEHICLE_MODELS)}; default: the kinematic bicycle)")
    g.add_argument("--quiet", action="store_true", help="no progress bar")
    g.set_defaults(func=_cmd_dataset_generate)
    s = dsub.add_parser("show", help="draw a frame's labels over its three images")
    s.add_argument("data", type=Path, help="data-set folder")
    s.add_argument("--index", type=non_negative_int, required=True, help="frame index")
    s.add_argument("--out", type=Path, required=True, help="PNG file to write")
    s.set_defaults(func=_cmd_dataset_show)
    c = dsub.add_parser("check", help="validate a data set or a recording (decoding every "
                                      "image) and summarise it")
    c.add_argument("data", type=Path, help="data-set folder")
    c.add_argument("--quiet", action="store_true", help="no progress bar")
    c.set_defaults(func=_cmd_dataset_check)
