"""The algorithm modules are pure: importing them pulls in no transport, recording,
vehicle or plotting library (docs/architecture.md: algorithms do no I/O). The
import-linter contracts (``.importlinter``) check the static imports; this checks what
importing them really loads, dynamic imports included."""

from __future__ import annotations

import json
import pkgutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FORBIDDEN = ("zenoh", "mcap", "pymavlink", "matplotlib", "foxglove")


def _pure_modules() -> list[str]:
    mods = ["robot_sim.world", "robot_sim.lidar", "robot_sim.rover", "robot_sim.sim",
            "robot_sim.sections", "robot_sim.run", "stack.vehicle.convert",
            "stack.vehicle.proximity"]
    nav = ROOT / "stack" / "nav"
    for info in pkgutil.walk_packages([str(nav)], prefix="stack.nav."):
        mods.append(info.name)
    return [m for m in mods if (ROOT / (m.replace(".", "/") + ".py")).exists()
            or (ROOT / m.replace(".", "/") / "__init__.py").exists()]


def test_pure_modules_import_no_io_libraries() -> None:
    mods = _pure_modules()
    assert "stack.nav.grid" in mods and len(mods) >= 3
    code = (
        "import importlib, json, sys\n"
        f"for m in {mods!r}: importlib.import_module(m)\n"
        "import stack.nav.planners as p; p.planners()\n"
        f"print(json.dumps(sorted(k for k in sys.modules if k.split('.')[0] in {FORBIDDEN!r})))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120
    )
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout.strip().splitlines()[-1]) == []
