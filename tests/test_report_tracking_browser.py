"""The one-run report of a tracking run on estimates with a fault at 20 s on a pyramid of four wheels (issue 26).

``flexsat simulate --plots`` of a 30 deg planned slew flown on the MEKF and modal-filter estimates, four wheels in a
pyramid, wheel 2 at 50 % from t = 20 s: the quick-look set holds the tracking, navigation and fault figures, every
summary line follows the run (its reference, fault onset, wheel layout, navigation mode), every numeric column of
the Parquet files it writes has a unit; in headless Chromium every figure renders and the page shows the figures
it must contain, and its screenshot is a rendered page. The browser part skips cleanly without Chromium.
"""

from __future__ import annotations

import json
import math
import re
import subprocess

import numpy as np
import pytest

try:
    from test_report_browser import CHROMIUM, render
    from test_results_api import _assert_every_numeric_column_has_a_unit
except ImportError:  # tests/ imported as a package
    from tests.test_report_browser import CHROMIUM, render
    from tests.test_results_api import _assert_every_numeric_column_has_a_unit

TRACKING = """
base = "S0"
name = "track_nav_pyramid"
description = "A 30 deg slew on estimates, pyramid of four wheels, wheel 2 at 50 % from t = 20 s"

[wheels]
layout = "pyramid"
actuator = "ideal"
I_w = [10.0, 10.0, 10.0, 10.0]

[faults]
effectiveness = [1.0, 0.5, 1.0, 1.0]
onset = 20.0

[initial]
attitude = [0.0, 0.0, 0.0]
omega_BN_B = [0.0, 0.0, 0.0]

[reference]
kind = "slew"
target = [30.0, 0.0, 0.0]

[sensors]
kind = "modelled"

[navigation]
mode = "estimated"

[sim]
t_final = 40.0
dt = 0.01
"""

#: The figures the report of this run must hold: tracking, navigation, faults, and the standard ones.
MUST = ("overview", "euler_angles", "reference_vs_actual", "pointing_error", "modal_energy", "estimation_errors",
        "pointing_spectrum", "torques", "delivered_vs_commanded")


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    from flexsat.cli import main

    d = tmp_path_factory.mktemp("track")
    (d / "track.toml").write_text(TRACKING, encoding="utf-8")
    assert main(["simulate", str(d / "track.toml"), "--out", str(d / "out"), "--plots"]) == 0
    return d / "out"


@pytest.mark.slow
def test_simulate_plots_draws_what_the_tracking_run_on_estimates_contains(run_dir):
    names = {p.stem for p in (run_dir / "figures").glob("*.png")}
    assert set(MUST) <= names
    assert not names & {"wheel_momentum", "imbalance_jitter", "dumping"}  # nothing the run does not have
    m = json.loads((run_dir / "metrics.json").read_text())
    assert 0.0 < m["t_min_phi"] < m["settle_abs_phi"] < 40.0  # the reference time of the 30 deg slew, not 0
    for k in ("ape_p95_arcsec", "rpe_p95_arcsec", "knowledge_p95_arcsec", "track_settle_time", "rise_time"):
        assert math.isfinite(m[k]), k
    units = json.loads((run_dir / "metric_units.json").read_text())
    assert units["ape_p95_arcsec"] == "arcsec" and units["track_settle_time"] == "s"
    for f in ("trajectory", "mpc", "navigation"):
        _assert_every_numeric_column_has_a_unit(run_dir / f"{f}.parquet")
    page = (run_dir / "report.html").read_text(encoding="utf-8")
    assert "faults</th><td class=l>from t_f = 20 s: effectiveness [1, 0.5, 1, 1]" in page
    assert "4 wheels, pyramid layout, ideal" in page and "on estimates" in page
    assert "slew (target 30° from the identity)" in page
    ratio = re.search(r"settling ÷ per-axis reference time</th><td class=l>([0-9.]+)<", page)
    assert ratio and 1.0 < float(ratio[1]) < 5.0  # settled, against a reference time of the slew itself
    assert "APE / RPE / knowledge, p95" in page


_FIGS = ("<script>window.addEventListener('load',function(){var f=document.querySelectorAll('figure'),ids=[];"
         "for(var i=0;i<f.length;i++){var im=f[i].querySelector('img');if(im&&im.complete&&im.naturalWidth>400)"
         "ids.push(f[i].id);}var d=document.createElement('div');d.id='figs-check';d.textContent='FIGS '+ids.join(',');"
         "document.body.appendChild(d);});</script>")


@pytest.mark.slow
@pytest.mark.browser
@pytest.mark.skipif(CHROMIUM is None, reason="chromium not installed")
def test_tracking_report_in_the_browser_shows_every_figure_it_must(run_dir, tmp_path):
    text = (run_dir / "report.html").read_text(encoding="utf-8")
    assert "<script" not in text
    ok, n, n_err, err, console = render(text.replace("</body>", _FIGS + "</body>", 1), tmp_path)
    assert n == len(list((run_dir / "figures").glob("*.png"))) and ok == n, f"only {ok}/{n} images rendered"
    assert n_err == 0, err
    dom = subprocess.run([CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
                          f"--user-data-dir={tmp_path / 'p2'}", "--virtual-time-budget=15000", "--dump-dom",
                          (tmp_path / "page.html").as_uri()], capture_output=True, text=True, timeout=120).stdout
    shown = re.search(r'<div id="figs-check">FIGS ([^<]*)</div>', dom)
    assert shown, dom[-500:]
    assert set(MUST) <= set(shown[1].split(",")), shown[1]  # each rendered at its full width
    # the screenshot of the page: rendered (not blank), the report's figures drawn in colour
    shot = tmp_path / "shot.png"
    p = subprocess.run([CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run", "--hide-scrollbars",
                        f"--user-data-dir={tmp_path / 'p3'}", "--window-size=1200,6000", f"--screenshot={shot}",
                        (run_dir / "report.html").as_uri()], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0 and shot.is_file(), p.stderr[-1500:]
    from matplotlib.image import imread

    img = imread(shot)[..., :3]
    assert img.shape[:2] == (6000, 1200)
    dark = np.mean(img.sum(axis=2) < 1.5)  # text, axes and lines
    blue = np.mean((img[..., 2] > 0.55) & (img[..., 0] < 0.35))  # tab:blue curves of the figures
    assert dark > 0.005 and blue > 0.0005, (dark, blue)
