"""Argument types for the command line: a bad number is one clear argparse error
(``antfield launch: error: argument --timeout: must be >= 0, got -5``, exit 2) before
anything starts, never a traceback from deep inside or a value silently accepted."""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable


def _number(kind: type[int] | type[float], text: str) -> float:
    try:
        value = kind(text)
    except ValueError:
        name = "a whole number" if kind is int else "a number"
        raise argparse.ArgumentTypeError(f"expected {name}, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be finite, got {text!r}")
    return value


def at_least(low: float, kind: type[int] | type[float] = float) -> Callable[[str], float]:
    """A number >= ``low``."""

    def parse(text: str) -> float:
        value = _number(kind, text)
        if value < low:
            raise argparse.ArgumentTypeError(f"must be >= {low:g}, got {text}")
        return value

    parse.__name__ = f"{kind.__name__} >= {low:g}"
    return parse


def above(low: float, kind: type[int] | type[float] = float) -> Callable[[str], float]:
    """A number > ``low``."""

    def parse(text: str) -> float:
        value = _number(kind, text)
        if value <= low:
            raise argparse.ArgumentTypeError(f"must be > {low:g}, got {text}")
        return value

    parse.__name__ = f"{kind.__name__} > {low:g}"
    return parse


def non_negative_int(text: str) -> int:
    """A whole number >= 0 (a seed, a count that may be 0)."""
    return int(at_least(0, int)(text))


def positive_int(text: str) -> int:
    """A whole number >= 1."""
    return int(at_least(1, int)(text))


def non_negative_float(text: str) -> float:
    """A number >= 0 (a timeout where 0 means none, a duration)."""
    return float(at_least(0.0)(text))


def positive_float(text: str) -> float:
    """A number > 0 (a rate, a speed factor)."""
    return float(above(0.0)(text))


def port(text: str) -> int:
    """A TCP/UDP port, 0 (any free one) to 65535."""
    value = int(_number(int, text))
    if not 0 <= value <= 65535:
        raise argparse.ArgumentTypeError(f"must be a port from 0 to 65535, got {text}")
    return value
