"""The docs' results tables are rewritten from the outputs that measure them."""

import json
from pathlib import Path

import pytest

from hybrid_drive.analysis.docs_tables import (BENCH_ROWS, DocsError, bench_table,
                                               report_table, rewrite_block)
from hybrid_drive.cli import main

ROOT = Path(__file__).resolve().parents[2]


def test_the_committed_pages_carry_their_generated_blocks():
    assert "<!-- generated: bench from" in (ROOT / "docs" / "performance.md").read_text()
    text = (ROOT / "docs" / "perception.md").read_text()
    assert "<!-- generated: closed-loop-safety from" in text
    assert "<!-- end: closed-loop-by-scenario -->" in text


def test_a_block_is_rewritten_and_the_rest_of_the_page_kept(tmp_path):
    page = tmp_path / "page.md"
    page.write_text("# Title\n\nprose\n\n<!-- generated: t from old -->\n| old |\n"
                    "<!-- end: t -->\n\nmore prose\n")
    rewrite_block(page, "t", "| a | b |\n|---|---|\n| 1 | 2 |", "`cmd`")
    text = page.read_text()
    assert text.startswith("# Title\n\nprose\n\n<!-- generated: t from `cmd`")
    assert "| 1 | 2 |\n<!-- end: t -->\n\nmore prose\n" in text and "| old |" not in text
    with pytest.raises(DocsError, match="no block '<!-- generated: other"):
        rewrite_block(page, "other", "x", "cmd")


def test_the_bench_table_shows_units_and_what_is_missing():
    table = bench_table({"sim_realtime_factor": 1234.5, "nmpc_solve_ms_median": 0.2,
                         "nmpc_solve_ms_p99": 0.72, "machine": {"cpus": 2}})
    assert "| 1,234.5 / - |" in table and "| 0.2 ms / 0.72 ms |" in table
    assert "2 CPUs" in table and len(table.splitlines()) == len(BENCH_ROWS) + 4


def test_the_environment_bench_table():
    table = bench_table({"env_step_us": 250.0, "env_simulate_tick_us": 200.0,
                         "env_step_vs_simulate_tick": 1.25, "python_loop_ns": 24.0})
    assert "| 250.0 us / 200.0 us / 1.25 |" in table and "| 24.0 ns |" in table
    assert "sim_realtime_factor" not in table


def test_a_report_section_and_its_errors(tmp_path):
    report = tmp_path / "report.md"
    report.write_text("# r\n\n## Safety\n\nSums.\n\n| a |\n|---|\n| 1 |\n\n## Other\n\ntext\n")
    assert report_table(report, "Safety") == "Sums.\n\n| a |\n|---|\n| 1 |"
    with pytest.raises(DocsError, match="no section '## Missing'"):
        report_table(report, "Missing")
    with pytest.raises(DocsError, match="holds no table"):
        report_table(report, "Other")


def test_the_command_rewrites_a_page_and_refuses_bad_input(tmp_path, capsys):
    bench = tmp_path / "bench.json"
    bench.write_text(json.dumps({"sim_realtime_factor": 999.0}))
    page = tmp_path / "perf.md"
    page.write_text("<!-- generated: bench from x -->\n<!-- end: bench -->\n")
    assert main(["docs", "bench", "--json", str(bench), "--page", str(page)]) == 0
    assert "| 999.0 / - |" in page.read_text()
    before = page.read_text()
    bench.write_text("{}")
    assert main(["docs", "bench", "--json", str(bench), "--page", str(page)]) == 2
    assert main(["docs", "report", "--report", str(tmp_path), "--section", "Safety",
                 "--page", str(page), "--block", "bench"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and "not the output of hybrid-drive bench" in err[0]
    assert "cannot read" in err[1] and page.read_text() == before


def test_the_perception_table_has_a_column_per_evaluation():
    from hybrid_drive.analysis.docs_tables import PERCEPTION_ROWS, perception_table

    report = {"overall": {"boundary_precision_5px": 0.772, "heading_read_slope": 1.0208,
                          "lane_point_error_px_median": 1.519},
              "range_errors": [{"range_m": [0.0, 10.0], "detection_rate": 0.9}],
              "by_road": {"left curve": {"heading_bias_rad_median": -0.0236}}}
    table = perception_table([("a", report), ("b", {"overall": {}})]).splitlines()
    assert table[0] == "| figure (all rows of the table) | a | b | target | paper (RVD) |"
    assert len(table) == len(PERCEPTION_ROWS) + 2
    rows = {line.split(" | ")[0][2:]: line for line in table[2:]}
    assert "| 77.2 % | - |" in rows["boundary precision at 5 px"]
    assert "| 1.021 | - |" in rows["heading read (slope on the true)"]
    assert "| 90.0 % | - |" in rows["obstacles beside the car (0-10 m) detected"]
    assert "| -0.0236 | - |" in rows["heading bias in left curves [rad]"]
    assert "| - | - |" in rows["heading bias in right curves [rad]"]


def test_every_relative_link_of_the_readme_and_the_docs_resolves():
    import re

    pages = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
    for page in pages:
        for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", page.read_text()):
            if "://" in target:
                continue
            assert (page.parent / target).exists(), f"{page.name} links to missing {target}"


def test_the_recipe_and_sweep_bench_tables():
    from hybrid_drive.analysis.docs_tables import SWEEP_BENCH_ROWS, recipe_table

    meta = {"recipe": {"base_epochs": 14, "round_epochs": 4},
            "stages": [{"stage": "base data", "seconds": 120.0},
                       {"stage": "round 0 training", "seconds": 600.0},
                       {"stage": "round 1 training", "seconds": 60.0, "skipped": True,
                        "epochs": 3}]}
    table = recipe_table(meta)
    assert "| round 0 training (at most 14 epochs) | 10.0 |" in table
    assert "| round 1 training (3 of at most 4 epochs) (skipped: resumed) | 1.0 |" in table
    assert table.endswith("| **all** | 13.0 |")
    with pytest.raises(DocsError, match="no stages"):
        recipe_table({})
    sweep = bench_table({"sweep_workload": "32 runs", "sweep_local_runs_per_s_1": 1.6})
    assert len(sweep.splitlines()) == len(SWEEP_BENCH_ROWS) + 2 and "| 1.6 / - / - |" in sweep


def test_the_evaluation_tables_are_copied_without_the_frame_rate(tmp_path, capsys):
    folder = tmp_path / "ev"
    folder.mkdir()
    (folder / "perception.md").write_text("Perception on 3 frames; 5.5 ms a frame.\n\n"
                                          "**Free space [%]**\n\n| a |\n|---|\n| 1 |\n")
    page = tmp_path / "p.md"
    page.write_text("<!-- generated: evaluation from x -->\n<!-- end: evaluation -->\n")
    assert main(["docs", "evaluation", "--eval", str(folder), "--page", str(page)]) == 0
    text = page.read_text()
    assert "**Free space [%]**" in text and "5.5 ms" not in text
    (folder / "perception.md").write_text("something else\n")
    assert main(["docs", "evaluation", "--eval", str(folder), "--page", str(page)]) == 2
    assert "not the output of hybrid-drive evaluate perception" in capsys.readouterr().err
