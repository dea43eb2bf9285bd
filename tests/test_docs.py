"""What README.md and docs/ show a user still works: every import in their code blocks, every
dotted ``uavqirl.`` name they cite, and the old flat module paths."""

from __future__ import annotations

import importlib
import re
from pathlib import Path

import pytest

import uavqirl

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
IMPORT = re.compile(r"^\s*(from uavqirl[\w.]* import [\w, ]+|import uavqirl[\w.]*)\s*(#.*)?$")
DOTTED = re.compile(r"`(uavqirl(?:\.\w+)+)")


def _code_lines(page: Path) -> list[str]:
    lines, inside = [], False
    for line in page.read_text(encoding="utf-8").splitlines():
        if line.lstrip().startswith("```"):
            inside = not inside
        elif inside:
            lines.append(line)
    return lines


INLINE_IMPORT = re.compile(r"`(from uavqirl[\w.]* import [\w, ]+)`")
IMPORTS = sorted({m.group(1).strip().rstrip(",") for page in PAGES for line in _code_lines(page)
                  if (m := IMPORT.match(line))}
                 | {m.group(1).strip().rstrip(",") for page in PAGES
                    for m in INLINE_IMPORT.finditer(page.read_text(encoding="utf-8"))})
NAMES = sorted({m.group(1) for page in PAGES
                for m in DOTTED.finditer(page.read_text(encoding="utf-8"))})


def _resolve(dotted: str) -> object:
    """The module or attribute a dotted name names (the longest importable module prefix)."""
    parts = dotted.split(".")
    for cut in range(len(parts), 0, -1):
        try:
            value: object = importlib.import_module(".".join(parts[:cut]))
        except ModuleNotFoundError:
            continue
        for attribute in parts[cut:]:
            value = getattr(value, attribute)
        return value
    raise ModuleNotFoundError(dotted)


def test_the_pages_show_imports_and_names() -> None:
    assert len(IMPORTS) >= 6
    assert len(NAMES) >= 30


@pytest.mark.parametrize("statement", IMPORTS)
def test_every_import_the_docs_show_works(statement: str) -> None:
    exec(statement, {})


@pytest.mark.parametrize("name", NAMES)
def test_every_dotted_name_the_docs_cite_resolves(name: str) -> None:
    if name == "uavqirl.UAVUplink-v0" or name.endswith((".py", ".toml", ".md", ".json")):
        pytest.skip("an id or a file name, not a Python name")
    assert _resolve(name) is not None


@pytest.mark.parametrize(("old", "new"), sorted(uavqirl.MOVED.items()))
def test_old_module_paths_are_the_moved_modules(old: str, new: str) -> None:
    assert importlib.import_module(old) is importlib.import_module(new)
