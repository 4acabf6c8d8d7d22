"""examples/compare_controllers.py runs as a user would run it (a subprocess), in seconds."""

from __future__ import annotations

import csv
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "compare_controllers.py"


def test_compare_controllers_example_runs_and_writes_its_report(tmp_path):
    env = dict(os.environ, PYTHONPATH=str(ROOT / "src") + os.pathsep + os.environ.get("PYTHONPATH", ""),
               MPLBACKEND="Agg")
    out = tmp_path / "cmp"
    p = subprocess.run([sys.executable, str(EXAMPLE), "--scenario", "S0", "--t-final", "1.5", "--out", str(out)],
                       capture_output=True, text=True, timeout=600, env=env, cwd=tmp_path)
    assert p.returncode == 0, p.stderr[-2000:]
    assert "| final attitude error | deg |" in p.stdout and "final attitude error: S0 hybrid" in p.stdout
    assert "Traceback" not in p.stderr
    rows = list(csv.reader((out / "metrics.csv").open()))
    assert rows[0] == ["metric", "unit", "S0 hybrid", "S0 baseline", "delta S0 baseline"]
    final = next(r for r in rows if r[0] == "final_error_deg")
    assert float(final[4]) == float(final[3]) - float(final[2])
    page = (out / "report.html").read_text(encoding="utf-8")
    assert page.count("data:image/png;base64,") == 4 and "<script" not in page
