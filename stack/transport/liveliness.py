"""Node liveliness: a node's token at ``antfield/<ns>/@node/<name>`` appears when it
starts and vanishes when it closes or its process dies; watchers get :class:`NodeEvent`."""

from __future__ import annotations

from dataclasses import dataclass

from stack.messages.topics import KEY_ROOT, NODE_CHUNK, NODE_WATCH_KEY


@dataclass(frozen=True, slots=True)
class NodeEvent:
    """A node's liveliness token appeared (``alive``) or vanished."""

    namespace: str
    name: str
    alive: bool
    key: str


def parse_node_key(key: str) -> tuple[str, str] | None:
    """``antfield/<ns>/@node/<name>`` -> ``(ns, name)``, else None."""
    parts = key.split("/")
    if len(parts) == 4 and parts[0] == KEY_ROOT and parts[2] == NODE_CHUNK:
        return parts[1], parts[3]
    return None


def node_event(key: str, alive: bool) -> NodeEvent | None:
    """The event of a token key, or None if the key is not a node's."""
    parsed = parse_node_key(key)
    return None if parsed is None else NodeEvent(parsed[0], parsed[1], alive, key)


def node_watch_expr(namespace: str | None) -> str:
    """The tokens of every node (``namespace`` None) or of one namespace's nodes."""
    return NODE_WATCH_KEY if namespace is None else f"{KEY_ROOT}/{namespace}/{NODE_CHUNK}/*"
