"""Which namespace a command works in: the one rule every ``antfield`` command follows.

A namespace is the first chunk of every key, ``antfield/<namespace>/<topic>``; graphs in
different namespaces can share one bus without hearing each other. A command that joins
a graph works in one namespace:

1. ``--namespace NS`` (``-n NS``) names it;
2. else the namespace of the graph running on this machine, when the launchers running
   here (their hub files, :mod:`stack.transport.hubs`) are all in one namespace;
3. else ``default``, where a node started by hand (``antfield node``) is.

When the launchers running here are in several namespaces, a command that is told none
stops with an error naming them. Only ``--all-namespaces`` (``-A``, where a command
can span namespaces: ``record``, ``view``, ``graph``, ``topic list``, ``replay``) takes
every namespace. ``antfield replay`` finds its namespace in the recording instead of on
the bus (the only one among the keys it selects); ``antfield launch FILE --namespace NS`` (or
``namespace:=NS``) moves a whole graph into NS without editing the file.
"""

from __future__ import annotations

import argparse
from collections.abc import Iterable

from stack.errors import ConfigError, TransportError
from stack.messages.topics import DEFAULT_NAMESPACE, check_namespace
from stack.transport.hubs import running_hubs

ALL_NAMESPACES_FLAG = "--all-namespaces"


def add_namespace_arguments(
    parser: argparse.ArgumentParser, *, spans: bool, namespace: bool = True
) -> None:
    """``--namespace NS`` (unless the parser has it already: ``namespace=False``) and, for a
    command that can span namespaces (``spans``), ``--all-namespaces``."""
    if namespace:
        parser.add_argument("--namespace", "-n", metavar="NS",
                            help="work in this namespace (default: the running graph's, "
                            f"else {DEFAULT_NAMESPACE})")
    if spans:
        parser.add_argument(ALL_NAMESPACES_FLAG, "-A", action="store_true",
                            help="every namespace (without it: one, see --namespace)")


def check(namespace: str, where: str = "--namespace") -> str:
    """``namespace`` if it is one key chunk; ConfigError naming ``where`` otherwise."""
    try:
        return check_namespace(namespace)
    except TransportError as err:
        raise ConfigError(f"{where} {namespace!r}: {err}; e.g. --namespace robot1") from None


def resolve_namespace(
    given: str | None,
    all_namespaces: bool = False,
    found: Iterable[str] | None = None,
    found_in: str = "running here",
) -> str | None:
    """The namespace a command works in by the module's rule (None: every namespace).

    ``found`` are the namespaces the command can see by itself (default: those of the
    launchers running on this machine); ``found_in`` says where, for the error."""
    if given is not None and all_namespaces:
        raise ConfigError(f"--namespace {given} and {ALL_NAMESPACES_FLAG} contradict each "
                          "other; give one of them")
    if all_namespaces:
        return None
    if given is not None:
        return check(given)
    seen = sorted(set(found) if found is not None else {h.namespace for h in running_hubs()})
    if len(seen) == 1:
        return seen[0]
    if len(seen) > 1:
        raise ConfigError(f"graphs of {len(seen)} namespaces are {found_in} "
                          f"({', '.join(seen)}); choose one with --namespace NS, or "
                          f"{ALL_NAMESPACES_FLAG}")
    return DEFAULT_NAMESPACE


def one_namespace(given: str | None) -> str:
    """The namespace of a command that works in exactly one (``clock``, ``topic echo``)."""
    namespace = resolve_namespace(given)
    assert namespace is not None  # only --all-namespaces gives None
    return namespace
