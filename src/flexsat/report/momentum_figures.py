"""Figures of momentum management runs: wheels against their limits, dumping, environment torques.

Same conventions as :mod:`flexsat.report.figures`: ``plot_x(result, ax=None, **style) -> (fig, axes)``
with ``result`` a :class:`flexsat.sim.SimResult`, ``ax`` ``None`` or the axes to draw into, ``style``
only ``label``, ``color``, ``linestyle``, ``linewidth``, ``alpha``; time axes in orbits when the run
is longer than one (``environment.orbit`` period), else in seconds. Nothing is shown or saved here.
"""

from __future__ import annotations

import math

import numpy as np

from flexsat.report.figures import RC, _axes, _label, _line_kw, _style, _styled

__all__ = ["plot_wheel_momentum", "plot_wheel_speed_limits", "plot_dumping", "plot_environment_torques",
           "plot_imbalance_jitter"]


def _time(result):
    """``(t, xlabel)``: orbits for a run longer than one orbit, else seconds."""
    from flexsat.environment.orbit import orbit_from_params

    T = orbit_from_params(result.scenario.environment.orbit).period
    t = np.asarray(result.t, dtype=float)
    if t.size and t[-1] > T:
        return t / T, "time (orbits)"
    return t, "time (s)"


def _finish(fig, axes, ylabels, t, xlabel, new):
    import matplotlib

    with matplotlib.rc_context(RC):
        for a, lab in zip(axes[:, 0], ylabels):
            a.set_ylabel(lab)
            a.grid(True, alpha=RC["grid.alpha"], linewidth=RC["grid.linewidth"])
            if t.size:
                a.set_xlim(float(t[0]), float(t[-1]))
        axes[-1, 0].set_xlabel(xlabel)
        if new:
            handles, labels = [], []
            for a in axes[:, 0]:
                for h, lab in zip(*a.get_legend_handles_labels()):
                    if lab and not lab.startswith("_") and lab not in labels:
                        handles.append(h)
                        labels.append(lab)
            if handles:
                fig.legend(handles, labels, loc="outside lower center", ncols=min(4, len(labels)))


@_styled
def plot_wheel_momentum(result, ax=None, **style):
    """Wheel momentum ``|I_w Omega|`` per wheel and ``|G h_w|`` against the capacity ``I_w Omega_max`` (N m s).

    ``ax``: ``None`` or 2 axes (per wheel; norm).
    """
    st = _style(style)
    fig, axes, new = _axes(ax, 2)
    t, xl = _time(result)
    w = result.scenario.wheels
    Iw = np.asarray(w.I_w, dtype=float)
    h = result.Omega * Iw
    for j in range(h.shape[1]):
        axes[0, 0].plot(t, h[:, j], label=_label(st, f"wheel {j + 1}"), **_line_kw(st, alpha=0.5 + 0.5 / (j + 1)))
    hb = np.linalg.norm(result.h_w @ np.asarray(w.axes, dtype=float).T, axis=1)
    axes[1, 0].plot(t, hb, label=_label(st, "|G h_w|"), **_line_kw(st))
    if math.isfinite(w.Omega_max):
        cap = float(np.min(Iw)) * w.Omega_max
        for a in axes[:, 0]:
            a.axhline(cap, color="k", linestyle="--", linewidth=0.8, label="capacity I_w Omega_max")
        axes[0, 0].axhline(-cap, color="k", linestyle="--", linewidth=0.8)
    _finish(fig, axes, ["I_w Ω_i (N m s)", "|G h_w| (N m s)"], t, xl, new)
    return fig, axes


