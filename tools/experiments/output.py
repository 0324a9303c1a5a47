"""Writing one experiment's results: STEM.md, STEM.json (every seed) and STEM.png."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any


def public(results: dict[str, Any]) -> dict[str, Any]:
    """The JSON form: keys starting with ``_`` hold in-memory runs and are left out."""
    return {k: v for k, v in results.items() if not k.startswith("_")}


def write_experiment(
    out_dir: Path, stem: str, markdown: str, data: dict[str, Any], runs: Sequence[Any],
    columns: int = 3,
) -> list[Path]:
    """The Markdown table, the JSON and a picture of ``runs`` (simulation runs)."""
    from tools.sim_plot import save_runs_png

    out_dir.mkdir(parents=True, exist_ok=True)
    md, js, png = out_dir / f"{stem}.md", out_dir / f"{stem}.json", out_dir / f"{stem}.png"
    md.write_text(markdown)
    js.write_text(json.dumps(data, indent=1))
    save_runs_png(png, list(runs), columns=columns)
    return [md, js, png]
