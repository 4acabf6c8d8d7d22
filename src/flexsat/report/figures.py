"""Publication-style plots of closed-loop runs (the paper's Figs. 4-22 and flexsat's extras).

Every plot function has the form ``plot_x(result, ax=None, **style) -> (fig, axes)``:

* ``result`` is a :class:`flexsat.sim.SimResult`;
* ``ax`` is ``None`` (a new :class:`matplotlib.figure.Figure` is made, without pyplot) or
  the axes to draw into (an array of the shape the function documents), so that several
  runs can be overlaid (:func:`compare`) or panels composed into one figure;
* ``style`` accepts only ``label``, ``color``, ``linestyle``, ``linewidth`` and ``alpha``;
  any other keyword is an error (``TypeError``).

The library never calls ``pyplot.show()`` and never saves; :func:`figure_to_png`
renders a figure to PNG bytes for the CLI (:mod:`flexsat.cli.reproduce_cmd`),
which is the only writer. All figures share one style (:data:`RC`), label every
axis with its unit, put a grid on every panel and a legend that names each case.
"""

from __future__ import annotations

import functools
import io
from typing import Callable, Sequence

import numpy as np

__all__ = [
    "RC",
    "PALETTE",
    "BASELINE_LABEL",
    "plot_euler_angles",
    "plot_torques",
    "plot_modal_displacements",
    "plot_momentum",
    "plot_piezo_inputs",
    "plot_mrps",
    "plot_wheel_speeds",
    "plot_momentum_ledger",
    "plot_momentum_decay",
    "plot_qp_stats",
    "plot_delivered_vs_commanded",
    "plot_lyapunov",
    "plot_attitude_error",
    "plot_disturbance_authority",
    "compare",
    "figure_legend",
    "figure_to_png",
]

#: Legend text of every baseline curve (docs/model.md §7: never present it as a reproduction of [17]).
BASELINE_LABEL = "ref[17]-style baseline (reconstructed)"

#: Shared rc parameters (applied with ``matplotlib.rc_context`` while a figure is built).
RC = {
    "font.size": 9.0,
    "axes.titlesize": 9.0,
    "axes.labelsize": 9.0,
    "legend.fontsize": 7.5,
    "xtick.labelsize": 8.0,
    "ytick.labelsize": 8.0,
    "axes.grid": True,
    "grid.alpha": 0.35,
    "grid.linewidth": 0.6,
    "lines.linewidth": 1.3,
    "legend.framealpha": 0.85,
    "axes.spines.top": False,
    "axes.spines.right": False,
}

#: (color, linestyle) per overlaid case, chosen to survive greyscale printing.
PALETTE = (("tab:blue", "-"), ("tab:red", "--"), ("tab:green", "-."), ("tab:purple", ":"), ("tab:orange", "-"))

_STYLE_KEYS = frozenset({"label", "color", "linestyle", "linewidth", "alpha"})
_GREY = "0.45"
_TIME = "time t (s)"