@_styled
def plot_wheel_speed_limits(result, ax=None, **style):
    """Wheel speeds (rad/s) against ``Omega_max`` and, for ``dc_motor``, the voltages against ``e_max`` (V).

    ``ax``: ``None`` or 2 axes.
    """
    st = _style(style)
    fig, axes, new = _axes(ax, 2)
    t, xl = _time(result)
    w = result.scenario.wheels
    for j in range(result.Omega.shape[1]):
        axes[0, 0].plot(t, result.Omega[:, j], label=_label(st, f"Ω{j + 1}"), **_line_kw(st, alpha=0.5 + 0.5 / (j + 1)))
    if math.isfinite(w.Omega_max):
        for s in (1, -1):
            axes[0, 0].axhline(s * w.Omega_max, color="k", linestyle="--", linewidth=0.8,
                               label="Ω_max" if s == 1 else None)
    V = result.voltage
    if V.shape[1]:
        for j in range(V.shape[1]):
            axes[1, 0].plot(t, V[:, j], label=_label(st, f"e{j + 1}"), **_line_kw(st, alpha=0.5 + 0.5 / (j + 1)))
        for s in (1, -1):
            axes[1, 0].axhline(s * w.e_max, color="0.3", linestyle=":", linewidth=0.8, label="e_max" if s == 1 else None)
    _finish(fig, axes, ["Ω (rad/s)", "voltage (V)"], t, xl, new)
    return fig, axes


@_styled
def plot_dumping(result, ax=None, **style):
    """The dumping: rods' dipole (A m^2), their torque ``m x B_B`` (N m) and the field ``B_B`` (uT), body axes.

    ``ax``: ``None`` or 3 axes.
    """
    st = _style(style)
    fig, axes, new = _axes(ax, 3)
    t, xl = _time(result)
    names = "xyz"
    for i in range(3):
        kw = _line_kw(st, alpha=1.0 - 0.25 * i)
        axes[0, 0].plot(t, result.m_mtb[:, i], label=_label(st, f"m_{names[i]}"), **kw)
        axes[1, 0].plot(t, result.T_mtb[:, i], label=_label(st, f"T_mtb,{names[i]}"), **kw)
        axes[2, 0].plot(t, 1e6 * result.B_B[:, i], label=_label(st, f"B_{names[i]}"), **kw)
    _finish(fig, axes, ["dipole (A m²)", "rod torque (N m)", "B_B (µT)"], t, xl, new)
    return fig, axes


@_styled
def plot_environment_torques(result, ax=None, **style):
    """Environment torque ``T_env`` (gravity gradient + residual dipole) and the disturbance ``d`` (N m), body axes.

    ``ax``: ``None`` or 3 axes (x, y, z).
    """
    st = _style(style)
    fig, axes, new = _axes(ax, 3)
    t, xl = _time(result)
    for i in range(3):
        axes[i, 0].plot(t, result.T_env[:, i], label=_label(st, "T_env"), **_line_kw(st))
        if np.any(result.d[:, i] != 0.0):
            axes[i, 0].plot(t, result.d[:, i], label=_label(st, "d (Eq. 78)"), **_line_kw(st, linestyle=":"))
    _finish(fig, axes, [f"torque {a} (N m)" for a in "xyz"], t, xl, new)
    return fig, axes


@_styled
def plot_imbalance_jitter(result, ax=None, **style):
    """Wheel-imbalance jitter (docs/momentum.md, "Wheel imbalance (jitter)"): the imbalance torque on the hub
    ``T_jit`` (N m, body axes) and the pointing error, the principal angle of ``sigma_BR`` (arcsec, log scale).

    ``ax``: ``None`` or 2 axes.
    """
    from flexsat.attitude import mrp_principal_angle

    st = _style(style)
    fig, axes, new = _axes(ax, 2)
    t, xl = _time(result)
    T = np.asarray(result.T_jit, dtype=float)
    for i in range(T.shape[1] if T.ndim == 2 else 0):
        axes[0, 0].plot(t, T[:, i], label=_label(st, f"T_jit,{'xyz'[i]}"), **_line_kw(st, alpha=1.0 - 0.25 * i))
    err = np.degrees([mrp_principal_angle(s) for s in np.asarray(result.sigma_BR, float)]) * 3600.0
    axes[1, 0].semilogy(t, np.maximum(err, 1e-6), label=_label(st, "|sigma_BR|"), **_line_kw(st))
    _finish(fig, axes, ["imbalance torque (N m)", "pointing error (arcsec)"], t, xl, new)
    return fig, axes
