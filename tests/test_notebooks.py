"""The study notebooks run headless on the small result files in notebooks/data and are committed
without outputs."""

from __future__ import annotations

import json

import nbformat
import pytest
from nbclient import NotebookClient

from .paths import REPO

STUDIES = ["02_success_per_task", "03_demo_vs_reproduction", "04_rotation_tolerance", "05_haptics"]


@pytest.mark.parametrize("name", STUDIES)
def test_study_notebook_runs_headless_and_draws_its_figure(name):
    path = REPO / "notebooks" / f"{name}.ipynb"
    raw = json.loads(path.read_text())
    assert all(
        not c.get("outputs") and c.get("execution_count") is None for c in raw["cells"] if c["cell_type"] == "code"
    )
    nb = nbformat.read(path, as_version=4)
    NotebookClient(
        nb, timeout=300, kernel_name="python3", resources={"metadata": {"path": str(REPO / "notebooks")}}
    ).execute()
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs]
    assert not [o for o in outputs if o.output_type == "error"]
    assert any("image/png" in o.get("data", {}) for o in outputs), "no figure drawn"
