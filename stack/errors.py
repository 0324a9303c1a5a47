"""One error hierarchy for the whole stack (docs/architecture.md, after Nav2's planner_exceptions).

Every failure a user can cause or a planner can meet is a typed exception with a
message that says what, where and what to do. Command-line tools turn these into
one line and exit code 2; library code never prints or exits.
"""

from __future__ import annotations


class AntfieldError(Exception):
    """Root of every error antfield raises on purpose."""


class ConfigError(AntfieldError):
    """A file, parameter or argument is invalid."""


class MapFormatError(ConfigError):
    """A map or scenario file is unreadable or malformed; names file and line."""

    def __init__(self, path: object, message: str, line: int | None = None) -> None:
        self.path = str(path)
        self.line = line
        where = f"{self.path}:{line}" if line is not None else self.path
        super().__init__(f"{where}: {message}")


class UnknownName(ConfigError):
    """A planner, controller, node or topic name is not in its registry."""

    def __init__(self, kind: str, name: str, known: list[str] | tuple[str, ...]) -> None:
        self.kind = kind
        self.name = name
        self.known = tuple(known)
        super().__init__(f"unknown {kind} {name!r}; known: {', '.join(sorted(self.known))}")


class TransportError(AntfieldError):
    """The bus could not open, publish or subscribe."""


class PlanningError(AntfieldError):
    """A global planner could not produce a path."""


class OutOfBounds(PlanningError):
    """A start or goal cell lies outside the map."""


class StartOccupied(PlanningError):
    """The start cell is an obstacle."""


class GoalOccupied(PlanningError):
    """The goal cell is an obstacle."""


class NoPathFound(PlanningError):
    """No collision-free path joins start and goal under the corner rule in use."""


class PlannerTimedOut(PlanningError):
    """The planner was cancelled or ran past its time budget."""


class ColonyTooLarge(PlanningError):
    """An ant colony's memory for this map would exceed its ``max_memory_mb`` parameter
    (refused before anything is allocated)."""


class ControlError(AntfieldError):
    """A local planner run ended without reaching the goal."""


class NoValidCommand(ControlError):
    """The controller could not compute any admissible command."""


class RecordingError(AntfieldError):
    """An MCAP file could not be written, read or recovered."""


class VehicleError(AntfieldError):
    """The MAVLink vehicle refused, timed out or lost the link."""
