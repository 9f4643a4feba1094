"""``hybrid-drive evaluate perception`` and ``hybrid-drive export``: the perception network's
tables on a data set, and its ONNX export."""

from __future__ import annotations

from pathlib import Path

from ..models.settings import ARCHITECTURES, PRECISIONS
from ._common import InputError, Parser, open_data, open_perception, require_suffix


def _cmd_evaluate_perception(args) -> int:
    from ..analysis.perception_eval import evaluate_perception, markdown_tables, write_report
    from ..dataset import DatasetError
    from ..models.perception_cnn import PerceptionError

    recording = open_data(args.data)
    model = open_perception(args.weights, recording.rig, args.precision, args.arch)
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
    from ..models.export import ExportError, export_onnx

    require_suffix(args.out, ".onnx")
    model = open_perception(args.weights, arch=args.arch)
    try:
        diff = export_onnx(model, args.out)
    except ExportError as exc:
        raise InputError(str(exc)) from None
    print(f"wrote {args.out}: ONNX Runtime matches PyTorch within {diff:.2e} (largest "
          f"difference of the outputs, relative to their magnitude, at least "
          f"{model.arch.width / 2:g} px for the lane points and 1 for the rest)")
    return 0


def add_commands(sub) -> None:
    """Add this module's commands to the ``hybrid-drive`` subparsers."""
    p = sub.add_parser("evaluate", help="evaluate a learned model")
    esub = p.add_subparsers(dest="evaluate_command", required=True, parser_class=Parser)
    ep = esub.add_parser("perception", help="the paper's free-space, lane-boundary and "
                                            "obstacle tables on a data set")
    ep.add_argument("--data", type=Path, required=True, help="labelled data-set folder")
    ep.add_argument("--weights", type=Path, default=None,
                    help="perception weights (default: the committed ones of --arch)")
    ep.add_argument("--arch", choices=ARCHITECTURES, default="rows",
                    help="the row-anchor network (default) or the paper's, without --weights")
    ep.add_argument("--out", type=Path, default=Path("perception-eval"),
                    help="folder for perception.json, perception.md, obstacle_errors.png and "
                         "samples/ (default ./perception-eval)")
    ep.add_argument("--precision", choices=PRECISIONS, default="auto",
                    help="arithmetic of the network's forward pass (default auto: bf16 where "
                         "the CPU has bfloat16 kernels, as in the closed loop)")
    ep.add_argument("--quiet", action="store_true", help="no progress bar")
    ep.set_defaults(func=_cmd_evaluate_perception)

    p = sub.add_parser("export", help="export the perception network to ONNX (checked against "
                                      "PyTorch with ONNX Runtime)")
    p.add_argument("--weights", type=Path, default=None,
                   help="perception weights (default: the committed ones of --arch)")
    p.add_argument("--arch", choices=ARCHITECTURES, default="rows",
                   help="the row-anchor network (default) or the paper's, without --weights")
    p.add_argument("--out", type=Path, required=True, help="ONNX file to write (.onnx)")
    p.set_defaults(func=_cmd_export)
