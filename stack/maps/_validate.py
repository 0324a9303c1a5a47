"""Turn pydantic and YAML errors into one error line naming file and field path or line."""

from __future__ import annotations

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
