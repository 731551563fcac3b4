"""Exporters of our dataset format. `thesis`: back to reachN.txt / manipN.txt (§1), exactly."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from .dataset import PHASE_MANIP, Dataset, Demo
from .iteration import iteration, to_unity
from .thesis_format import write_thesis_file


def thesis_rows(demo: Demo, unity_frames: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    """(reach rows with the leading zero row, manip rows) as the thesis wrote them (21 values)."""
    frames = {k: np.asarray(v, dtype=float) for k, v in (unity_frames or {}).items()}
    rows = np.concatenate([to_unity(iteration(demo, "thesis", frames)), demo.flag[:, None].astype(float)], axis=1)
    manip = demo.phase == PHASE_MANIP
    return np.concatenate([np.zeros((1, 21)), rows[~manip]]), rows[manip]


def export_thesis(dataset: str | Path, out: str | Path) -> dict[str, Any]:
    """Write every demo of `dataset` as a thesis reach/manip pair into the folder `out`."""
    ds = Dataset(dataset)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    frames = ds.manifest.provenance.get("unity_frames", {})
    written = []
    for entry in ds.manifest.demos:
        demo = ds.load(entry["name"])
        number = demo.info.get("source_number", len(written) + 1)
        reach, manip = thesis_rows(demo, frames)
        write_thesis_file(out / f"reach{number}.txt", reach)
        write_thesis_file(out / f"manip{number}.txt", manip)
        written.append(number)
    return dict(dataset=str(dataset), out=str(out), format="thesis", demos=len(written))
