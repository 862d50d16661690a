"""The import graph, computed from the source with ``ast``: no cycle, no import from a lower
layer to a higher one (README, "Packages"), the mock and the onboard path stay light, and tools/
shares helpers with tests/ only through sitl_mock.

Every import counts, also those inside functions and under ``TYPE_CHECKING``: an import inside a
function must not hide a cycle.
"""
from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

#: Layers, bottom first; a module may import modules of a lower layer and of its own package.
#: ``plan`` and ``onboard`` share a layer and never import each other.
LAYERS: tuple[tuple[str, ...], ...] = (
    ("lpmav.errors",),
    ("lpmav.polygon",),
    ("lpmav.freespace",),
    ("lpmav.rates",),
    ("lpmav.mission",),
    ("lpmav.gains",),
    ("lpmav.plan", "lpmav.onboard"),
    ("lpmav.log", "lpmav.mapimport"),
    ("lpmav.sim",),
    ("lpmav.plot",),
    ("lpmav.cli",),
    ("lpmav.__main__",),
)
#: What the mock may import from lpmav: what it needs to read a world.
MOCK_MAY_IMPORT = ("lpmav", "lpmav.errors", "lpmav.mission")
#: Beside the mock, never imported by it: the truth's judge and the flight harness that tests/ and
#: tools/ share (they run ``lpmav fly`` and read its logs, so they may import any of lpmav).
BESIDE_THE_MOCK = ("sitl_mock.judge", "sitl_mock.harness")


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path) -> set[str]:
    """Every module ``path`` imports (absolute names; ``from a import b`` gives ``a.b`` when
    ``a.b`` is a module of the repository, else ``a``)."""
    name = _module_name(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[:len(package.split(".")) - node.level + 1]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            for a in node.names:
                sub = f"{module}.{a.name}"
                out.add(sub if _exists(sub) else module)
    return out


def _exists(module: str) -> bool:
    path = ROOT.joinpath(*module.split("."))
    return path.with_suffix(".py").is_file() or (path / "__init__.py").is_file()


def _graph(*folders: str) -> dict[str, set[str]]:
    files = [p for f in folders for p in (ROOT / f).rglob("*.py")]
    return {_module_name(p): _imports(p) for p in files}


def _layer(module: str) -> tuple[int, str] | None:
    for k, names in enumerate(LAYERS):
        for n in names:
            if module == n or module.startswith(n + "."):
                return k, n
    return None


def test_lpmav_has_no_import_cycle() -> None:
    graph = _graph("lpmav", "sitl_mock")
    internal = {m: {d for d in deps if d in graph} for m, deps in graph.items()}
    state: dict[str, int] = {}
    path: list[str] = []

    def visit(m: str) -> None:
        state[m] = 1
        path.append(m)
        for d in sorted(internal[m]):
            if state.get(d) == 1:
                raise AssertionError("import cycle: " + " -> ".join(path[path.index(d):] + [d]))
            if d not in state:
                visit(d)
        path.pop()
        state[m] = 2

    for m in sorted(internal):
        if m not in state:
            visit(m)


def test_no_module_imports_a_higher_layer() -> None:
    upward = []
    for m, deps in _graph("lpmav").items():
        here = _layer(m)
        if here is None:  # lpmav/__init__.py: the public API, on top of what it re-exports
            continue
        for d in deps:
            there = _layer(d)
            if there is None or there[1] == here[1]:
                continue
            if there[0] >= here[0]:
                upward.append(f"{m} imports {d}")
    assert upward == []


@pytest.mark.parametrize("folder", ["lpmav", "sitl_mock", "tests", "tools"])
def test_every_module_is_in_a_layer_or_known(folder: str) -> None:
    """A new lpmav module must be given its place in LAYERS (and in the README)."""
    unplaced = [m for m in _graph(folder) if m.startswith("lpmav.") and _layer(m) is None]
    assert unplaced == []


def test_the_mock_imports_only_what_reads_a_world() -> None:
    found = {f"{m} imports {d}" for m, deps in _graph("sitl_mock").items() for d in deps
             if m not in BESIDE_THE_MOCK and d.split(".")[0] == "lpmav"
             and d not in MOCK_MAY_IMPORT}
    assert found == set()


def test_the_mock_never_imports_what_runs_beside_it() -> None:
    found = {f"{m} imports {d}" for m, deps in _graph("sitl_mock").items() for d in deps
             if m not in BESIDE_THE_MOCK and d in BESIDE_THE_MOCK}
    assert found == set()


@pytest.mark.parametrize("folder, other", [("tools", "tests"), ("sitl_mock", "tests"),
                                           ("sitl_mock", "tools")])
def test_tools_and_tests_share_helpers_only_through_sitl_mock(folder: str, other: str) -> None:
    """tools/ never imports tests/: what both need (the fault matrix's rows, flights and judge)
    is ``sitl_mock.harness`` and ``sitl_mock.judge``. (Tests of a tool load it by its path.)"""
    found = {f"{m} imports {d}" for m, deps in _graph(folder).items() for d in deps
             if d.split(".")[0] == other}
    assert found == set()


@pytest.mark.parametrize("module", ["sitl_mock.__main__", "sitl_mock.world", "lpmav.mission"])
def test_reading_a_world_pulls_in_no_geometry_library(module: str) -> None:
    """``python -m sitl_mock`` reads its world without shapely or scipy (mission.parse is pure)."""
    code = (f"import sys, {module}; "
            "print(sorted(m for m in ('scipy', 'shapely', 'matplotlib') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         cwd=ROOT, timeout=60)
    assert out.stdout.strip() == "[]"
