"""Every notebook in notebooks/ runs from top to bottom (so none rots). A notebook stored with
its outputs is executed afresh at full size and its key numbers must match the stored ones
(``hybrid-drive docs notebooks`` stores them); one kept without outputs runs at its small
size (``HYBRID_DRIVE_NOTEBOOK_SMALL=1``)."""

from pathlib import Path

import nbformat
import pytest

from hybrid_drive.analysis.notebooks import (check_key_numbers, compare, execute, has_outputs,
                                             key_numbers)

NOTEBOOKS = sorted((Path(__file__).parent.parent / "notebooks").glob("*.ipynb"))


@pytest.mark.slow  # a kernel per notebook: the slow lane
@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_notebook_runs(path, tmp_path):
    nb = nbformat.read(path, as_version=4)
    if has_outputs(nb):
        assert all(c.get("execution_count") for c in nb.cells if c.cell_type == "code"), \
            "a notebook with outputs is stored executed from top to bottom"
        check_key_numbers(path, tmp_path)
    else:
        execute(path, tmp_path, small=True)


def test_there_are_notebooks_and_stored_ones_have_key_numbers():
    assert NOTEBOOKS
    for path in NOTEBOOKS:
        nb = nbformat.read(path, as_version=4)
        assert not has_outputs(nb) or key_numbers(nb) is not None, path.name


def test_the_key_number_comparison():
    stored = {"a": 1.0, "b": {"c": 2.0, "d": "x"}}
    assert compare({"a": 1.0004, "b": {"c": 2.0, "d": "x"}}, stored) == []
    bad = compare({"a": 1.1, "b": {"c": 2.0, "d": "y"}, "e": 1}, stored)
    assert bad == ["e", "a: 1.1 now, 1.0 stored", "b.d: 'y' now, 'x' stored"]


def test_docs_notebooks_refuses_what_is_not_a_notebook(tmp_path, capsys):
    from hybrid_drive.cli import main

    path = tmp_path / "notes.txt"
    path.write_text("x")
    assert main(["docs", "notebooks", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "is not a notebook" in err[0]
