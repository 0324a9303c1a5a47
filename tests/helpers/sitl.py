"""ArduPilot Rover SITL as a test peer (:mod:`tools.bench._sitl` runs it).

The binary is the one ``ARDUPILOT_SITL`` names (``make test`` sets the variable when it
finds one at a documented place; see docs/mavlink.md#building-sitl). Without a binary,
or without its defaults files, :func:`require_sitl` skips the test with one line saying
how to get SITL. Instances 10 to 19 are the tests' own (the benches use 20 and up), so a
bench running beside the suite does not collide with it.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from pathlib import Path

import pytest

from tools.bench import _sitl
from tools.bench._sitl import Model, Sitl, SitlError

INSTANCES = range(10, 20)


def require_sitl(model: Model = "rover-skid") -> tuple[Path, list[Path]]:
    """The binary and the defaults files of ``model``, or skip the test (one line)."""
    try:
        binary = _sitl.sitl_binary()
        return binary, _sitl.defaults_files(binary, model)
    except SitlError as e:
        pytest.skip(f"ArduPilot SITL not available: {e}")


@contextlib.contextmanager
def start_sitl(
    model: Model = "rover-skid",
    speedup: float = 5,
    *,
    ready_timeout_s: float = 60.0,
    wait: bool = True,
    extra: tuple[str, ...] = (),
) -> Iterator[Sitl]:
    """Run a SITL vehicle for the ``with`` block (skips the test where there is none;
    fails it when the vehicle does not become ready)."""
    binary, _files = require_sitl(model)
    try:
        with _sitl.start_sitl(model, speedup, binary=binary, instances=INSTANCES,
                              ready_timeout_s=ready_timeout_s, wait=wait,
                              extra=extra) as vehicle:
            yield vehicle
    except SitlError as e:
        pytest.fail(str(e))