# ------------------------------------------------------------------------------------ helpers
def _styled(fn):
    """Run a plot function inside ``matplotlib.rc_context(RC)`` (global rcParams untouched afterwards)."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        import matplotlib

        with matplotlib.rc_context(RC):
            return fn(*args, **kwargs)

    return wrapper


def _style(style: dict, n_default: int = 0) -> dict:
    bad = set(style) - _STYLE_KEYS
    if bad:
        raise TypeError(f"unknown style keyword(s): {', '.join(sorted(bad))} (allowed: {', '.join(sorted(_STYLE_KEYS))})")
    c, ls = PALETTE[n_default % len(PALETTE)]
    out = {"label": None, "color": c, "linestyle": ls, "linewidth": RC["lines.linewidth"], "alpha": 1.0}
    out.update({k: v for k, v in style.items() if v is not None})
    return out


def _line_kw(st: dict, **over) -> dict:
    kw = {k: st[k] for k in ("color", "linestyle", "linewidth", "alpha")}
    kw.update(over)
    return kw


def _axes(ax, nrows: int, ncols: int = 1, *, height: float = 1.6, width: float = 6.8):
    """``(fig, axes[nrows, ncols], new)``: a new constrained-layout Figure or the given axes."""
    import matplotlib
    from matplotlib.figure import Figure

    if ax is None:
        with matplotlib.rc_context(RC):
            fig = Figure(figsize=(width, 0.6 + height * nrows), layout="constrained")
            axes = fig.subplots(nrows, ncols, sharex=True, squeeze=False)
        return fig, axes, True
    arr = np.asarray(ax, dtype=object)
    if arr.size != nrows * ncols:
        raise ValueError(f"ax must hold {nrows * ncols} axes (rows x cols = {nrows} x {ncols}), got {arr.size}")
    arr = arr.reshape(nrows, ncols)
    return arr.flat[0].figure, arr, False


def _label(st: dict, what: str | None = None) -> str | None:
    lab = st["label"]
    if what is None:
        return lab
    return f"{what} — {lab}" if lab else what


def _handles(*axs) -> tuple[list, list]:
    seen: dict[str, object] = {}
    for ax in axs:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            if lab and not lab.startswith("_") and lab not in seen:
                seen[lab] = h
    return list(seen.values()), list(seen.keys())


def figure_legend(fig, *, ncol: int | None = None) -> None:
    """(Re)build one legend for the whole figure, below the panels, from every labelled artist.

    Called by every plot function, so overlaying runs (:func:`compare`) or composing
    panels keeps a single, complete legend that names each case.
    """
    for leg in list(fig.legends):
        leg.remove()
    for ax in fig.axes:
        if ax.get_legend() is not None:
            ax.get_legend().remove()
    handles, labels = _handles(*fig.axes)
    if handles:
        if ncol is None:  # two columns unless a label would not fit half the figure width
            width_chars = fig.get_figwidth() * 72.0 / (0.62 * RC["legend.fontsize"])
            ncol = 2 if max(len(s) for s in labels) < 0.42 * width_chars else 1
        fig.legend(handles, labels, loc="outside lower center", ncol=ncol, frameon=False)


def _finish(fig, axes, ylabels: Sequence[str], t_final: float, new: bool, *, legend_loc: str = "best") -> None:
    del legend_loc  # one figure-level legend (figure_legend) instead of per-axes legends
    import matplotlib

    with matplotlib.rc_context(RC):
        for i, a in enumerate(axes[:, 0]):
            if i < len(ylabels):
                a.set_ylabel(ylabels[i])
        for a in axes.flat:
            a.set_xlim(0.0, t_final)
            a.grid(True, alpha=RC["grid.alpha"], linewidth=RC["grid.linewidth"])
        for a in axes[-1, :]:
            a.set_xlabel(_TIME)
        figure_legend(fig)


def _t_final(result) -> float:
    t = result.t
    return float(t[-1]) if t.size else float(result.scenario.sim.t_final)


def _bound(result) -> dict:
    from flexsat.metrics import per_axis_reference_time

    return per_axis_reference_time(result.scenario)


def _authority(scenario) -> np.ndarray:
    """Delivered body-torque authority per axis ``tau_max |G| e`` (N m; metrics._authority)."""
    G = np.asarray(scenario.wheels.axes, float)
    eff = np.asarray(scenario.faults.effectiveness, float)
    return scenario.wheels.tau_max * np.abs(G) @ eff


def _truth_J_b(scenario) -> np.ndarray:
    J = np.asarray(scenario.truth_spacecraft().J_s, float)
    G = np.asarray(scenario.wheels.axes, float)
    return J - G @ np.diag(np.asarray(scenario.wheels.I_w, float)) @ G.T


def _momentum_parts(result) -> tuple[np.ndarray, np.ndarray]:
    """Body-frame momentum of the wheels ``G h_w`` and of the rest ``J_b omega + delta^T eta_dot`` (docs/model.md §2.2)."""
    scn = result.scenario
    G = np.asarray(scn.wheels.axes, float)
    wheels = result.h_w @ G.T
    delta = np.asarray(scn.spacecraft.modes.delta, float).reshape(-1, 3)
    hub = result.omega_BN_B @ _truth_J_b(scn).T
    if result.eta_dot.shape[1]:
        hub = hub + result.eta_dot @ delta
    return wheels, hub


# -------------------------------------------------------------------------- paper figures
def _target_euler_deg(result) -> np.ndarray:
    """3-2-1 Euler angles (deg) of the attitude the run ends commanded to: 0 when regulating, the final target of
    inertial, slew and schedule references, the reference at the end of the run for spin, nadir and hill."""
    from flexsat.attitude import mrp_to_euler321

    scn = result.scenario
    if scn.reference.kind == "regulate":
        return np.zeros(3)
    from flexsat.guidance import build_reference

    sigma = build_reference(scn).at(_t_final(result)).sigma_RN
    return np.degrees(np.asarray(mrp_to_euler321(np.asarray(sigma, dtype=float)), dtype=float))


def _aligned(scenario) -> bool:
    """Every body axis is driven by one wheel at a time, along it (``|G|`` a 0/1 matrix with one 1 per row and
    column): the body torque limit is then the per-wheel ``tau_max``."""
    A = np.abs(np.asarray(scenario.wheels.axes, float))
    return A.shape == (3, 3) and bool(np.all((np.abs(A - 1.0) < 1e-12) | (A < 1e-12))) and bool(
        np.all(np.sum(A > 0.5, axis=0) == 1) and np.all(np.sum(A > 0.5, axis=1) == 1))


@_styled
def plot_euler_angles(result, ax=None, *, zoom: bool = True, band_deg: float = 0.1, bound: bool = True, **style):
    """3-2-1 Euler angles (deg) against time (paper Figs. 4, 12, 16).

    Left column: full scale. Right column (``zoom``): ``±10 band_deg`` about the run's target (the final target
    of the reference; 0 when regulating) with the ``±band_deg`` settling band about it shaded (docs/model.md §8's
    absolute band). A dotted vertical line marks the per-axis reference time
    (:func:`flexsat.metrics.per_axis_reference_time`, a yardstick, not a bound) of the run's scenario.

    ``ax``: ``None`` or 3 x 2 axes (3 x 1 with ``zoom=False``).
    """
    st = _style(style)
    ncol = 2 if zoom else 1
    fig, axes, new = _axes(ax, 3, ncol, width=7.2 if zoom else 6.8)
    tb = _bound(result) if bound else None
    names = ("φ", "θ", "ψ")
    centre = _target_euler_deg(result) if zoom else np.zeros(3)
    for i in range(3):
        for j in range(ncol):
            a = axes[i, j]
            a.plot(result.t, result.euler_deg[:, i], label=_label(st), **_line_kw(st))
            if tb is not None:  # from the start of a planned slew (the initial attitude is held before)
                r = result.scenario.reference
                x = tb[f"t_min_{('phi', 'theta', 'psi')[i]}"] + (r.t_start if r.kind == "slew" else 0.0)
                lab = f"per-axis reference time, scenario {result.scenario.name}"
                if not any(ln.get_gid() == "t_min" and ln.get_label() == lab for ln in a.get_lines()):
                    a.axvline(x, color=st["color"], linestyle=":", linewidth=1.0, label=lab, gid="t_min")
        if zoom:
            z = axes[i, 1]
            c = float(centre[i])
            z.axhspan(c - band_deg, c + band_deg, color="0.85", zorder=0, label=f"±{band_deg:g}° band")
            z.set_ylim(c - 10 * band_deg, c + 10 * band_deg)
            z.set_ylabel(f"{names[i]}, zoom (deg)")
    if zoom:
        axes[0, 0].set_title("full scale")
        axes[0, 1].set_title(f"zoom: ±{band_deg:g}° band about the target" if np.any(centre)
                             else f"zoom: ±{band_deg:g}° settling band shaded")
    _finish(fig, axes, [f"{n} (deg)" for n in names], _t_final(result), new)
    return fig, axes


@_styled
def plot_torques(result, ax=None, *, which: str = "both", limits: bool = True, **style):
    """Body control torques (N m) per axis (paper Figs. 5, 11, 17).

    ``which``: ``"commanded"`` (saturated command ``u_c``), ``"delivered"`` (torque the
    wheels exert on the body, ``u = E_f u_c + ū`` under faults) or ``"both"``
    (commanded in the case's line style, delivered dotted). ``limits`` draws the body-axis limit (grey
    dashed): the per-wheel command limit ``±u_max`` for wheels aligned with the body axes, else the body-axis
    capacity ``±tau_max sum_j |G_ij|`` of the wheel box (a pyramid reaches more than one wheel's ``tau_max``
    about a body axis); and, under faults, the delivered authority ``±tau_max sum_j |G_ij| e_j`` (dotted, case
    colour) from the fault's onset on. ``ax``: ``None`` or 3 axes.
    """
    if which not in ("commanded", "delivered", "both"):
        raise ValueError(f"which must be commanded, delivered or both (got {which!r})")
    st = _style(style)
    fig, axes, new = _axes(ax, 3)
    scn = result.scenario
    lim = scn.wheels.tau_max
    auth = _authority(scn)
    aligned = _aligned(scn)
    cap = lim * np.abs(np.asarray(scn.wheels.axes, float)) @ np.ones(np.shape(scn.wheels.axes)[1])
    t_end = _t_final(result)
    onset = float(scn.faults.onset)
    for i in range(3):
        a = axes[i, 0]
        if which in ("commanded", "both"):
            a.plot(result.t, result.u_c[:, i], label=_label(st, "commanded u_c"), **_line_kw(st))
        if which in ("delivered", "both"):
            kw = _line_kw(st, linestyle=":" if which == "both" else st["linestyle"])
            a.plot(result.t, result.u_delivered[:, i], label=_label(st, "delivered u"), **kw)
        if limits:
            body = lim if aligned else float(cap[i])
            lab_lim = (f"command limit ±{lim:g} N m" if aligned
                       else f"body-axis capacity ±τ_max Σ_j|G_ij| ({body:.3g} N m)")
            lab_auth = f"delivered authority ±E_f u_max, scenario {scn.name}" + (
                f", from t_f = {onset:g} s" if onset > 0 else "")
            have = {ln.get_label() for ln in a.get_lines()}
            for s in (1, -1):
                if lab_lim not in have:
                    a.axhline(s * body, color=_GREY, linestyle="--", linewidth=0.8, label=lab_lim)
                if auth[i] < body * (1 - 1e-12) and lab_auth not in have and onset < t_end:
                    a.plot([onset, max(t_end, onset)], [s * auth[i]] * 2, color=st["color"], linestyle=":",
                           linewidth=0.8, label=lab_auth)
    _finish(fig, axes, [f"$u_{i + 1}$ (N m)" for i in range(3)], _t_final(result), new, legend_loc="upper right")
    return fig, axes


@_styled
def plot_modal_displacements(result, ax=None, **style):
    """Modal displacements η_j (kg^1/2 m, mass-normalised) per mode (paper Figs. 6, 13, 18).

    ``ax``: ``None`` or one axes per mode.
    """
    st = _style(style)
    nm = result.eta.shape[1]
    fig, axes, new = _axes(ax, max(nm, 1))
    for j in range(nm):
        axes[j, 0].plot(result.t, result.eta[:, j], label=_label(st), **_line_kw(st))
    _finish(fig, axes, [f"$\\eta_{j + 1}$ (kg$^{{1/2}}$ m)" for j in range(nm)], _t_final(result), new)
    return fig, axes


@_styled
def plot_momentum(result, ax=None, *, hub: bool = True, **style):
    """Angular momentum in body axes (N m s) (paper Figs. 7, 14, 19).

    The paper's "flexible satellite angular momentum" does not say which momentum;
    flexsat plots the wheels' ``G h_w`` (case line style) and, with ``hub``, the rest
    of the spacecraft ``J_b ω + δᵀ η̇`` (dotted); their sum is the total body
    momentum ``H_B = C_BN H_N`` (docs/model.md §2.2). ``ax``: ``None`` or 3 axes.
    """
    st = _style(style)
    fig, axes, new = _axes(ax, 3)
    wheels, rest = _momentum_parts(result)
    for i in range(3):
        a = axes[i, 0]
        a.plot(result.t, wheels[:, i], label=_label(st, "wheels G h_w"), **_line_kw(st))
        if hub:
            a.plot(result.t, rest[:, i], label=_label(st, "hub + appendages J_b ω + δᵀη̇"),
                   **_line_kw(st, linestyle=":"))
    _finish(fig, axes, [f"$H_{i + 1}$ (N m s)" for i in range(3)], _t_final(result), new)
    return fig, axes


@_styled
def plot_piezo_inputs(result, ax=None, **style):
    """Piezoelectric inputs ``u_p = k_p δ_pᵀ η̇`` (paper Figs. 8, 15, 20; docs/model.md §2.4).

    The paper calls them voltages but gives no unit; they are in the paper's units.
    ``ax``: ``None`` or 3 axes.
    """
    st = _style(style)
    n = result.u_p.shape[1]
    fig, axes, new = _axes(ax, n)
    for i in range(n):
        axes[i, 0].plot(result.t, result.u_p[:, i], label=_label(st), **_line_kw(st))
    _finish(fig, axes, [f"$u_{{p,{i + 1}}}$ (paper units)" for i in range(n)], _t_final(result), new)
    return fig, axes


@_styled
def plot_mrps(result, ax=None, **style):
    """Modified Rodrigues parameters σ_BN (dimensionless) (paper Figs. 9, 21). ``ax``: ``None`` or 3 axes."""
    st = _style(style)
    fig, axes, new = _axes(ax, 3)
    for i in range(3):
        axes[i, 0].plot(result.t, result.sigma_BN[:, i], label=_label(st), **_line_kw(st))
    _finish(fig, axes, [f"$\\sigma_{i + 1}$ (–)" for i in range(3)], _t_final(result), new)
    return fig, axes


@_styled
def plot_wheel_speeds(result, ax=None, **style):
    """Wheel speeds relative to the hub Ω_i (rad/s) (paper Figs. 10, 22). ``ax``: ``None`` or one axes per wheel."""
    st = _style(style)
    n = result.Omega.shape[1]
    fig, axes, new = _axes(ax, n)
    for i in range(n):
        axes[i, 0].plot(result.t, result.Omega[:, i], label=_label(st), **_line_kw(st))
    _finish(fig, axes, [f"$\\Omega_{i + 1}$ (rad/s)" for i in range(n)], _t_final(result), new)
    return fig, axes


# ---------------------------------------------------------------------------- extra figures
@_styled
def plot_momentum_ledger(result, ax=None, **style):
    """Wheel momentum against the disturbance-momentum ledger, body axes (N m s) (docs/deviations.md §13 #1, docs/deviations.md §13 #1).

    Conservation: ``H_N(t) = H_N(0) + ∫ C_BNᵀ d dτ`` (the plant's ledger). At rest
    the whole of ``H_B = C_BN H_N`` sits in the wheels, so ``G h_w`` must end on
    ``C_BN (H_N(0) + ledger_N)`` (black dashed); during the slew they differ by the
    momentum of the hub and appendages. ``ax``: ``None`` or 3 axes.
    """
    from flexsat.attitude import mrp_to_dcm

    st = _style(style)
    fig, axes, new = _axes(ax, 3)
    wheels, _ = _momentum_parts(result)
    H0 = result.H_N[0] if len(result.H_N) else np.zeros(3)
    led = np.array([mrp_to_dcm(s) @ (H0 + l) for s, l in zip(result.sigma_BN, result.ledger_N - result.ledger_N[0])])
    for i in range(3):
        a = axes[i, 0]
        a.plot(result.t, wheels[:, i], label=_label(st, "wheels G h_w"), **_line_kw(st))
        a.plot(result.t, led[:, i], color="k", linestyle="--", linewidth=1.0,
               label="ledger C_BN (H_N(0) + ∫C_BNᵀ d dt)")
    _finish(fig, axes, [f"$H_{i + 1}$ (N m s)" for i in range(3)], _t_final(result), new,
            legend_loc="upper left")
    return fig, axes


@_styled
def plot_momentum_decay(result, ax=None, **style):
    """Norms of the wheel and hub momenta on a log scale (N m s): with d = 0 and H_N(0) = 0 both go to 0 (spec T3).

    ``ax``: ``None`` or one axes.
    """
    st = _style(style)
    fig, axes, new = _axes(ax, 1, height=2.6)
    wheels, rest = _momentum_parts(result)
    tiny = 1e-16
    a = axes[0, 0]
    a.semilogy(result.t, np.linalg.norm(wheels, axis=1) + tiny, label=_label(st, "‖G h_w‖ wheels"), **_line_kw(st))
    a.semilogy(result.t, np.linalg.norm(rest, axis=1) + tiny, label=_label(st, "‖J_b ω + δᵀη̇‖ hub + appendages"),
               **_line_kw(st, linestyle=":"))
    a.semilogy(result.t, np.linalg.norm(result.H_N, axis=1) + tiny, color="k", linestyle="--", linewidth=1.0,
               label="‖H_N‖ total (conserved)")
    _finish(fig, axes, ["momentum norm (N m s)"], _t_final(result), new)
    return fig, axes


@_styled
def plot_qp_stats(result, ax=None, **style):
    """Per-MPC-step solver record: iterations, active-set size, fallback branch, solve time (docs/model.md §4.6, §5).

    Branch 0 = full QP, 1 = the i = 0 rate rows dropped, 2 = bounded fallback
    ``v_aux,sat``. ``ax``: ``None`` or 4 axes.
    """
    st = _style(style)
    fig, axes, new = _axes(ax, 4, height=1.3)
    m = result.mpc
    t = np.asarray(m.get("t", []), float)
    if t.size:
        axes[0, 0].step(t, m["iterations"], where="post", label=_label(st), **_line_kw(st))
        axes[1, 0].step(t, m["active_set_size"], where="post", label=_label(st), **_line_kw(st))
        br = np.asarray(m["branch"])
        for b, mk in ((0, "o"), (1, "s"), (2, "x")):
            sel = br == b
            if np.any(sel):
                axes[2, 0].plot(t[sel], br[sel], linestyle="none", marker=mk, markersize=2.5, color=st["color"],
                                label=_label(st, f"branch {b}: {sel.mean():.1%} of steps"))
        axes[3, 0].step(t, 1e3 * np.asarray(m["solve_time"], float), where="post", **_line_kw(st))
    else:
        axes[0, 0].text(0.5, 0.5, "no MPC steps recorded", transform=axes[0, 0].transAxes, ha="center")
    axes[2, 0].set_yticks([0, 1, 2])
    axes[2, 0].set_ylim(-0.4, 2.4)
    _finish(fig, axes, ["QP iterations (–)", "active set (rows)", "branch (–)", "solve time (ms)"],
            _t_final(result), new)
    return fig, axes


@_styled
def plot_delivered_vs_commanded(result, ax=None, **style):
    """Commanded ``u_c`` vs delivered body torque ``u`` under faults (N m) (docs/model.md §2.5).

    The black dashed line is the fault model's prediction ``E_f u_c + ū`` for aligned wheels,
    ``G E_f G⁺ u_c + G ū`` for any other layout (a pyramid), which the delivered torque follows up to the motor
    dynamics.
    ``ax``: ``None`` or 3 axes.
    """
    st = _style(style)
    fig, axes, new = _axes(ax, 3)
    scn = result.scenario
    G = np.asarray(scn.wheels.axes, float)
    eff = np.asarray(scn.faults.effectiveness, float)
    bias = np.asarray(scn.faults.bias, float)
    # body torque of the faulted wheels: u = G diag(e) G^+ u_c + G bias (exact for aligned wheels)
    Gp = np.linalg.pinv(G)
    on = result.t >= scn.faults.onset
    pred = np.where(on[:, None], result.u_c @ (G @ np.diag(eff) @ Gp).T + G @ bias, result.u_c)
    fault_label = "fault model E_f u_c + ū" if _aligned(scn) else "fault model G E_f G⁺ u_c + G ū"
    for i in range(3):
        a = axes[i, 0]
        a.plot(result.t, result.u_c[:, i], label=_label(st, "commanded u_c"), **_line_kw(st))
        a.plot(result.t, result.u_delivered[:, i], label=_label(st, "delivered u"),
               **_line_kw(st, color="tab:orange", linestyle="-"))
        a.plot(result.t, pred[:, i], color="k", linestyle="--", linewidth=0.9, label=fault_label)
    _finish(fig, axes, [f"$u_{i + 1}$ (N m)" for i in range(3)], _t_final(result), new, legend_loc="upper right")
    return fig, axes


@_styled
def plot_lyapunov(result, ax=None, **style):
    """Lyapunov function ``V(z) = zᵀ P_L z`` at each MPC step (docs/model.md §4.5), log scale.

    Red dots mark the steps where the Lyapunov contraction row was active
    (held with equality at the applied move). ``ax``: ``None`` or one axes.
    """
    st = _style(style)
    fig, axes, new = _axes(ax, 1, height=2.8)
    m = result.mpc
    a = axes[0, 0]
    t = np.asarray(m.get("t", []), float)
    if t.size:
        V = np.asarray(m["V"], float)
        pos = np.where(V > 0, V, np.nan)
        a.semilogy(t, pos, label=_label(st, "V(z) = zᵀP_L z"), **_line_kw(st))
        act = np.asarray(m["lyapunov_active"], bool)
        if np.any(act):
            a.semilogy(t[act], pos[act], linestyle="none", marker="o", markersize=2.5, color="tab:red",
                       label=f"Lyapunov row active ({act.mean():.1%} of steps)")
    else:
        a.text(0.5, 0.5, "no MPC steps recorded", transform=a.transAxes, ha="center")
    _finish(fig, axes, ["V(z) (–)"], _t_final(result), new)
    return fig, axes


@_styled
def plot_attitude_error(result, ax=None, **style):
    """Principal-angle attitude error (deg), log scale, with the 0.1° band. ``ax``: ``None`` or one axes."""
    st = _style(style)
    fig, axes, new = _axes(ax, 1, height=2.4)
    a = axes[0, 0]
    a.semilogy(result.t, np.maximum(result.att_error_deg, 1e-8), label=_label(st), **_line_kw(st))
    a.axhline(0.1, color=_GREY, linestyle="--", linewidth=0.8, label="0.1° band")
    _finish(fig, axes, ["attitude error (deg)"], _t_final(result), new)
    return fig, axes


@_styled
def plot_disturbance_authority(result, ax=None, **style):
    """External torque d_i(t) against the delivered authority ``±E_f u_max`` per axis (N m) (docs/deviations.md §13 #2).

    Where ``|d_i|`` exceeds the authority no controller can hold attitude on that axis. With a fault onset
    ``t_f > 0`` the authority is the unfaulted body-axis capacity ``tau_max sum_j |G_ij|`` before it.
    ``ax``: ``None`` or 3 axes.
    """
    st = _style(style)
    fig, axes, new = _axes(ax, 3)
    scn = result.scenario
    auth = _authority(scn)
    cap = scn.wheels.tau_max * np.abs(np.asarray(scn.wheels.axes, float)) @ np.ones(np.shape(scn.wheels.axes)[1])
    onset, t_end = float(scn.faults.onset), _t_final(result)
    for i in range(3):
        a = axes[i, 0]
        a.plot(result.t, result.d[:, i], label=_label(st, "disturbance d"), **_line_kw(st))
        for s in (1, -1):
            if 0.0 < onset < t_end:
                a.plot([0.0, onset, onset, t_end], [s * cap[i], s * cap[i], s * auth[i], s * auth[i]], color="k",
                       linestyle="--", linewidth=0.9, label=f"delivered authority ±E_f u_max from t_f = {onset:g} s")
            else:
                a.axhline(s * auth[i], color="k", linestyle="--", linewidth=0.9,
                          label="delivered authority ±E_f u_max")
    _finish(fig, axes, [f"$d_{i + 1}$ (N m)" for i in range(3)], _t_final(result), new)
    return fig, axes


# ----------------------------------------------------------------------------- composition
@_styled
def compare(plot_fn: Callable, cases: Sequence[tuple[str, object]], ax=None, *, title: str | None = None, **kwargs):
    """Overlay several runs with one plot function; each case gets a colour and line style of :data:`PALETTE`.

    Parameters
    ----------
    plot_fn : one of the ``plot_*`` functions of this module.
    cases : ``(label, result)`` pairs, drawn in order.
    ax : ``None`` or the axes ``plot_fn`` accepts.
    title : figure title (suptitle).
    kwargs : passed to every ``plot_fn`` call (non-style options such as ``which=``).
    """
    if not cases:
        raise ValueError("compare needs at least one case")
    fig = axes = None
    for k, (label, res) in enumerate(cases):
        color, ls = PALETTE[k % len(PALETTE)]
        fig, axes = plot_fn(res, ax if axes is None else axes, label=label, color=color, linestyle=ls, **kwargs)
    if title:
        import textwrap

        fig.suptitle("\n".join(textwrap.wrap(title, 95)), fontsize=10)
    return fig, axes


def figure_to_png(fig, *, dpi: int = 110) -> bytes:
    """Render ``fig`` to PNG bytes with the Agg canvas (no file is written)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, metadata={"Software": None})
    return buf.getvalue()
