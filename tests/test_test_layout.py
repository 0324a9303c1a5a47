"""The layout of tests/ (issue 11 §5): tests share helpers through the tests/helpers package
(or a conftest), never through another test module or a private name, and every test
directory is a package, so two test files may share a basename."""

from __future__ import annotations

import ast
from collections.abc import Iterator
from pathlib import Path

import pytest

TESTS = Path(__file__).resolve().parent
ROOT = TESTS.parent
HELPERS = TESTS / "helpers"


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports(path: Path, source: str) -> Iterator[tuple[int, str, str | None]]:
    """(line, module, name) for every import in ``source``, function-local ones included;
    relative imports resolved against ``path``'s package; name None for ``import module``."""
    own = module_name(path).split(".")
    package = own if path.name == "__init__.py" else own[:-1]
    for node in ast.walk(ast.parse(source, str(path))):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node.lineno, alias.name, None
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - node.level + 1]
                module = ".".join([*base, *([node.module] if node.module else [])])
            else:
                module = node.module or ""
            for alias in node.names:
                yield node.lineno, module, alias.name


def problems(path: Path, source: str) -> list[str]:
    """What is wrong with the imports from tests.* of the module at ``path``."""
    out = []
    for line, module, name in imports(path, source):
        if module.split(".")[0] != "tests":
            continue
        where = f"{path.relative_to(ROOT)}:{line}"
        target = f"{module}.{name}" if name else module
        parts = target.split(".")
        if any(part.startswith("test_") for part in parts):
            out.append(f"{where}: imports from a test module ({target})")
        elif name is not None and name.startswith("_"):
            out.append(f"{where}: imports the private name {name} from {module}")
        elif parts[:2] != ["tests", "helpers"] and "conftest" not in parts:
            out.append(f"{where}: imports {target}; shared helpers live in tests/helpers")
    return out


def python_files() -> list[Path]:
    return sorted(p for p in TESTS.rglob("*.py") if "__pycache__" not in p.parts)


def test_no_test_imports_another_test_module_or_a_private_name() -> None:
    files = python_files()
    assert Path(__file__).resolve() in files and len(files) > 50  # the walk found the tree
    found = [msg for p in files for msg in problems(p, p.read_text(encoding="utf-8"))]
    assert not found, "\n".join(found)


def test_test_directories_are_packages_and_hold_only_tests() -> None:
    """A directory without __init__.py is imported by basename (rootless): two test files
    of the same name there clash. Helpers, scripts the tests run included, live in
    tests/helpers."""
    found = []
    for p in python_files():
        if not (p.parent / "__init__.py").exists():
            found.append(f"{p.relative_to(ROOT)}: its directory has no __init__.py")
        if HELPERS not in p.parents and not (
            p.name.startswith("test_") or p.name in ("__init__.py", "conftest.py")
        ):
            found.append(f"{p.relative_to(ROOT)}: not a test; move it to tests/helpers")
    assert not found, "\n".join(found)


@pytest.mark.parametrize(
    ("path", "source", "expected"),
    [
        ("tests/maps/test_a.py", "from tests.maps.test_b import octile", "a test module"),
        ("tests/maps/test_a.py", "from .test_b import octile", "(tests.maps.test_b.octile)"),
        ("tests/maps/test_a.py", "from tests.maps import test_b", "a test module"),
        ("tests/maps/test_a.py", "import tests.maps.test_b", "a test module"),
        ("tests/maps/test_a.py", "def f():\n    from tests.helpers.procs import _stat",
         "private name _stat"),
        ("tests/maps/test_a.py", "from tests.recording import traffic", "tests/helpers"),
        ("tests/maps/__init__.py", "from . import helpers", "tests/helpers"),
        ("tests/maps/test_a.py", "from tests.helpers.procs import free_port", None),
        ("tests/maps/test_a.py", "from ..helpers.movingai import octile_strict", None),
        ("tests/maps/test_a.py", "from stack.nav.planners._search import _x", None),
    ],
)
def test_the_checker_flags_what_it_should(path: str, source: str, expected: str | None) -> None:
    found = problems(ROOT / path, source)
    if expected is None:
        assert found == []
    else:
        assert len(found) == 1 and expected in found[0], found
