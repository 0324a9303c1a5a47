"""Algorithms chosen by name (Nav2's ``planner_plugins`` / ``controller_plugins``).

One small generic registry serves the global planners and the local planners: entries
register themselves when their module is imported, and the registry imports its
package's modules on first use so that naming an algorithm is enough.
"""

from __future__ import annotations

import importlib
from collections.abc import Mapping, Sequence
from typing import Any, Generic, Protocol, TypeVar

from pydantic import ValidationError

from stack.errors import ConfigError, UnknownName
from stack.nav.interfaces import Params


class Entry(Protocol):
    @property
    def name(self) -> str: ...

    @property
    def params(self) -> type[Params]: ...


E = TypeVar("E", bound=Entry)


class Registry(Generic[E]):
    """Entries of one ``kind`` by name, loaded from ``package.<module>`` on first use."""

    def __init__(self, kind: str, package: str, modules: Sequence[str]) -> None:
        self.kind = kind
        self._package = package
        self._modules = tuple(modules)
        self._entries: dict[str, E] = {}
        self._loaded = False

    def register(self, entry: E) -> E:
        """Add an entry; a name is registered once."""
        if entry.name in self._entries and self._entries[entry.name] is not entry:
            raise ConfigError(f"{self.kind} {entry.name!r} registered twice")
        self._entries[entry.name] = entry
        return entry

    def _load(self) -> None:
        if not self._loaded:
            self._loaded = True
            for mod in self._modules:
                importlib.import_module(f"{self._package}.{mod}")

    def all(self) -> dict[str, E]:
        """Every entry by name."""
        self._load()
        return dict(self._entries)

    def get(self, name: str) -> E:
        """The entry called name, or UnknownName listing the known ones."""
        self._load()
        try:
            return self._entries[name]
        except KeyError:
            raise UnknownName(self.kind, name, list(self._entries)) from None

    def make_params(self, name: str, overrides: Mapping[str, Any] | None = None) -> Params:
        """Validated parameters of entry name; unknown keys and bad values are ConfigError."""
        model = self.get(name).params
        try:
            return model.model_validate(dict(overrides or {}))
        except ValidationError as err:
            problems = "; ".join(
                f"{'.'.join(str(p) for p in e['loc']) or '(root)'}: {e['msg']}"
                for e in err.errors()
            )
            raise ConfigError(
                f"{self.kind} {name!r} parameters: {problems} "
                f"(known: {', '.join(model.model_fields)})"
            ) from None
