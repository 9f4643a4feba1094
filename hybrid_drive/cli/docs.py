"""``hybrid-drive docs``: rewrite the results tables of ``docs/`` from the outputs that
measure them (:mod:`hybrid_drive.analysis.docs_tables`)."""

from __future__ import annotations

import json
from pathlib import Path

from ._common import InputError, Parser


def _read_json(path: Path, what: str):
    """``path`` parsed, or the one-line error naming ``what`` it should be."""
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"cannot read {what} {path}: {exc}") from None


def _rewrite(args, make, source: str, origin) -> int:
    """Rewrite the block ``args.block`` of ``args.page`` with ``make()``, the
    :class:`~hybrid_drive.analysis.docs_tables.DocsError` of either as the one-line error."""
    from ..analysis.docs_tables import DocsError, rewrite_block

    try:
        rewrite_block(args.page, args.block, make(), source)
    except DocsError as exc:
        raise InputError(str(exc)) from None
    print(f"rewrote the '{args.block}' table of {args.page} from {origin}")
    return 0


def _cmd_docs_bench(args) -> int:
    from ..analysis.docs_tables import bench_part, bench_table

    figures = _read_json(args.json, "the bench output")
    part = bench_part(figures) if isinstance(figures, dict) else None
    if part is None:
        raise InputError(f"{args.json} is not the output of hybrid-drive bench --json")
    flag = part[0]
    return _rewrite(args, lambda: bench_table(figures),
                    f"`hybrid-drive bench{flag} --json {args.json.name}`", args.json)


def _cmd_docs_report(args) -> int:
    from ..analysis.docs_tables import report_table

    report = args.report / "report.md" if args.report.is_dir() else args.report
    command = str(report)
    if report.is_file():
        command = next((line.strip("`") for line in report.read_text().splitlines()
                        if line.startswith("`hybrid-drive ")), command)
    return _rewrite(args, lambda: report_table(report, args.section),
                    f"`{command}`, section {args.section!r}", report)


def _cmd_docs_perception(args) -> int:
    from ..analysis.docs_tables import perception_table

    evaluations = []
    for item in args.eval:
        label, sep, folder = item.partition("=")
        if not sep or not label:
            raise InputError(f"--eval {item!r}: expected LABEL=FOLDER")
        path = Path(folder) / "perception.json"
        report = _read_json(path, "the evaluation")
        if not isinstance(report, dict) or "overall" not in report:
            raise InputError(f"{path} is not the output of hybrid-drive evaluate perception")
        evaluations.append((label, report))
    source = "`hybrid-drive evaluate perception` of " + ", ".join(
        f"{label} ({report.get('weights', '?')}, {report.get('data', '?')})"
        for label, report in evaluations)
    return _rewrite(args, lambda: perception_table(evaluations), source,
                    f"{len(evaluations)} evaluations")


def _cmd_docs_evaluation(args) -> int:
    path = args.eval / "perception.md"
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise InputError(f"cannot read {path}: {exc}") from None
    start = text.find("**Free space")
    if start < 0:
        raise InputError(f"{path} is not the output of hybrid-drive evaluate perception")
    # the tables, without the first line's frame rate (a timing of that machine)
    return _rewrite(args, lambda: text[start:], f"`hybrid-drive evaluate perception --out "
                    f"{args.eval.name}` (its perception.md)", path)


def _cmd_docs_recipe(args) -> int:
    from ..analysis.docs_tables import recipe_table

    meta = _read_json(args.weights, "the weights' description")
    return _rewrite(args, lambda: recipe_table(meta), f"the stages in `{args.weights.name}` "
                    f"of `hybrid-drive train perception-loop`", args.weights)


def _cmd_docs_sweep(args) -> int:
    from ..analysis.docs_tables import DocsError, parse_metric, sweep_table

    try:
        metrics = [parse_metric(m) for m in args.metric]
    except DocsError as exc:
        raise InputError(str(exc)) from None
    where = {}
    for item in args.where:
        column, eq, value = item.partition("=")
        if not eq or not column:
            raise InputError(f"--where {item!r}: expected COLUMN=VALUE")
        where[column] = value
    spec = _read_json(args.results / "sweep.json", "the sweep description").get("spec", {})
    command = (f"`hybrid-drive docs sweep --results {args.results.name} --by "
               f"{' '.join(args.by)} --metric " + " ".join(repr(m) for m in args.metric)
               + "".join(f" --where {w}" for w in args.where) + "`")
    return _rewrite(args, lambda: sweep_table(args.results, args.by, metrics, where),
                    f"the sweep {spec.get('name', args.results.name)!r} by {command}",
                    args.results)


