"""Turn pydantic and YAML errors into one error line naming file and field path or line,
and hold every map to one size limit before it is allocated."""

from __future__ import annotations

import os

import yaml
from pydantic import ValidationError

from stack.errors import ConfigError, MapFormatError


def field_path(loc: tuple[int | str, ...]) -> str:
    """Dotted field path of a pydantic error location: ``map.cells.rectangles.2.width``."""
    return ".".join(str(part) for part in loc) or "<root>"


def validation_error(source: object, err: ValidationError) -> ConfigError:
    """A ConfigError '<file>: <field>: <what>' for each problem pydantic found."""
    parts = []
    for item in err.errors():
        msg = str(item["msg"])
        for prefix in ("Value error, ", "Assertion failed, "):
            if msg.startswith(prefix):
                msg = msg[len(prefix) :]
        if item["type"] == "extra_forbidden":
            msg = "unknown key (not allowed here)"
        elif item["type"] == "missing":
            msg = "required key is missing"
        parts.append(f"{field_path(tuple(item['loc']))}: {msg}")
    return ConfigError(f"{source}: " + "; ".join(parts))


def yaml_error(source: object, err: yaml.YAMLError) -> MapFormatError:
    """A one-line MapFormatError for a YAML syntax error, at the line PyYAML blames."""
    mark = getattr(err, "problem_mark", None)
    line = mark.line + 1 if mark is not None else None
    problem = getattr(err, "problem", None) or str(err).splitlines()[0]
    context = getattr(err, "context", None)
    context_mark = getattr(err, "context_mark", None)
    if context and context_mark is not None:
        problem = f"{problem} ({context} from line {context_mark.line + 1})"
    elif context:
        problem = f"{problem} ({context})"
    return MapFormatError(source, f"invalid YAML: {problem}", line)


MAX_MAP_CELLS = 4096 * 4096
"""Largest map (rows x cols) read or generated unless ``ANTFIELD_MAX_MAP_CELLS`` says
otherwise: what the planners handle on a 24 GiB machine with room for the rest of the
graph. A larger map is refused before anything is allocated for it."""
MAX_MAP_CELLS_ENV = "ANTFIELD_MAX_MAP_CELLS"


def max_map_cells() -> int:
    """The limit in force: ``ANTFIELD_MAX_MAP_CELLS`` when set, else :data:`MAX_MAP_CELLS`."""
    text = os.environ.get(MAX_MAP_CELLS_ENV)
    if text is None or not text.strip():
        return MAX_MAP_CELLS
    try:
        value = int(text)
    except ValueError:
        raise ConfigError(
            f"{MAX_MAP_CELLS_ENV}={text!r}: expected a whole number of cells"
        ) from None
    if value < 1:
        raise ConfigError(f"{MAX_MAP_CELLS_ENV}={text!r}: must be >= 1")
    return value


def check_map_size(rows: int, cols: int) -> None:
    """ValueError (for a validator) or nothing: ``rows x cols`` is within the limit."""
    limit = max_map_cells()
    if rows * cols > limit:
        raise ValueError(
            f"{rows}x{cols} = {rows * cols:,} cells is over the limit of {limit:,} cells; "
            f"a larger map needs {MAX_MAP_CELLS_ENV} set (and the memory for it)"
        )
