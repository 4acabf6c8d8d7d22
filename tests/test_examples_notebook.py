"""examples/python_api.ipynb runs top to bottom in a fresh kernel (nbclient + ipykernel, the ``test`` extra) and
shows what it promises; skips cleanly when those packages are missing."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
NOTEBOOK = REPO / "examples" / "python_api.ipynb"

nbclient = pytest.importorskip("nbclient", reason="nbclient not installed (pip install flexsat[test])")
nbformat = pytest.importorskip("nbformat", reason="nbformat not installed (pip install flexsat[test])")
pytest.importorskip("ipykernel", reason="ipykernel not installed (pip install flexsat[test])")


def _outputs(cell) -> str:
    out = []
    for o in cell.get("outputs", []):
        if o.get("output_type") == "stream":
            out.append(o.get("text", ""))
        elif "data" in o:
            out.append(o["data"].get("text/plain", ""))
            if "image/png" in o["data"]:
                out.append("<image/png>")
    return "".join(out)


def test_the_python_api_notebook_runs_and_shows_metrics_with_units(tmp_path, monkeypatch):
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(p for p in (str(REPO / "src"), os.environ.get("PYTHONPATH", ""))
                                                     if p))
    monkeypatch.setenv("MPLBACKEND", "Agg")
    nb = nbformat.read(NOTEBOOK, as_version=4)
    client = nbclient.NotebookClient(nb, timeout=600, kernel_name="python3",
                                     resources={"metadata": {"path": str(tmp_path)}})
    client.execute()  # raises CellExecutionError (with the traceback) if any cell fails
    code = [c for c in nb.cells if c.cell_type == "code"]
    texts = [_outputs(c) for c in code]
    assert texts[0].startswith("Scenario('S2': controller='hybrid'") and len(texts[0]) < 200  # the short repr
    assert "[0.0056 0.0086 0.0128] [0.0056 0.02   0.0128]" in texts[1]
    assert "rejected: spacecraft.modes.zeta: must be >= 0" in texts[1]
    assert "peak_torque" in texts[2] and " N m" in texts[2] and "deg/s" in texts[2]
    assert "<image/png>" in texts[3]
    assert "|" in texts[4] and " s |" in texts[4]  # the compare table's first metric row, with its unit
