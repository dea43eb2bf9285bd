"""The package's layers, checked on its source (docs/design.md, "Architecture").

Subpackages of ``src/uavqirl``, lowest first: model, agents, experiments, reporting, studies,
cli. A module imports only from its own layer or lower ones (imports inside functions
included), never another module's private names, and stays below the size limit.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "src" / "uavqirl"
LAYERS = ("model", "agents", "experiments", "reporting", "studies", "cli")
MAX_LINES = 600
MODULES = sorted(p for p in PACKAGE.rglob("*.py") if p.parent != PACKAGE)


def _layer(module: str) -> str | None:
    """The layer of a dotted ``uavqirl.LAYER...`` name (None: the top package or outside)."""
    parts = module.split(".")
    if parts[0] != "uavqirl" or len(parts) < 2:
        return None
    return parts[1] if parts[1] in LAYERS else None


def _name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path) -> list[tuple[int, str, list[str]]]:
    """(line, module, names) of every import in the file, relative ones resolved."""
    return _imports_of(path.read_text(encoding="utf-8"), _name(path), path.name == "__init__.py")


def _imports_of(source: str, module: str, is_package: bool) -> list[tuple[int, str, list[str]]]:
    tree = ast.parse(source)
    here = module.split(".")
    package = here if is_package else here[:-1]
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, alias.name, []) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join([*package[:len(package) - node.level + 1], *filter(None, [base])])
            out.append((node.lineno, base, [alias.name for alias in node.names]))
    return out


def test_every_module_is_in_a_layer() -> None:
    assert MODULES
    for path in MODULES:
        assert _layer(_name(path)) is not None, path


@pytest.mark.parametrize("path", MODULES, ids=lambda p: _name(p))
def test_imports_flow_one_way(path: Path) -> None:
    own = LAYERS.index(_layer(_name(path)) or "")
    upward = [f"line {line}: {module}" for line, module, _ in _imports(path)
              if (layer := _layer(module)) is not None and LAYERS.index(layer) > own]
    assert not upward, f"{_name(path)} imports a higher layer: {upward}"


@pytest.mark.parametrize("path", MODULES, ids=lambda p: _name(p))
def test_no_module_imports_another_modules_private_names(path: Path) -> None:
    private = [f"line {line}: {module}.{name}" for line, module, names in _imports(path)
               if module.startswith("uavqirl") for name in names
               if name.startswith("_") and not name.startswith("__")]
    assert not private


@pytest.mark.parametrize("path", MODULES, ids=lambda p: _name(p))
def test_modules_stay_small(path: Path) -> None:
    lines = len(path.read_text(encoding="utf-8").splitlines())
    assert lines <= MAX_LINES, f"{_name(path)}: {lines} lines"


def test_the_import_walker_sees_lazy_relative_and_private_imports() -> None:
    # So that the checks above can fail: an import inside a function, a relative one.
    source = "def f():\n    from uavqirl.cli.app import _x\n    from ..cli import app\n"
    found = _imports_of(source, "uavqirl.model.probe", is_package=False)
    assert found == [(2, "uavqirl.cli.app", ["_x"]), (3, "uavqirl.cli", ["app"])]
    assert [_layer(module) for _, module, _ in found] == ["cli", "cli"]
    assert _layer("uavqirl") is None
    assert _name(PACKAGE / "model" / "objectives.py") == "uavqirl.model.objectives"


# Rooms inside a layer, and no circles between files ------------------------------------------

ROOMS: dict[str, tuple[str, ...]] = {
    "model": ("arrays", "numbers", "limits", "world", "scenarios", "objectives", "uav", "teams",
              "planners"),
    "experiments": ("records", "storage", "team_runs", "runs", "sweeps"),
    "reporting": ("style", "document", "numbers", "judgement", "figures", "documents"),
}
"""Each big layer's rooms (a subpackage, or a file of its own), lowest first: a file imports
from its own room or lower ones only (docs/design.md, "Architecture")."""
MAX_ROOM_FILES = 15
"""No folder of the package holds more modules than this (``__init__.py`` not counted)."""


def _runtime_imports(path: Path) -> list[tuple[int, str]]:
    """(line, module) of every import that runs (inside functions too), not of those under
    ``if TYPE_CHECKING:`` (annotations only); ``from P import m`` names module ``P.m`` where
    ``m`` is a module of the package."""
    source = path.read_text(encoding="utf-8")
    tree = ast.parse(source)
    skipped: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            skipped |= {id(n) for child in node.body for n in ast.walk(child)}
    name = _name(path)
    here = name.split(".")
    package = here if path.name == "__init__.py" else here[:-1]
    out = []
    for node in ast.walk(tree):
        if id(node) in skipped:
            continue
        if isinstance(node, ast.Import):
            out += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join([*package[:len(package) - node.level + 1], *filter(None, [base])])
            for alias in node.names:
                full = f"{base}.{alias.name}"
                out.append((node.lineno, full if full in _MODULE_NAMES else base))
    return out


_MODULE_NAMES = {_name(p) for p in PACKAGE.rglob("*.py")}


def _graph() -> dict[str, set[str]]:
    return {_name(p): {m for _, m in _runtime_imports(p) if m in _MODULE_NAMES and m != _name(p)}
            for p in PACKAGE.rglob("*.py")}


def _circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                out.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_no_files_import_each_other_in_circles() -> None:
    assert _circles(_graph()) == []


def test_the_circle_finder_finds_circles() -> None:
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}, "e": set()}
    assert _circles(graph) == [["a", "b", "c"]]
    assert _circles({"a": {"b"}, "b": set()}) == []


def _room(module: str) -> tuple[str, int] | None:
    """(layer, rank of the room) of a module of a layer with rooms, else None."""
    parts = module.split(".")
    if len(parts) < 3 or parts[1] not in ROOMS:
        return None
    rooms = ROOMS[parts[1]]
    assert parts[2] in rooms, f"{module}: in no room of {parts[1]}/ (ROOMS)"
    return parts[1], rooms.index(parts[2])


@pytest.mark.parametrize("path", MODULES, ids=lambda p: _name(p))
def test_rooms_import_only_their_own_or_lower_rooms(path: Path) -> None:
    here = _room(_name(path))
    if here is None:
        return
    upward = [f"line {line}: {module}" for line, module in _runtime_imports(path)
              if (there := _room(module)) is not None and there[0] == here[0]
              and there[1] > here[1]]
    assert not upward, f"{_name(path)} imports a higher room: {upward}"


def test_rooms_stay_small() -> None:
    folders = {p.parent for p in PACKAGE.rglob("*.py")}
    sizes = {str(f.relative_to(PACKAGE)): sum(1 for p in f.glob("*.py") if p.name != "__init__.py")
             for f in folders}
    assert all(n <= MAX_ROOM_FILES for n in sizes.values()), sizes
