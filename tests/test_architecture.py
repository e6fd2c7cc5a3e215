"""The package's layout rules, checked so the next change cannot quietly break
them: the layer and forbidden-import contracts of ``.importlinter``, no import
cycle (module-level or inside functions), modules and functions within the
sizes of ``tools/check_layout.py``, and the stages that must not load the
optimiser (numba) when imported."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_import_contracts_hold():
    exe = Path(sys.executable).with_name("lint-imports")
    r = subprocess.run([str(exe), "--no-cache"], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr  # lint-imports exits 1 when a contract is broken
    assert "0 broken" in r.stdout


def _cycles(graph, modules: set[str]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []
    counter = [0]

    def visit(m: str) -> None:
        index[m] = low[m] = counter[0]
        counter[0] += 1
        stack.append(m)
        on.add(m)
        for n in graph.find_modules_directly_imported_by(m):
            if n not in modules:
                continue
            if n not in index:
                visit(n)
                low[m] = min(low[m], low[n])
            elif n in on:
                low[m] = min(low[m], index[n])
        if low[m] == index[m]:
            comp = []
            while True:
                n = stack.pop()
                on.discard(n)
                comp.append(n)
                if n == m:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    sys.setrecursionlimit(10_000)
    for m in sorted(modules):
        if m not in index:
            visit(m)
    return out


class _ToyGraph:
    def __init__(self, edges: dict[str, set[str]]):
        self.edges = edges

    def find_modules_directly_imported_by(self, m: str) -> set[str]:
        return self.edges.get(m, set())


def test_cycle_finder_finds_a_function_level_cycle():
    g = _ToyGraph({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}})
    assert _cycles(g, {"a", "b", "c", "d"}) == [["a", "b", "c"]]


def test_no_import_cycles():
    grimp = pytest.importorskip("grimp")  # installed with import-linter
    sys.path.insert(0, str(ROOT))
    try:
        graph = grimp.build_graph("uavmission", cache_dir=None)
    finally:
        sys.path.remove(str(ROOT))
    modules = set(graph.modules)
    assert "uavmission.planner._kernels" in modules
    assert _cycles(graph, modules) == []


def test_modules_and_functions_within_their_sizes():
    r = subprocess.run([sys.executable, str(ROOT / "tools" / "check_layout.py")], capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 0, r.stdout


@pytest.mark.parametrize("module", ["uavmission.validate", "uavmission.link", "uavmission.missions.export",
                                    "uavmission.plandir", "uavmission.flight", "uavmission.validate.plots"])
def test_stage_does_not_load_the_optimiser(module):
    code = (f"import sys, {module}; bad = [m for m in ('numba', 'uavmission.planner', 'mavsdk') if m in sys.modules];"
            f" assert not bad, bad")
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
