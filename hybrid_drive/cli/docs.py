"""``hybrid-drive docs``: rewrite the results tables of ``docs/`` from the outputs that
measure them (:mod:`hybrid_drive.analysis.docs_tables`)."""

from __future__ import annotations

import json
from pathlib import Path

from ._common import InputError, Parser


def _cmd_docs_bench(args) -> int:
    from ..analysis.docs_tables import DocsError, bench_table, rewrite_block

    try:
        figures = json.loads(args.json.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"cannot read the bench output {args.json}: {exc}") from None
    if not isinstance(figures, dict) or not ({"sim_realtime_factor", "sweep_workload"}
                                             & set(figures)):
        raise InputError(f"{args.json} is not the output of hybrid-drive bench --json")
    try:
        flag = " --sweep" if "sweep_workload" in figures else ""
        rewrite_block(args.page, args.block, bench_table(figures),
                      f"`hybrid-drive bench{flag} --json {args.json.name}`")
    except DocsError as exc:
        raise InputError(str(exc)) from None
    print(f"rewrote the '{args.block}' table of {args.page} from {args.json}")
    return 0


def _cmd_docs_report(args) -> int:
    from ..analysis.docs_tables import DocsError, report_table, rewrite_block

    report = args.report / "report.md" if args.report.is_dir() else args.report
    try:
        text = report_table(report, args.section)
        command = next((line.strip("`") for line in report.read_text().splitlines()
                        if line.startswith("`hybrid-drive ")), str(report))
        rewrite_block(args.page, args.block, text, f"`{command}`, section {args.section!r}")
    except DocsError as exc:
        raise InputError(str(exc)) from None
    print(f"rewrote the '{args.block}' table of {args.page} from {report}")
    return 0


def _cmd_docs_perception(args) -> int:
    from ..analysis.docs_tables import DocsError, perception_table, rewrite_block

    evaluations = []
    for item in args.eval:
        label, sep, folder = item.partition("=")
        if not sep or not label:
            raise InputError(f"--eval {item!r}: expected LABEL=FOLDER")
        path = Path(folder) / "perception.json"
        try:
            evaluations.append((label, json.loads(path.read_text(encoding="utf-8"))))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise InputError(f"cannot read {path}: {exc}") from None
        if "overall" not in evaluations[-1][1]:
            raise InputError(f"{path} is not the output of hybrid-drive evaluate perception")
    try:
        rewrite_block(args.page, args.block, perception_table(evaluations),
                      "`hybrid-drive evaluate perception` of "
                      + ", ".join(f"{label} ({report.get('weights', '?')}, "
                                  f"{report.get('data', '?')})" for label, report in evaluations))
    except DocsError as exc:
        raise InputError(str(exc)) from None
    print(f"rewrote the '{args.block}' table of {args.page} from {len(evaluations)} evaluations")
    return 0


def _cmd_docs_evaluation(args) -> int:
    from ..analysis.docs_tables import DocsError, rewrite_block

    path = args.eval / "perception.md"
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise InputError(f"cannot read {path}: {exc}") from None
    start = text.find("**Free space")
    if start < 0:
        raise InputError(f"{path} is not the output of hybrid-drive evaluate perception")
    try:  # the tables, without the first line's frame rate (a timing of that machine)
        rewrite_block(args.page, args.block, text[start:],
                      f"`hybrid-drive evaluate perception --out {args.eval.name}` "
                      f"(its perception.md)")
    except DocsError as exc:
        raise InputError(str(exc)) from None
    print(f"rewrote the '{args.block}' tables of {args.page} from {path}")
    return 0


def _cmd_docs_recipe(args) -> int:
    from ..analysis.docs_tables import DocsError, recipe_table, rewrite_block

    try:
        meta = json.loads(args.weights.read_text(encoding="utf-8"))
        rewrite_block(args.page, args.block, recipe_table(meta),
                      f"the stages in `{args.weights.name}` of `hybrid-drive train "
                      f"perception-loop`")
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"cannot read the weights' description {args.weights}: {exc}") from None
    except DocsError as exc:
        raise InputError(str(exc)) from None
    print(f"rewrote the '{args.block}' table of {args.page} from {args.weights}")
    return 0


