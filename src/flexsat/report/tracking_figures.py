"""Figures of tracking runs: reference against actual attitude, pointing error, modal response with and without
shaping (docs/guidance.md).

Same conventions as :mod:`flexsat.report.figures`: ``plot_x(result, ax=None, **style) -> (fig, axes)``, style
keywords ``label``, ``color``, ``linestyle``, ``linewidth``, ``alpha`` only, one figure-level legend, never shown
or saved by the library; :func:`flexsat.report.figures.compare` overlays runs. A result's reference is its
logged ``sigma_RN`` (zeros when the run has none); the slew's start and end come from
:func:`flexsat.guidance.build_reference` of the run's scenario.
"""

from __future__ import annotations

import numpy as np

from flexsat.report.figures import _axes, _finish, _label, _line_kw, _style, _styled, _t_final

__all__ = [
    "plot_reference_vs_actual",
    "plot_pointing_error",
    "plot_modal_energy",
    "plot_shaping_modal_response",
]

_NAMES = ("φ", "θ", "ψ")


def _euler_deg(sigma) -> np.ndarray:
    from flexsat.attitude import mrp_to_euler321

    return np.degrees(np.array([mrp_to_euler321(s) for s in np.asarray(sigma, float)])).reshape(-1, 3)


def _sigma_RN(result) -> np.ndarray:
    s = getattr(result, "sigma_RN", None)
    return np.zeros_like(result.sigma_BN) if s is None else np.asarray(s, float)


def _slew_window(scenario) -> tuple[float, float] | None:
    from flexsat.guidance import build_reference

    ref = build_reference(scenario)
    plan = getattr(ref, "plan", None)
    if plan is None and getattr(ref, "legs", None) and hasattr(ref.legs[-1], "plan"):
        plan = ref.legs[-1].plan
    return None if plan is None else (plan.t_start, plan.t_end)


def _mark_slew(axes, scenario, st) -> None:
    win = _slew_window(scenario)
    if win is None:
        return
    lab = f"end of the planned slew, {scenario.name}"
    for a in np.asarray(axes).flat:
        if not any(ln.get_label() == lab for ln in a.get_lines()):
            a.axvline(win[1], color=st["color"], linestyle=":", linewidth=1.0, label=lab)


@_styled
def plot_reference_vs_actual(result, ax=None, **style):
    """3-2-1 Euler angles (deg) of the body ``sigma_BN`` (the case's line) and of the reference ``sigma_RN``
    (thin grey dashed) against time; a dotted line marks the end of a planned slew. ``ax``: ``None`` or 3 axes."""
    st = _style(style)
    fig, axes, new = _axes(ax, 3, 1)
    body, ref = _euler_deg(result.sigma_BN), _euler_deg(_sigma_RN(result))
    for i in range(3):
        a = axes[i, 0]
        a.plot(result.t, body[:, i], label=_label(st, "actual"), **_line_kw(st))
        a.plot(result.t, ref[:, i], label=_label(st, "reference"), **_line_kw(st, color="0.45", linestyle="--",
                                                                               linewidth=0.9))
    _mark_slew(axes, result.scenario, st)
    _finish(fig, axes, [f"{n} (deg)" for n in _NAMES], _t_final(result), new)
    return fig, axes


@_styled
def plot_pointing_error(result, ax=None, *, band_deg: float = 0.1, **style):
    """Pointing error against time, log scale: the principal angle of ``sigma_BR`` (deg, top) and the 3-2-1
    angles of the error to the final target (deg, bottom, magnitude) with the ``band_deg`` band.
    ``ax``: ``None`` or 2 axes."""
    from flexsat.guidance.reference import mrp_subtract_rows as _rows_subtract

    st = _style(style)
    fig, axes, new = _axes(ax, 2, 1, height=2.0)
    ref = _sigma_RN(result)
    err = _rows_subtract(result.sigma_BN, ref)
    from flexsat.attitude import mrp_principal_angle

    ang = np.degrees([mrp_principal_angle(e) for e in err])
    floor = 1e-9
    axes[0, 0].semilogy(result.t, np.maximum(ang, floor), label=_label(st, "tracking error |σ_BR|"), **_line_kw(st))
    eul = np.abs(_euler_deg(_rows_subtract(result.sigma_BN, np.broadcast_to(ref[-1], ref.shape))))
    for i, ls in enumerate(("-", "--", ":")):
        axes[1, 0].semilogy(result.t, np.maximum(eul[:, i], floor), label=_label(st, f"{_NAMES[i]} to the target"),
                            **_line_kw(st, linestyle=ls))
    for a in axes[:, 0]:
        a.axhline(band_deg, color="0.45", linewidth=0.8, label=f"{band_deg:g}° band")
    _mark_slew(axes, result.scenario, st)
    _finish(fig, axes, ["tracking error (deg)", "error to target (deg)"], _t_final(result), new)
    return fig, axes


