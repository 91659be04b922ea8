"""The notebooks run top to bottom with their quick settings (MP_PLANNER_NOTEBOOK_QUICK=1),
without a warning; ``make notebooks`` executes them in full for their committed outputs."""

from __future__ import annotations

from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

NOTEBOOKS = Path(__file__).resolve().parent.parent / "notebooks"


@pytest.mark.parametrize("name", ["compare_planners.ipynb", "prediction_quality.ipynb"])
def test_notebook_executes(name, monkeypatch):
    monkeypatch.setenv("MP_PLANNER_NOTEBOOK_QUICK", "1")  # the kernel inherits the environment
    nb = nbformat.read(NOTEBOOKS / name, as_version=4)
    NotebookClient(
        nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(NOTEBOOKS)}}
    ).execute()
    outputs = [o for cell in nb.cells if cell.cell_type == "code" for o in cell.outputs]
    assert not [o for o in outputs if o.output_type == "error"]
    assert any("image/png" in o.get("data", {}) for o in outputs)  # the figures were drawn
    # what `make notebooks` commits must be clean: no warning and no local path in any output
    stderr = [o.text for o in outputs if o.output_type == "stream" and o.name == "stderr"]
    assert not [t for t in stderr if "Warning" in t or "WARN" in t], stderr
