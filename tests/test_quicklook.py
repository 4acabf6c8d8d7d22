"""Quick look at one run: ``SimResult.plot()``, ``_repr_html_``, ``flexsat simulate --plots`` and ``flexsat plot``."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from flexsat.cli import main
from flexsat.metrics import compute_metrics
from flexsat.report import quicklook as Q

try:
    from test_figures import fake_result
except ImportError:  # tests/ imported as a package
    from tests.test_figures import fake_result


@pytest.fixture(scope="module")
def res():
    r = fake_result("S2")
    scn = r.scenario
    return replace(r, scenario=replace(scn, sim=replace(scn.sim, t_final=float(r.t[-1]), dt_log=0.05)))


def test_plot_overview_is_a_labelled_2x2_figure(res):
    fig, axes = res.plot()
    assert axes.shape == (2, 2) and fig is axes[0, 0].figure
    ylabels = [a.get_ylabel() for a in axes.flat]
    assert all("(" in y and ")" in y for y in ylabels), ylabels  # every axis carries its unit
    assert [a.get_xlabel() for a in axes[-1, :]] == ["time t (s)"] * 2
    assert axes[0, 0].get_yscale() == "log"
    assert fig.legends and "0.1° band" in [t.get_text() for t in fig.legends[0].get_texts()]
    # one colour per axis for a single run, the run's colour when labelled (overlay)
    assert len({ln.get_color() for ln in axes[0, 1].get_lines()}) == 3
    fig2, ax2 = res.plot(label="run A", color="tab:red")
    assert {ln.get_color() for ln in ax2[0, 1].get_lines()} == {"tab:red"}


def test_plot_by_name_and_unknown_names(res):
    fig, axes = res.plot("torques")
    assert axes.shape == (3, 1) and "(N m)" in axes[0, 0].get_ylabel()
    with pytest.raises(ValueError, match="unknown figure 'nope'"):
        res.plot("nope")
    with pytest.raises(TypeError, match="unknown style keyword"):
        res.plot(colour="red")


def test_standard_figures_skip_what_does_not_apply(res):
    names = [n for n, _, _ in Q.standard_figures(res)]
    assert names[:3] == ["overview", "euler_angles", "attitude_error"] and "qp_stats" in names
    bare = replace(res, mpc={}, u_p=np.zeros_like(res.u_p), eta=res.eta[:, :0], eta_dot=res.eta_dot[:, :0])
    bare_names = [n for n, _, _ in Q.standard_figures(bare)]
    assert not {"qp_stats", "lyapunov", "piezo_inputs", "modal_displacements"} & set(bare_names)
    assert "overview" in bare_names


def test_repr_html_is_a_short_summary_table(res):
    text = res._repr_html_()
    assert text.startswith("<table") and "<img" not in text and "<script" not in text
    m = compute_metrics(res)
    assert "ok" in text and "S2" in text and f"{float(res.att_error_deg[-1]):.4g} deg" in text
    settle = "not settled" if math.isinf(m.settle_time) else f"{m.settle_time:.4g} s"
    assert f"<td style='text-align:left'>{settle}</td>" in text
    failed = replace(res, status="diverged", message="the plant state diverged at t = 3 s")
    assert "diverged: the plant state diverged" in failed._repr_html_() and "n/a" in failed._repr_html_()


def test_simulate_plots_and_plot_command(tmp_path, capsys):
    d = tmp_path / "run"
    assert main(["simulate", "S0", "--t-final", "1", "--out", str(d), "--plots"]) == 0
    out = capsys.readouterr().out
    pngs = sorted(p.name for p in (d / "figures").glob("*.png"))
    assert {"overview.png", "euler_angles.png", "torques.png", "qp_stats.png"} <= set(pngs)
    page = (d / "report.html").read_text(encoding="utf-8")
    assert page.count("data:image/png;base64,") == len(pngs) and "<script" not in page
    assert f"wrote {len(pngs)} figures" in out
    for p in (d / "figures").iterdir():
        p.unlink()
    (d / "report.html").unlink()
    assert main(["plot", str(d), "--dpi", "40"]) == 0
    assert sorted(p.name for p in (d / "figures").glob("*.png")) == pngs and (d / "report.html").is_file()


def test_plot_command_bad_folder_is_one_line(tmp_path, capsys):
    assert main(["plot", str(tmp_path / "nope")]) == 2
    assert main(["plot", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and "no such result folder" in err[0] and "not a result folder" in err[1]