@_styled
def plot_modal_energy(result, ax=None, **style):
    """Total modal energy ``sum (eta_dot_j^2 + w_j^2 eta_j^2) / 2`` (truth frequencies, J) against time, log scale,
    with the end of the planned slew marked; overlay a shaped and an unshaped run with
    :func:`flexsat.report.figures.compare`. ``ax``: ``None`` or 1 axes."""
    st = _style(style)
    fig, axes, new = _axes(ax, 1, 1, height=2.4)
    w = np.asarray(result.scenario.truth_spacecraft().modes.omega_f, float)
    E = 0.5 * np.sum(result.eta_dot**2 + (w[None, :] * result.eta) ** 2, axis=1)
    axes[0, 0].semilogy(result.t, np.maximum(E, 1e-16), label=_label(st, "modal energy"), **_line_kw(st))
    _mark_slew(axes, result.scenario, st)
    _finish(fig, axes, ["modal energy (J)"], _t_final(result), new)
    return fig, axes


@_styled
def plot_shaping_modal_response(scenario, ax=None, *, shapers=("none", "zv", "zvd"), freq_scale: float = 1.0,
                                dt: float = 0.01, t_after: float = 30.0):
    """Open-loop response ``eta_j`` of each nominal mode (kg^1/2 m) to the planned slew of ``scenario`` flown
    with each shaper in ``shapers`` (``eta_ddot + 2 zeta w eta_dot + w^2 eta = -delta_j . alpha(t)``,
    :func:`flexsat.guidance.shaping.modal_response`), the modal frequencies times ``freq_scale`` (a frequency
    error the planner does not know). ``scenario.reference`` must be a slew. ``ax``: ``None`` or ``n_modes``
    axes."""
    import dataclasses

    from flexsat.guidance import build_reference
    from flexsat.guidance.shaping import modal_response
    from flexsat.report.figures import PALETTE

    if scenario.reference.kind != "slew":
        raise ValueError(f"plot_shaping_modal_response needs reference.kind = 'slew', got {scenario.reference.kind!r}")
    m = scenario.spacecraft.modes
    n = m.n_modes
    fig, axes, new = _axes(ax, max(n, 1), 1)
    plans = [build_reference(scenario.replace(reference=dataclasses.replace(scenario.reference, shaper=s))).plan
             for s in shapers]
    T = max(p.t_end for p in plans) + t_after
    t = np.arange(0.0, T + 0.5 * dt, dt)
    w = np.asarray(m.omega_f, float) * freq_scale
    for k, (s, plan) in enumerate(zip(shapers, plans)):
        _, _, alpha = plan.angle_profile(t - plan.t_start)
        eta, _ = modal_response(t, alpha[:, None] * plan.axis[None, :], w, m.zeta, m.delta)
        color, ls = PALETTE[k % len(PALETTE)]
        for j in range(n):
            axes[j, 0].plot(t, eta[:, j], color=color, linestyle=ls,
                            label=f"shaper {s} (slew {plan.duration:.1f} s)")
            axes[j, 0].axvline(plan.t_end, color=color, linestyle=":", linewidth=0.8)
    title = "open loop, nominal modes" if freq_scale == 1.0 else f"open loop, modal frequencies x {freq_scale:g}"
    axes[0, 0].set_title(title)
    _finish(fig, axes, [f"η{j + 1} (kg^1/2 m)" for j in range(n)], T, new)
    return fig, axes
