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
