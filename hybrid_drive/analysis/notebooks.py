"""Notebooks stored with their outputs, and the check that keeps those outputs from rotting.

A notebook of ``notebooks/`` that is stored with its outputs has one code cell tagged
``key-numbers`` that prints, as its last line, a JSON object of the numbers its conclusions
rest on. :func:`check_key_numbers` executes a fresh copy and compares them with the stored
ones within a relative tolerance, so a change of the code that moves a conclusion fails the
test suite instead of leaving a stale figure on the page. ``hybrid-drive docs notebooks``
executes notebooks and stores their outputs (:func:`store_outputs`). nbclient and nbformat
(the ``dev`` extra) are imported only here.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

KEY_TAG = "key-numbers"
#: Notebook metadata ``{"hybrid_drive": {"size": "small"}}``: stored and checked at the small
#: size (a study whose full size runs past the test suite's budget; its text says where the
#: full-size figures are).
SIZE_KEY = "hybrid_drive"


class NotebookError(ValueError):
    """A notebook that fails, lacks its key numbers, or whose numbers moved."""


def _libraries():
    try:
        import nbformat
        from nbclient import NotebookClient
    except ImportError as exc:
        raise NotebookError(f"executing notebooks needs nbclient and nbformat (pip install -e "
                            f"'.[dev]'): {exc}") from None
    return nbformat, NotebookClient


def execute(path: Path, workdir: Path, small: bool = False, timeout_s: int = 300):
    """The notebook at ``path`` executed in ``workdir`` (``small``: with
    ``HYBRID_DRIVE_NOTEBOOK_SMALL=1``, the size the test suite runs a notebook kept without
    outputs at).

    Raises
    ------
    NotebookError
        A cell failed (its error named).
    """
    import os

    nbformat, NotebookClient = _libraries()
    nb = nbformat.read(path, as_version=4)
    old = os.environ.get("HYBRID_DRIVE_NOTEBOOK_SMALL")
    os.environ["HYBRID_DRIVE_NOTEBOOK_SMALL"] = "1" if small else "0"
    try:
        NotebookClient(nb, timeout=timeout_s, kernel_name="python3",
                       resources={"metadata": {"path": str(workdir)}}).execute()
    except Exception as exc:  # nbclient's CellExecutionError and the kernel's own
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise NotebookError(f"{path.name}: a cell failed: {first}") from None
    finally:
        if old is None:
            os.environ.pop("HYBRID_DRIVE_NOTEBOOK_SMALL", None)
        else:
            os.environ["HYBRID_DRIVE_NOTEBOOK_SMALL"] = old
    return nb


def stored_small(nb) -> bool:
    """Whether ``nb`` is stored (and checked) at its small size."""
    return nb.metadata.get(SIZE_KEY, {}).get("size") == "small"


def has_outputs(nb) -> bool:
    """Whether any code cell of ``nb`` holds outputs."""
    return any(c.get("outputs") for c in nb.cells if c.cell_type == "code")


def key_numbers(nb) -> dict | None:
    """The JSON object the ``key-numbers`` cell printed last (None without such a cell or
    before it ran)."""
    for cell in nb.cells:
        if cell.cell_type == "code" and KEY_TAG in cell.get("metadata", {}).get("tags", []):
            text = "".join(o.get("text", "") for o in cell.get("outputs", [])
                           if o.get("output_type") == "stream")
            lines = text.strip().splitlines()
            return json.loads(lines[-1]) if lines else None
    return None


def _flat(value, prefix: str = "") -> dict:
    if isinstance(value, dict):
        out = {}
        for k, v in value.items():
            out.update(_flat(v, f"{prefix}{k}."))
        return out
    return {prefix.rstrip("."): value}


def compare(fresh: dict, stored: dict, rel: float = 1e-3, abs_tol: float = 1e-9) -> list[str]:
    """The keys whose numbers differ beyond the tolerance, or that only one side has."""
    a, b = _flat(fresh), _flat(stored)
    bad = sorted(set(a) ^ set(b))
    for key in sorted(set(a) & set(b)):
        x, y = a[key], b[key]
        if isinstance(x, (int, float)) and isinstance(y, (int, float)):
            if not (math.isclose(x, y, rel_tol=rel, abs_tol=abs_tol)
                    or (math.isnan(x) and math.isnan(y))):
                bad.append(f"{key}: {x!r} now, {y!r} stored")
        elif x != y:
            bad.append(f"{key}: {x!r} now, {y!r} stored")
    return bad


def check_key_numbers(path: Path, workdir: Path) -> dict:
    """Execute the stored notebook ``path`` afresh and compare its key numbers with the
    stored ones; returns the fresh ones.

    Raises
    ------
    NotebookError
        No key numbers stored, a cell failed, or numbers that moved (named).
    """
    nbformat, _ = _libraries()
    nb = nbformat.read(path, as_version=4)
    stored = key_numbers(nb)
    if stored is None:
        raise NotebookError(f"{path.name} is stored without the output of its "
                            f"'{KEY_TAG}' cell")
    fresh = key_numbers(execute(path, workdir, small=stored_small(nb)))
    bad = compare(fresh or {}, stored)
    if bad:
        raise NotebookError(f"{path.name}: key numbers moved (run hybrid-drive docs notebooks "
                            f"{path} if that is right): " + "; ".join(bad[:5]))
    return fresh


def store_outputs(path: Path, workdir: Path) -> dict:
    """Execute ``path`` (at full size, or small where its metadata says so) and write it back
    with its outputs; returns its key numbers.

    Raises
    ------
    NotebookError
        A cell failed, or the notebook has no ``key-numbers`` cell.
    """
    nbformat, _ = _libraries()
    nb = execute(path, workdir, small=stored_small(nbformat.read(path, as_version=4)))
    numbers = key_numbers(nb)
    if numbers is None:
        raise NotebookError(f"{path.name} has no code cell tagged '{KEY_TAG}' that prints a "
                            f"JSON object")
    tmp = path.with_name(f".{path.name}.tmp")
    nbformat.write(nb, tmp)
    tmp.replace(path)
    return numbers