def _cmd_docs_sweep(args) -> int:
    from ..analysis.docs_tables import DocsError, parse_metric, rewrite_block, sweep_table

    try:
        metrics = [parse_metric(m) for m in args.metric]
        text = sweep_table(args.results, args.by, metrics)
        spec = json.loads((args.results / "sweep.json").read_text()).get("spec", {})
        command = (f"`hybrid-drive docs sweep --results {args.results.name} --by "
                   f"{' '.join(args.by)} --metric "
                   + " ".join(repr(m) for m in args.metric) + "`")
        rewrite_block(args.page, args.block, text,
                      f"the sweep {spec.get('name', args.results.name)!r} by {command}")
    except DocsError as exc:
        raise InputError(str(exc)) from None
    except (OSError, json.JSONDecodeError) as exc:
        raise InputError(f"{args.results} is not a sweep folder: {exc}") from None
    print(f"rewrote the '{args.block}' table of {args.page} from {args.results}")
    return 0


def add_commands(sub) -> None:
    """Add this module's commands to the ``hybrid-drive`` subparsers."""
    p = sub.add_parser("docs", help="rewrite a results table of docs/ from a bench JSON or a "
                                    "compare / sweep report")
    dsub = p.add_subparsers(dest="docs_command", required=True, parser_class=Parser)
    b = dsub.add_parser("bench", help="the bench table from hybrid-drive bench --json")
    b.add_argument("--json", type=Path, required=True, help="the bench's JSON output")
    b.add_argument("--page", type=Path, default=Path("docs/performance.md"),
                   help="the page to rewrite (default docs/performance.md)")
    b.add_argument("--block", default="bench", help="the block's name (default bench)")
    b.set_defaults(func=_cmd_docs_bench)
    r = dsub.add_parser("report", help="a table of a compare or sweep report.md")
    r.add_argument("--report", type=Path, required=True,
                   help="the report's folder (or its report.md)")
    r.add_argument("--section", required=True, help="the report's '## SECTION' heading")
    r.add_argument("--page", type=Path, required=True, help="the page to rewrite")
    r.add_argument("--block", required=True, help="the block's name in the page")
    r.set_defaults(func=_cmd_docs_report)
    e = dsub.add_parser("perception", help="the held-out perception table from evaluations")
    e.add_argument("--eval", nargs="+", required=True, metavar="LABEL=FOLDER",
                   help="a column per evaluation: its label and its --out folder of "
                        "hybrid-drive evaluate perception")
    e.add_argument("--page", type=Path, default=Path("docs/perception.md"),
                   help="the page to rewrite (default docs/perception.md)")
    e.add_argument("--block", default="held-out", help="the block's name (default held-out)")
    e.set_defaults(func=_cmd_docs_perception)
    v = dsub.add_parser("evaluation", help="the per-scene tables of one evaluation")
    v.add_argument("--eval", type=Path, required=True,
                   help="the --out folder of hybrid-drive evaluate perception")
    v.add_argument("--page", type=Path, default=Path("docs/perception.md"),
                   help="the page to rewrite (default docs/perception.md)")
    v.add_argument("--block", default="evaluation", help="the block's name (default evaluation)")
    v.set_defaults(func=_cmd_docs_evaluation)
    c = dsub.add_parser("recipe", help="the perception recipe's stage times from its weights' "
                                       "JSON")
    c.add_argument("--weights", type=Path,
                   default=Path("models/weights/perception_rows.json"),
                   help="the weights' JSON (default models/weights/perception_rows.json)")
    c.add_argument("--page", type=Path, default=Path("docs/perception.md"),
                   help="the page to rewrite (default docs/perception.md)")
    c.add_argument("--block", default="recipe", help="the block's name (default recipe)")
    c.set_defaults(func=_cmd_docs_recipe)
    w = dsub.add_parser("sweep", help="a table of a sweep's results: rows by columns, metrics "
                                      "aggregated")
    w.add_argument("--results", type=Path, required=True, help="the sweep's folder")
    w.add_argument("--by", nargs="+", required=True, metavar="COLUMN",
                   help="the results' columns that make a row (scenario, controller, faults)")
    w.add_argument("--metric", nargs="+", required=True, metavar="LABEL=COLUMN:AGG",
                   help="a table column: its label, the results' column and count, sum, "
                        "median, mean, min, max or share")
    w.add_argument("--page", type=Path, required=True, help="the page to rewrite")
    w.add_argument("--block", required=True, help="the block's name in the page")
    w.set_defaults(func=_cmd_docs_sweep)
