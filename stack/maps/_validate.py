"""Turn pydantic and YAML errors into one error line naming file and field path or line,
and hold every map to one size limit before it is allocated."""

from __future__ import annotations

import os
from typing import Any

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


MAX_YAML_DEPTH = 64
"""Deepest nesting of collections (sequences, mappings) a YAML file may have; antfield's
own files nest five levels. PyYAML's scanner costs time growing with the square of the
flow nesting (1,000 nested ``[`` took 6.6 s, then its composer, which recurses once per
level, ended in a RecursionError), so a deeper file is refused as it is scanned."""
MAX_YAML_NODES = 1_000_000
"""Nodes a YAML document may hold with its aliases expanded: each ``*alias`` stands for
the whole node it names, so a few kilobytes of nested aliases (a "billion laughs") would
make every reader of the data walk billions of nodes."""


def _too_deep(mark: yaml.Mark | None) -> yaml.YAMLError:
    return yaml.composer.ComposerError(
        None, None, f"collections nested deeper than {MAX_YAML_DEPTH} levels", mark)


def _children(node: yaml.Node) -> list[yaml.Node]:
    if isinstance(node, yaml.SequenceNode):
        return list(node.value)
    if isinstance(node, yaml.MappingNode):
        return [n for pair in node.value for n in pair]
    return []


def _check_expanded_size(root: yaml.Node) -> None:
    """ComposerError when ``root`` expands to more than :data:`MAX_YAML_NODES` nodes, or
    an alias names a node that contains it (a document that is its own member)."""
    size: dict[int, int] = {}
    active: set[int] = set()
    todo: list[tuple[yaml.Node, bool]] = [(root, False)]
    while todo:
        node, finished = todo.pop()
        key = id(node)
        if finished:
            active.discard(key)
            size[key] = 1 + sum(size[id(c)] for c in _children(node))
            if size[key] > MAX_YAML_NODES:
                raise yaml.composer.ComposerError(
                    None, None, f"more than {MAX_YAML_NODES:,} nodes once its aliases are "
                    "expanded", node.start_mark)
            continue
        if key in size:
            continue
        if key in active:
            raise yaml.composer.ComposerError(
                None, None, "an alias names a node that contains it", node.start_mark)
        active.add(key)
        todo.append((node, True))
        todo.extend((c, False) for c in _children(node) if id(c) not in size)


class BoundedSafeLoader(yaml.SafeLoader):
    """PyYAML's safe loader with the bounds above: nesting at most
    :data:`MAX_YAML_DEPTH` deep, at most :data:`MAX_YAML_NODES` nodes with aliases
    expanded, no alias inside the node it names. Breaking one is a ``YAMLError`` at the
    line where it happens, like any syntax error."""

    _depth = 0

    def fetch_flow_collection_start(self, TokenClass: Any) -> None:
        if self.flow_level >= MAX_YAML_DEPTH:
            raise _too_deep(self.get_mark())
        super().fetch_flow_collection_start(TokenClass)

    def compose_node(self, parent: yaml.Node | None, index: Any) -> yaml.Node | None:
        self._depth += 1
        try:
            if self._depth > MAX_YAML_DEPTH:
                raise _too_deep(self.peek_event().start_mark)  # type: ignore[no-untyped-call]
            node: yaml.Node | None = super().compose_node(parent, index)
            return node
        finally:
            self._depth -= 1

    def construct_object(self, node: yaml.Node, deep: bool = False) -> Any:
        """PyYAML's, with the ``ValueError`` some scalars raise (an integer of more than
        4,300 digits, a date like ``2024-13-45``) as a ``YAMLError`` at the scalar."""
        try:
            return super().construct_object(node, deep)
        except (ValueError, OverflowError) as err:
            raise yaml.constructor.ConstructorError(
                None, None, f"cannot read the value: {str(err)[:120]}", node.start_mark
            ) from None

    def get_single_node(self) -> yaml.Node | None:
        node: yaml.Node | None = super().get_single_node()
        if node is not None:
            _check_expanded_size(node)
        return node


def safe_load(text: str) -> Any:
    """``yaml.safe_load`` within :class:`BoundedSafeLoader`'s bounds: time and memory
    bounded by the text's size, a ``YAMLError`` otherwise. Every YAML file antfield
    reads goes through it."""
    return yaml.load(text, Loader=BoundedSafeLoader)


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
