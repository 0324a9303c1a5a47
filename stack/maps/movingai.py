"""MovingAI benchmark ``.map`` and ``.scen`` files (movingai.com/benchmarks/formats.html).

A ``.map`` file is a header ``type octile`` / ``height H`` / ``width W`` / ``map``
followed by H lines of W characters; (0, 0) is the upper-left cell, so a line is a
grid row (row 0 at the top, as in :class:`~stack.nav.grid.GridMap`) and MovingAI
``x`` is the column, ``y`` the row.

Characters, after the benchmark's legend:

- ``.`` and ``G`` passable terrain: free.
- ``S`` swamp, "passable from regular terrain": free.
- ``@`` and ``O`` out of bounds, ``T`` trees (unpassable): blocked.
- ``W`` water, "traversable, but not passable from terrain": blocked, since a
  ground robot starting on terrain can never enter it.

The writer emits only ``.`` and ``@``. A ``.scen`` file is ``version 1`` (or
``version 1.0``) and then one tab-separated problem a line: bucket, map, map width,
map height, start x, start y, goal x, goal y, optimal length. The benchmark's optimal
lengths use 1 / sqrt(2) step costs and no corner cutting: the ``strict`` rule.
Parsers are pure (text in); ``load_*`` / ``save_*`` are the thin file wrappers.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from stack.errors import MapFormatError
from stack.maps._validate import check_map_size
from stack.nav.grid import Cell, GridMap

FREE_CHARS = frozenset(".GS")
BLOCKED_CHARS = frozenset("@OTW")


@dataclass(frozen=True)
class Problem:
    """One ``.scen`` line; start and goal as numpy ``(row, col)`` = MovingAI ``(y, x)``."""

    start: Cell
    goal: Cell
    optimal: float
    bucket: int
    map_name: str
    width: int
    height: int


def _read_text(path: Path) -> str:
    try:
        return path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise MapFormatError(path, "no such file") from None
    except (OSError, ValueError) as err:  # ValueError: undecodable, or a NUL in the path
        raise MapFormatError(path, f"cannot read: {err}") from err


def parse_movingai_map(
    text: str, source: object = "<string>", *, cell_m: float = 1.0, name: str | None = None
) -> GridMap:
    """A GridMap from the text of a MovingAI ``.map`` file (pure)."""
    lines = text.splitlines()
    header: dict[str, int | str] = {}
    i = 0
    while True:
        if i >= len(lines):
            raise MapFormatError(source, "header ends before the 'map' line", len(lines) or 1)
        words = lines[i].split()
        i += 1
        if not words:
            continue
        key = words[0].lower()
        if key == "map" and len(words) == 1:
            break
        if key not in ("type", "height", "width") or len(words) != 2:
            raise MapFormatError(
                source, f"expected 'type', 'height', 'width' or 'map', got {lines[i - 1]!r}", i
            )
        if key in header:
            raise MapFormatError(source, f"duplicate header key {key!r}", i)
        if key == "type":
            if words[1] != "octile":
                raise MapFormatError(source, f"map type must be 'octile', got {words[1]!r}", i)
            header[key] = words[1]
        else:
            try:
                value = int(words[1])
            except ValueError:
                raise MapFormatError(
                    source, f"{key} must be an integer, got {words[1]!r}", i
                ) from None
            if value < 1:
                raise MapFormatError(source, f"{key} must be positive, got {value}", i)
            header[key] = value
    for key in ("type", "height", "width"):
        if key not in header:
            raise MapFormatError(source, f"header has no {key!r} line", i)
    height, width = int(header["height"]), int(header["width"])
    try:
        check_map_size(height, width)
    except ValueError as err:
        raise MapFormatError(source, str(err), i) from None
    occ = np.zeros((height, width), dtype=bool)
    for row in range(height):
        lineno = i + row + 1
        if i + row >= len(lines):
            raise MapFormatError(
                source, f"expected {height} map rows, file ends after {row}", lineno - 1
            )
        line = lines[i + row]
        if len(line) != width:
            raise MapFormatError(source, f"expected {width} columns, got {len(line)}", lineno)
        for col, ch in enumerate(line):
            if ch in BLOCKED_CHARS:
                occ[row, col] = True
            elif ch not in FREE_CHARS:
                raise MapFormatError(
                    source,
                    f"column {col}: unknown map character {ch!r} (use . G S @ O T W)",
                    lineno,
                )
    for extra, line in enumerate(lines[i + height :], start=i + height + 1):
        if line.strip():
            raise MapFormatError(source, f"unexpected text after the {height} map rows", extra)
    if name is None:
        name = Path(str(source)).stem if source != "<string>" else "movingai"
    return GridMap(occ, cell_m, name=name)


def format_movingai_map(grid: GridMap) -> str:
    """The ``.map`` text of a grid: ``.`` free, ``@`` blocked."""
    rows = ("".join("@" if b else "." for b in row) for row in grid.occupancy.tolist())
    body = "\n".join(rows)
    return f"type octile\nheight {grid.rows}\nwidth {grid.cols}\nmap\n{body}\n"


def load_movingai_map(path: str | Path, *, cell_m: float = 1.0) -> GridMap:
    """Read a MovingAI ``.map`` file."""
    p = Path(path)
    return parse_movingai_map(_read_text(p), p, cell_m=cell_m, name=p.stem)


def save_movingai_map(grid: GridMap, path: str | Path) -> None:
    """Write a grid as a MovingAI ``.map`` file."""
    Path(path).write_text(format_movingai_map(grid), encoding="utf-8")


def _int_field(source: object, lineno: int, what: str, text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise MapFormatError(source, f"{what} must be an integer, got {text!r}", lineno) from None


def parse_scen(text: str, source: object = "<string>") -> list[Problem]:
    """Problems from the text of a MovingAI ``.scen`` file (pure)."""
    lines = text.splitlines()
    first = next((n for n, line in enumerate(lines) if line.strip()), None)
    if first is None:
        raise MapFormatError(source, "empty scenario file; expected 'version 1'", 1)
    words = lines[first].split()
    if len(words) != 2 or words[0] != "version" or words[1] not in ("1", "1.0"):
        raise MapFormatError(
            source, f"expected 'version 1' header, got {lines[first]!r}", first + 1
        )
    problems: list[Problem] = []
    for lineno, line in enumerate(lines[first + 1 :], start=first + 2):
        if not line.strip():
            continue
        fields = line.rstrip("\r\n").split("\t")
        if len(fields) != 9:
            raise MapFormatError(
                source, f"expected 9 tab-separated fields, got {len(fields)}", lineno
            )
        bucket = _int_field(source, lineno, "bucket", fields[0])
        width = _int_field(source, lineno, "map width", fields[2])
        height = _int_field(source, lineno, "map height", fields[3])
        sx = _int_field(source, lineno, "start x", fields[4])
        sy = _int_field(source, lineno, "start y", fields[5])
        gx = _int_field(source, lineno, "goal x", fields[6])
        gy = _int_field(source, lineno, "goal y", fields[7])
        try:
            optimal = float(fields[8])
        except ValueError:
            raise MapFormatError(
                source, f"optimal length must be a number, got {fields[8]!r}", lineno
            ) from None
        if not (math.isfinite(optimal) and optimal >= 0):
            raise MapFormatError(source, f"optimal length must be >= 0, got {optimal}", lineno)
        for what, x, y in (("start", sx, sy), ("goal", gx, gy)):
            if not (0 <= x < width and 0 <= y < height):
                raise MapFormatError(
                    source, f"{what} x={x} y={y} outside the {width}x{height} map", lineno
                )
        problems.append(Problem((sy, sx), (gy, gx), optimal, bucket, fields[1], width, height))
    return problems


def check_problems(grid: GridMap, problems: Sequence[Problem], source: object) -> None:
    """Raise MapFormatError when a problem's size disagrees with grid or its ends are blocked."""
    for n, p in enumerate(problems, start=1):
        if (p.width, p.height) != (grid.cols, grid.rows):
            raise MapFormatError(
                source,
                f"problem {n}: map size {p.width}x{p.height} differs from "
                f"{grid.name!r} ({grid.cols}x{grid.rows})",
            )
        for what, cell in (("start", p.start), ("goal", p.goal)):
            if not grid.is_free(cell):
                raise MapFormatError(
                    source, f"problem {n}: {what} x={cell[1]} y={cell[0]} is blocked"
                )


def format_scen(problems: Iterable[Problem]) -> str:
    """The ``.scen`` text of problems (x = col, y = row)."""
    out = ["version 1"]
    for p in problems:
        out.append(
            "\t".join(
                [
                    str(p.bucket),
                    p.map_name,
                    str(p.width),
                    str(p.height),
                    str(p.start[1]),
                    str(p.start[0]),
                    str(p.goal[1]),
                    str(p.goal[0]),
                    f"{p.optimal:.8f}",
                ]
            )
        )
    return "\n".join(out) + "\n"


def load_scen(path: str | Path) -> list[Problem]:
    """Read a MovingAI ``.scen`` file."""
    p = Path(path)
    return parse_scen(_read_text(p), p)


def save_scen(problems: Iterable[Problem], path: str | Path) -> None:
    """Write problems as a MovingAI ``.scen`` file."""
    Path(path).write_text(format_scen(problems), encoding="utf-8")
