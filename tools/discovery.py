"""Where the ``antfield`` command finds its subcommands and bench suites, and when the
process started. Below every command module (they import it, never :mod:`tools.cli`),
and light: ``antfield --help`` reads each command's summary from its source here rather
than importing the command."""

from __future__ import annotations

import ast
import importlib
import importlib.util
import pkgutil
import time
from pathlib import Path

STARTED = time.monotonic()
"""When this process started the command (the launcher's time zero)."""


def discover(package: str) -> list[str]:
    pkg = importlib.import_module(package)
    return sorted(m.name for m in pkgutil.iter_modules(pkg.__path__) if not m.name.startswith("_"))


def command_summary(name: str) -> str | None:
    """The ``help=`` of the ``add_parser`` call in ``tools/commands/NAME.py``'s
    ``register``, read from the source without importing the module."""
    spec = importlib.util.find_spec(f"tools.commands.{name}")
    if spec is None or spec.origin is None:
        return None
    tree = ast.parse(Path(spec.origin).read_text(encoding="utf-8"))
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and getattr(node.func, "attr", None) == "add_parser":
            for kw in node.keywords:
                if kw.arg == "help" and isinstance(kw.value, ast.Constant):
                    return str(kw.value.value)
    return None