def _page_flags(p, page: str | None = None, block: str | None = None) -> None:
    """``--page`` and ``--block``, the generated block to rewrite (required without a
    default)."""
    p.add_argument("--page", type=Path, required=page is None,
                   default=None if page is None else Path(page),
                   help="the page to rewrite" + (f" (default {page})" if page else ""))
    p.add_argument("--block", required=block is None, default=block,
                   help="the block's name in the page" + (f" (default {block})" if block
                                                          else ""))


def _cmd_docs_notebooks(args) -> int:
    import tempfile

    from ..analysis.notebooks import NotebookError, store_outputs

    for path in args.notebooks:
        if not path.is_file() or path.suffix != ".ipynb":
            raise InputError(f"{path} is not a notebook (.ipynb)")
    for path in args.notebooks:
        try:
            with tempfile.TemporaryDirectory() as work:
                numbers = store_outputs(path, Path(work))
        except NotebookError as exc:
            raise InputError(str(exc)) from None
        print(f"executed {path} and stored its outputs ({len(numbers)} key numbers)")
    return 0


def add_commands(sub) -> None:
    """Add this module's commands to the ``hybrid-drive`` subparsers."""
    p = sub.add_parser("docs", help="rewrite a results table of docs/ from a bench JSON or a "
                                    "compare / sweep report")
    dsub = p.add_subparsers(dest="docs_command", required=True, parser_class=Parser)
    b = dsub.add_parser("bench", help="the bench table from hybrid-drive bench --json")
    b.add_argument("--json", type=Path, required=True, help="the bench's JSON output")
    _page_flags(b, "docs/performance.md", "bench")
    b.set_defaults(func=_cmd_docs_bench)
    r = dsub.add_parser("report", help="a table of a compare or sweep report.md")
    r.add_argument("--report", type=Path, required=True,
                   help="the report's folder (or its report.md)")
    r.add_argument("--section", required=True, help="the report's '## SECTION' heading")
    _page_flags(r)
    r.set_defaults(func=_cmd_docs_report)
    e = dsub.add_parser("perception", help="the held-out perception table from evaluations")
    e.add_argument("--eval", nargs="+", required=True, metavar="LABEL=FOLDER",
                   help="a column per evaluation: its label and its --out folder of "
                        "hybrid-drive evaluate perception")
    _page_flags(e, "docs/perception.md", "held-out")
    e.set_defaults(func=_cmd_docs_perception)
    v = dsub.add_parser("evaluation", help="the per-scene tables of one evaluation")
    v.add_argument("--eval", type=Path, required=True,
                   help="the --out folder of hybrid-drive evaluate perception")
    _page_flags(v, "docs/perception.md", "evaluation")
    v.set_defaults(func=_cmd_docs_evaluation)
    c = dsub.add_parser("recipe", help="the perception recipe's stage times from its weights' "
                                       "JSON")
    c.add_argument("--weights", type=Path,
                   default=Path("models/weights/perception_rows.json"),
                   help="the weights' JSON (default models/weights/perception_rows.json)")
    _page_flags(c, "docs/perception.md", "recipe")
    c.set_defaults(func=_cmd_docs_recipe)
    n = dsub.add_parser("notebooks", help="execute notebooks and store them with their "
                                          "outputs (their key numbers are then checked)")
    n.add_argument("notebooks", type=Path, nargs="+", metavar="NOTEBOOK",
                   help="notebooks/*.ipynb with a cell tagged key-numbers")
    n.set_defaults(func=_cmd_docs_notebooks)
    w = dsub.add_parser("sweep", help="a table of a sweep's results: rows by columns, metrics "
                                      "aggregated")
    w.add_argument("--results", type=Path, required=True, help="the sweep's folder")
    w.add_argument("--by", nargs="+", required=True, metavar="COLUMN",
                   help="the results' columns that make a row (scenario, controller, faults)")
    w.add_argument("--metric", nargs="+", required=True, metavar="LABEL=COLUMN:AGG",
                   help="a table column: its label, the results' column and count, sum, "
                        "median, mean, min, max or share")
    w.add_argument("--where", nargs="+", action="extend", default=[], metavar="COLUMN=VALUE",
                   help="only the rows whose column has this value (its text)")
    _page_flags(w)
    w.set_defaults(func=_cmd_docs_sweep)
