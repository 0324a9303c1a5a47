"""Turn pydantic validation errors into one ConfigError line naming file and field path."""

from __future__ import annotations

from pydantic import ValidationError

from stack.errors import ConfigError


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
