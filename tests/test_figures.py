"""Plot functions of flexsat.report.figures and the table formatting, on synthetic SimResults (fast).

The plots are checked for what a reviewer checks: the returned (fig, axes), units in
every axis label, a legend naming each case, the time-optimal bound and the 0.1 deg
band where they belong, and that the library neither shows nor saves anything.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from flexsat.config import load_builtin
from flexsat.metrics import compute_metrics, time_optimal_bound
from flexsat.report import figures as F
from flexsat.report import tables as T
from flexsat.sim import SimResult


def fake_result(name: str = "S2", *, T_end: float = 20.0, dt: float = 0.05, scale: float = 1.0) -> SimResult:
    """A smooth synthetic run of scenario ``name`` (decaying attitude, bounded torques, MPC records)."""
    scn = load_builtin(name)
    t = np.arange(0.0, T_end + 1e-9, dt)
    n = t.size
    dec = np.exp(-t / 4.0)[:, None]
    sigma = scale * np.array([0.148594, -0.056586, 0.130156])[None, :] * dec
    from flexsat.attitude import mrp_principal_angle, mrp_to_euler321

    eul = np.rad2deg(np.array([mrp_to_euler321(s) for s in sigma]))
    err = np.rad2deg(np.array([mrp_principal_angle(s) for s in sigma]))
    w = -sigma / 4.0
    eta = 0.05 * np.sin(t)[:, None] * dec * np.array([1.0, 0.5, 0.2])
    u = np.clip(-40.0 * sigma, -5, 5)
    eff = np.asarray(scn.faults.effectiveness)
    z3 = np.zeros((n, 3))
    m = max(n // 2, 1)
    mpc = dict(
        t=t[::2][:m], status=np.full(m, "optimal"), iterations=np.arange(m) % 5, active_set_size=np.arange(m) % 3,
        branch=np.arange(m) % 3, solve_time=np.full(m, 1e-4), V=np.linspace(1.0, 1e-3, m),
        lyapunov_active=(np.arange(m) % 4 == 0),
    )
    return SimResult(
        scenario=scn, t=t, sigma_BN=sigma, omega_BN_B=w, eta=eta, eta_dot=np.gradient(eta, dt, axis=0),
        h_w=-np.cumsum(u, axis=0) * dt, Omega=-np.cumsum(u, axis=0) * dt / 10.0, i_a=np.zeros((n, 0)),
        voltage=np.zeros((n, 0)), tau_cmd=-u, tau_w=-(u * eff), u_c=u, u_c_raw=u, u_delivered=u * eff,
        u_p=1e-3 * eta, v=z3, v_eff=z3, xi_hat=z3, d=0.1 * np.ones((n, 3)), H_N=z3, ledger_N=z3,
        H_norm=np.zeros(n), E_kin=np.zeros(n), E_pot=np.zeros(n), E_mag=np.zeros(n), P_elec=np.zeros(n),
        euler_deg=eul, att_error_deg=err, mpc=mpc,
    )


@pytest.fixture(scope="module")
def res():
    return fake_result("S2")


@pytest.fixture(scope="module")
def res1():
    return fake_result("S1", scale=0.8)


ALL = [
    (F.plot_euler_angles, (3, 2)), (F.plot_torques, (3, 1)), (F.plot_modal_displacements, (3, 1)),
    (F.plot_momentum, (3, 1)), (F.plot_piezo_inputs, (3, 1)), (F.plot_mrps, (3, 1)), (F.plot_wheel_speeds, (3, 1)),
    (F.plot_momentum_ledger, (3, 1)), (F.plot_momentum_decay, (1, 1)), (F.plot_qp_stats, (4, 1)),
    (F.plot_delivered_vs_commanded, (3, 1)), (F.plot_lyapunov, (1, 1)), (F.plot_attitude_error, (1, 1)),
    (F.plot_disturbance_authority, (3, 1)),
]


@pytest.mark.parametrize("fn,shape", ALL, ids=[f.__name__ for f, _ in ALL])
def test_plot_returns_fig_axes_with_units_grid_and_legend(fn, shape, res):
    from matplotlib.figure import Figure

    fig, axes = fn(res, label="case A")
    assert isinstance(fig, Figure)
    assert axes.shape == shape
    for a in axes[:, 0]:
        ylab = a.get_ylabel()
        assert "(" in ylab and ylab.endswith(")"), ylab  # unit in brackets
    for a in axes[-1, :]:
        assert a.get_xlabel() == "time t (s)"
    for a in axes.flat:
        assert any(g.get_visible() for g in a.get_xgridlines())
    assert len(fig.legends) == 1
    texts = [t.get_text() for t in fig.legends[0].get_texts()]
    assert any("case A" in s for s in texts), texts
    png = F.figure_to_png(fig, dpi=40)
    assert png[:8] == b"\x89PNG\r\n\x1a\n"


def test_unknown_style_keyword_is_an_error(res):
    with pytest.raises(TypeError, match="colour"):
        F.plot_mrps(res, colour="red")
    with pytest.raises(ValueError, match="which"):
        F.plot_torques(res, which="all")


def test_compare_overlays_cases_on_the_same_axes_with_one_legend(res, res1):
    fig, axes = F.compare(F.plot_mrps, [("no fault", res1), (F.BASELINE_LABEL, res)], title="t")
    assert all(len(a.get_lines()) == 2 for a in axes.flat)
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    assert labels == ["no fault", "ref[17]-style baseline (reconstructed)"]
    colors = {a.get_lines()[i].get_color() for a in axes.flat for i in range(2)}
    assert len(colors) == 2
    with pytest.raises(ValueError):
        F.plot_mrps(res, ax=axes[:2])  # wrong number of axes


def test_euler_plot_marks_time_optimal_bound_and_band(res):
    fig, axes = F.plot_euler_angles(res, label="x")
    b = time_optimal_bound(res.scenario)
    for i, ax_name in enumerate(("phi", "theta", "psi")):
        xs = [ln.get_xdata()[0] for ln in axes[i, 0].get_lines() if ln.get_linestyle() == ":"]
        assert xs == [pytest.approx(b[f"t_min_{ax_name}"], abs=0)]
        lo, hi = axes[i, 1].get_ylim()
        assert (lo, hi) == (-1.0, 1.0)
        spans = [p for p in axes[i, 1].patches]
        assert spans, "0.1 deg band missing"
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    assert "±0.1° band" in labels and "per-axis reference time, scenario S2" in labels
    # two runs of one scenario share one bound line; two scenarios get one each
    _, ax2 = F.compare(F.plot_euler_angles, [("a", res), ("b", res)])
    assert sum(ln.get_gid() == "t_min" for ln in ax2[0, 0].get_lines()) == 1
    _, ax3 = F.compare(F.plot_euler_angles, [("a", res), ("b", fake_result("S1"))])
    assert sum(ln.get_gid() == "t_min" for ln in ax3[0, 0].get_lines()) == 2


def test_torque_plot_draws_limits_and_faulted_authority(res):
    fig, axes = F.plot_torques(res, label="S2")
    for i, a in enumerate(axes[:, 0]):
        ys = sorted({round(float(ln.get_ydata()[0]), 12) for ln in a.get_lines() if len(set(ln.get_ydata())) == 1})
        auth = 5.0 * float(res.scenario.faults.effectiveness[i])
        assert -5.0 in ys and 5.0 in ys and auth in ys and -auth in ys


def test_library_never_shows_saves_or_uses_pyplot(res, res1, monkeypatch):
    import matplotlib.pyplot as plt
    from matplotlib.figure import Figure

    def boom(*a, **k):
        raise AssertionError("the library must not show or save")

    monkeypatch.setattr(plt, "show", boom)
    monkeypatch.setattr(Figure, "savefig", boom)
    before = plt.get_fignums()
    for fn, _ in ALL:
        F.compare(fn, [("a", res1), ("b", res)])
    assert plt.get_fignums() == before


def test_figure_to_png_is_deterministic(res):
    fig, _ = F.plot_lyapunov(res)
    assert F.figure_to_png(fig, dpi=50) == F.figure_to_png(fig, dpi=50)


def test_rc_context_does_not_leak():
    import matplotlib

    before = matplotlib.rcParams["legend.fontsize"]
    F.plot_mrps(fake_result("S0"))
    assert matplotlib.rcParams["legend.fontsize"] == before


# ------------------------------------------------------------------------------------ tables
def test_table_markdown_and_csv_formats(res):
    m = compute_metrics(res)
    r = T.flexsat_row("Fault", "flexsat: S2", "S2", m, t_final=20.0)
    inf_row = T.TableRow("Lost", "flexsat", "flexsat: S3a", "S3a",
                         dict(r.values, settle_phi=math.inf, eta3_settle=math.inf), False, 100.0, "lost")
    tab = T.ReproTable("table2", "Table 2", "caption", (r, T.paper_table_row("table2", "Fault"),
                                                       T.bound_row("Fault", "S2", time_optimal_bound(res.scenario)),
                                                       inf_row))
    md = T.to_markdown(tab)
    assert "not settled (> 100 s)" in md
    assert md.count("\n| ") >= 6
    lines = T.to_csv(tab).strip().splitlines()
    head = lines[0].split(",")
    assert head[:7] == ["table", "case", "source", "label", "run", "reproducible", "t_final"]
    assert len(lines) == 5
    lost = dict(zip(head, lines[4].split(",")))
    assert lost["settle_phi"] == "inf" and lost["eta3_settle"] == "inf" and lost["reproducible"] == "0"
    bound = dict(zip(head, lines[3].split(",")))
    assert bound["max_torque"] == "" and float(bound["settle_phi"]) == time_optimal_bound(res.scenario)["t_min_phi"]
    with pytest.raises(ValueError):
        T.TableRow("x", "simulation", "l", "r", {})
