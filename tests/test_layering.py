"""Dependencies point one way (docs/design.md, "Layering"): the import graph, function-level
and type-checking imports included, has no cycle; the simulator and the core import no layer
above them."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: Package -> its folder (``models/``, ``planners/``, ``estimators/`` map into hybrid_drive).
PACKAGES = {"hybrid_drive": ROOT / "hybrid_drive", "hybrid_drive.models": ROOT / "models",
            "hybrid_drive.planners": ROOT / "planners",
            "hybrid_drive.estimators": ROOT / "estimators"}
#: The core: shared types, the vehicle's parameters, the car-side pipeline and what it runs.
CORE = ("types", "_checks", "vehicle_params", "controllers", "camera", "geometry", "cognitive",
        "tracking", "pipeline", "faults")
#: What sits above the core and the simulator.
ABOVE_SIM = ("hybrid_drive.models", "hybrid_drive.planners", "hybrid_drive.estimators",
             "hybrid_drive.registry", "hybrid_drive.config", "hybrid_drive.runs",
             "hybrid_drive.arbiter", "hybrid_drive.cli", "hybrid_drive.demo", "hybrid_drive.bench",
             "hybrid_drive.analysis", "hybrid_drive.sweep", "hybrid_drive.dataset",
             "hybrid_drive.envs")


def _modules() -> dict[str, Path]:
    out = {}
    for package, folder in PACKAGES.items():
        for path in folder.rglob("*.py"):
            parts = [p for p in path.relative_to(folder).with_suffix("").parts if p != "__init__"]
            if package == "hybrid_drive" and parts and parts[0] in ("models", "planners",
                                                                    "estimators"):
                continue
            out[".".join([package, *parts])] = path
    return out


def _graph() -> dict[str, set[str]]:
    modules = _modules()

    def known(name: str) -> str | None:
        while name and name not in modules:
            name = name.rpartition(".")[0]
        return name or None

    graph = {}
    for name, path in modules.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        edges = set()
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    up = package.split(".")[:len(package.split(".")) - node.level + 1]
                    base = ".".join(up + ([node.module] if node.module else []))
                targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in modules else base
                           for a in node.names]
            else:
                continue
            edges |= {t for t in map(known, targets) if t is not None and t != name}
        graph[name] = edges
    return graph


GRAPH = _graph()


def _cycle() -> list[str] | None:
    """One import cycle, or None."""
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(v: str) -> list[str] | None:
        state[v] = 1
        stack.append(v)
        for w in sorted(GRAPH[v]):
            if state.get(w) == 1:
                return stack[stack.index(w):] + [w]
            if w not in state and (found := visit(w)):
                return found
        stack.pop()
        state[v] = 2
        return None

    for v in sorted(GRAPH):
        if v not in state and (found := visit(v)):
            return found
    return None


def test_the_graph_sees_the_project():
    assert len(GRAPH) > 60 and "hybrid_drive.sim.simulator" in GRAPH
    assert "hybrid_drive.planners.nmpc" in GRAPH["hybrid_drive.registry"]


def test_there_is_no_import_cycle():
    cycle = _cycle()
    assert cycle is None, " -> ".join(cycle)


@pytest.mark.parametrize("module", sorted(m for m in GRAPH if m.startswith("hybrid_drive.sim")))
def test_the_simulator_imports_no_layer_above_it(module):
    above = {t for t in GRAPH[module] if t.startswith(ABOVE_SIM)}
    assert not above, f"{module} imports {sorted(above)}"


@pytest.mark.parametrize("module", [f"hybrid_drive.{m}" for m in CORE])
def test_the_core_imports_neither_the_simulator_nor_any_layer_above(module):
    up = {t for t in GRAPH[module] if t.startswith(("hybrid_drive.sim", *ABOVE_SIM))}
    assert not up, f"{module} imports {sorted(up)}"


def test_a_cycle_through_a_function_level_import_would_be_found(monkeypatch):
    import sys

    graph = {**GRAPH, "hybrid_drive.controllers": GRAPH["hybrid_drive.controllers"]
             | {"hybrid_drive.registry"}}
    monkeypatch.setattr(sys.modules[__name__], "GRAPH", graph)
    cycle = _cycle()
    assert cycle is not None and "hybrid_drive.registry" in cycle
