"""Quick look at one run: the standard figures, an overview figure, a one-run HTML report, a notebook table.

* :func:`standard_figures` -> ``[(name, Figure, caption), ...]``: the figures of
  :mod:`flexsat.report.figures` that apply to the run (no modal panel without modes, no MPC panels
  without MPC records, no panel of a signal that was not logged (all NaN));
* :func:`plot_overview` -> ``(fig, axes)``: attitude error (log scale), delivered body torque, wheel
  momentum and modal coordinates in one 2 x 2 figure (what ``SimResult.plot()`` draws by default);
* :func:`plot` -> ``(fig, axes)`` of one named figure (``SimResult.plot(which)``);
* :func:`summary_html`: a short HTML table (status, duration, final error, settling), the
  ``_repr_html_`` of :class:`flexsat.sim.SimResult`;
* :func:`run_report_html`: the one-run ``report.html`` (figures embedded as ``data:`` URIs).

Nothing here prints, shows or saves; ``flexsat simulate --plots`` and ``flexsat plot`` write the files.
"""

from __future__ import annotations

import html
import json
import math
from typing import Sequence

import numpy as np

from flexsat.report import figures as F

__all__ = ["FIGURES", "standard_figures", "plot_overview", "plot", "summary_html", "run_report_html"]


def _logged(a) -> bool:
    """The signal has columns and at least one finite sample (a user controller may log NaN)."""
    a = np.asarray(a, float)
    return a.size > 0 and bool(np.any(np.isfinite(a)))


def _has_mpc(result) -> bool:
    return len(np.asarray(result.mpc.get("t", []))) > 0 if isinstance(result.mpc, dict) else False


def _has_piezo(result) -> bool:
    up = np.asarray(result.u_p, float)
    return _logged(up) and bool(np.any(np.abs(up[np.isfinite(up)]) > 0))


def _tracking(r) -> bool:
    return r.scenario.reference.kind != "regulate"


def _slewing(r) -> bool:
    return r.scenario.reference.kind in ("slew", "schedule") and r.eta.shape[1] > 0


def _navigated(r) -> bool:
    return getattr(r, "navigation", None) is not None


def _faulty(r) -> bool:
    f = r.scenario.faults
    return bool(np.any(np.asarray(f.effectiveness) != 1.0) or np.any(np.asarray(f.bias) != 0.0))


def _momentum(r) -> bool:
    """Wheels with a speed limit, or a run in the orbit environment (gravity gradient, field, rods)."""
    s = r.scenario
    env = s.environment
    return bool(np.isfinite(s.wheels.Omega_max) or env.gravity_gradient or env.magnetic_field != "none"
                or s.magnetorquers.enabled)


def _environment(r) -> bool:
    env = r.scenario.environment
    return bool(env.gravity_gradient or np.any(np.asarray(env.residual_dipole) != 0.0)) and _logged(r.T_env)


def _jitter(r) -> bool:
    return r.scenario.wheels.imbalance != "none" and _logged(r.T_jit)


def _lazy(module: str, name: str):
    """A plot function of another figure module, imported when drawn (navigation pulls scipy.signal)."""
    def fn(result, ax=None, **style):
        import importlib

        return getattr(importlib.import_module(module), name)(result, ax, **style)

    fn.__name__ = name
    return fn


def _pointing_spectrum(result, ax=None, **style):
    """The pointing-error spectrum over the hold phase (from the slowest 0.1 deg settling time; the whole run if
    it never settles)."""
    from flexsat.metrics import compute_metrics
    from flexsat.report.navigation_figures import plot_pointing_spectrum

    m = compute_metrics(result).as_dict()
    t0 = max(m.get(f"settle_abs_{a}", math.inf) for a in ("phi", "theta", "psi"))
    t_end = float(result.t[-1]) if len(result.t) else 0.0
    t_from = t0 if math.isfinite(t0) and t0 < t_end - 2.0 else 0.0
    return plot_pointing_spectrum(result, ax, t_from=t_from, **style)


_NAV = "flexsat.report.navigation_figures"
_TRK = "flexsat.report.tracking_figures"
_MOM = "flexsat.report.momentum_figures"

#: ``name -> (plot function, caption, applies(result))`` of the standard figures, in report order. The
#: quick-look set is chosen by what the run contains: a reference to track, estimates, the wheels' momentum
#: limits or the orbit environment, the wheel imbalance, faults, a disturbance.
FIGURES = {
    "overview": (None, "Attitude error, delivered body torque, wheel momentum and modal coordinates.",
                 lambda r: True),
    "euler_angles": (F.plot_euler_angles, "3-2-1 Euler angles (deg), full scale and zoomed on the 0.1° band about "
                     "the run's target, with the per-axis reference time.", lambda r: True),
    "attitude_error": (F.plot_attitude_error, "Principal-angle attitude error (deg, log scale).", lambda r: True),
    "reference_vs_actual": (_lazy(_TRK, "plot_reference_vs_actual"), "Tracking: 3-2-1 Euler angles of the body "
                            "and of the reference (deg).", _tracking),
    "pointing_error": (_lazy(_TRK, "plot_pointing_error"), "Tracking: pointing error |σ_BR| and its Euler angles "
                       "against the final target (deg, log scale).", _tracking),
    "modal_energy": (_lazy(_TRK, "plot_modal_energy"), "Tracking: modal energy during and after the slew (J, log "
                     "scale).", _slewing),
    "estimation_errors": (_lazy(_NAV, "plot_estimation_errors"), "Navigation: knowledge error per axis (arcsec) "
                          "and the first mode's estimation error, with the filters' ±3σ.", _navigated),
    "pointing_spectrum": (_pointing_spectrum, "Navigation: power spectral density of the pointing error over the "
                          "hold phase (arcsec²/Hz).", _navigated),
    "torques": (F.plot_torques, "Commanded u_c and delivered u body torques (N m) with the body-axis limit and, "
                "from the fault's onset, the delivered authority.", lambda r: _logged(r.u_delivered)),
    "delivered_vs_commanded": (F.plot_delivered_vs_commanded, "Faults: delivered body torque against the fault "
                               "model's prediction (N m).", lambda r: _faulty(r) and _logged(r.u_delivered)),
    "disturbance_authority": (F.plot_disturbance_authority, "External torque against the delivered authority "
                              "per axis (N m).", lambda r: r.scenario.disturbance.kind != "none"),
    "momentum": (F.plot_momentum, "Body-axis angular momentum (N m s): wheels G h_w and hub + appendages.",
                 lambda r: True),
    "wheel_speeds": (F.plot_wheel_speeds, "Wheel speeds relative to the hub Ω_i (rad/s).",
                     lambda r: r.Omega.shape[1] > 0),
    "wheel_momentum": (_lazy(_MOM, "plot_wheel_momentum"), "Momentum: wheel momentum per wheel and its norm "
                       "against the capacity I_w Ω_max (N m s).", _momentum),
    "wheel_speed_limits": (_lazy(_MOM, "plot_wheel_speed_limits"), "Momentum: wheel speeds against Ω_max and, "
                           "for DC motors, the voltages against e_max.", _momentum),
    "dumping": (_lazy(_MOM, "plot_dumping"), "Momentum: magnetorquer dipole, torque and field.",
                lambda r: r.scenario.magnetorquers.enabled and _logged(r.m_mtb)),
    "environment_torques": (_lazy(_MOM, "plot_environment_torques"), "Environment torque (gravity gradient + "
                            "residual dipole) and the disturbance (N m).", _environment),
    "imbalance_jitter": (_lazy(_MOM, "plot_imbalance_jitter"), "Jitter: wheel-imbalance torque and pointing "
                         "error (arcsec).", _jitter),
    "modal_displacements": (F.plot_modal_displacements, "Modal coordinates η_j (kg^1/2 m).",
                            lambda r: r.eta.shape[1] > 0),
    "piezo_inputs": (F.plot_piezo_inputs, "Piezoelectric inputs u_p (paper units).", _has_piezo),
    "mrps": (F.plot_mrps, "Modified Rodrigues parameters σ_BN (–).", lambda r: True),
    "qp_stats": (F.plot_qp_stats, "Per-MPC-step QP record: iterations, active set, branch, solve time.", _has_mpc),
    "lyapunov": (F.plot_lyapunov, "Lyapunov function V(z) at each MPC step (log scale).",
                 lambda r: _has_mpc(r) and "V" in r.mpc),
}


@F._styled
def plot_overview(result, ax=None, **style):
    """Attitude error (deg, log), delivered body torque (N m), wheel momentum G h_w (N m s) and η_j; the run's
    fault and FDIR events (:attr:`flexsat.sim.SimResult.events`) as vertical lines on the attitude error.

    ``ax``: ``None`` or 2 x 2 axes. ``style`` as for every plot of :mod:`flexsat.report.figures`.
    """
    by_axis = style.get("label") is None and style.get("color") is None  # one run: a colour per axis / mode
    st = F._style(style)
    if ax is None:
        import matplotlib
        from matplotlib.figure import Figure

        with matplotlib.rc_context(F.RC):
            fig = Figure(figsize=(8.0, 5.2), layout="constrained")
            axes = fig.subplots(2, 2, sharex=True, squeeze=False)
    else:
        axes = np.asarray(ax, dtype=object)
        if axes.size != 4:
            raise ValueError(f"ax must hold 4 axes (2 x 2), got {axes.size}")
        axes = axes.reshape(2, 2)
        fig = axes.flat[0].figure
    lab = st["label"]
    kw = F._line_kw(st)
    t = result.t
    a = axes[0, 0]
    a.semilogy(t, np.maximum(result.att_error_deg, 1e-8), label=lab, **kw)
    a.axhline(0.1, color="0.45", linestyle="--", linewidth=0.8, label="0.1° band")
    a.set_ylabel("attitude error (deg)")
    wheels = result.h_w @ np.asarray(result.scenario.wheels.axes, float).T
    for (a, y, ylab) in ((axes[0, 1], result.u_delivered, "delivered torque u (N m)"),
                         (axes[1, 0], wheels, "wheel momentum G h_w (N m s)")):
        for i in range(3):
            c = F.PALETTE[i][0] if by_axis else kw["color"]
            a.plot(t, y[:, i], **dict(kw, color=c, linestyle=("-", "--", ":")[i]),
                   label=f"axis {i + 1}" if lab is None else f"{lab}, axis {i + 1}")
        a.set_ylabel(ylab)
    a = axes[1, 1]
    nm = result.eta.shape[1]
    for j in range(nm):
        c = F.PALETTE[j % len(F.PALETTE)][0] if by_axis else kw["color"]
        a.plot(t, result.eta[:, j], **dict(kw, color=c, linestyle=("-", "--", ":", "-.")[j % 4]),
               label=f"mode {j + 1}" if lab is None else f"{lab}, mode {j + 1}")
    if not nm:
        a.text(0.5, 0.5, "no flexible modes", transform=a.transAxes, ha="center")
    a.set_ylabel("modal coordinate η (kg$^{1/2}$ m)")
    # fault and FDIR events (docs/fdir.md): a vertical line each on the attitude error, named once
    _EV_STYLE = {"onset": ("0.2", ":"), "end": ("0.2", ":"), "detection": ("C3", "--"), "isolation": ("C3", "--"),
                 "reconfiguration": ("C2", "-."), "no_spare": ("C1", "-."), "exclusion": ("C2", "-."),
                 "readmission": ("C0", ":")}
    seen = set()
    for e in getattr(result, "events", None) or ():
        col, ls = _EV_STYLE.get(e["event"], ("0.4", ":"))
        name = f"{e['event']} ({e['unit'] if 'unit' in e else 'wheel ' + str(e['wheel'])})"
        key = (e["t"], col)
        if key in seen:
            continue
        seen.add(key)
        axes[0, 0].axvline(e["t"], color=col, linestyle=ls, linewidth=0.9, label=name)
    t_end = float(t[-1]) if len(t) else float(result.scenario.sim.t_final)
    for a in axes.flat:
        a.set_xlim(0.0, t_end or 1.0)
        a.grid(True, alpha=F.RC["grid.alpha"], linewidth=F.RC["grid.linewidth"])
    for a in axes[-1, :]:
        a.set_xlabel("time t (s)")
    F.figure_legend(fig)
    return fig, axes


def plot(result, which: str = "overview", ax=None, **style):
    """``(fig, axes)`` of the standard figure ``which`` (a key of :data:`FIGURES`) of one run."""
    if which not in FIGURES:
        raise ValueError(f"unknown figure {which!r} (one of {', '.join(FIGURES)})")
    fn = FIGURES[which][0] or plot_overview
    return fn(result, ax, **style)


def standard_figures(result, *, names: Sequence[str] | None = None) -> list[tuple[str, object, str]]:
    """``(name, Figure, caption)`` of every standard figure that applies to the run (or of ``names``)."""
    out = []
    for name in names or FIGURES:
        fn, caption, applies = FIGURES[name]
        if names is None and not applies(result):
            continue
        fig, _ = plot(result, name)
        title = f"{result.scenario.name} ({result.scenario.controller.kind}): {name.replace('_', ' ')}"
        fig.suptitle(title, fontsize=10)
        out.append((name, fig, caption))
    return out


# --------------------------------------------------------------------------------------- html
def _e(s) -> str:
    return html.escape(str(s), quote=True)


def _fmt(v: float, settling: bool = False) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "n/a"
    if math.isinf(v):
        return "not settled" if settling else "inf"
    return f"{v:.4g}"


def _with_unit(v: float, unit: str, settling: bool = False) -> str:
    """``"1.23 s"``; ``"n/a"`` and ``"not settled"`` without a unit."""
    txt = _fmt(v, settling)
    return txt if txt in ("n/a", "not settled", "inf") or not unit else f"{txt} {unit}"


def _summary_rows(result, metrics: dict | None) -> list[tuple[str, str]]:
    """The one-run summary, each line derived from the run itself: its reference, fault onset, wheel layout and
    navigation mode."""
    if metrics is None:
        from flexsat.metrics import run_metrics

        metrics = run_metrics(result)
    scn = result.scenario
    t = np.asarray(result.t)
    dur = float(t[-1]) if t.size else 0.0
    nan = math.nan
    w = scn.wheels
    rows = [("scenario", str(scn.name)), ("controller", str(scn.controller.kind)),
            ("status", result.status + (f": {result.message}" if result.message else "")),
            ("simulated", f"{dur:g} s of {scn.sim.t_final:g} s"),
            ("reference", _reference_text(scn)),
            ("wheels", f"{np.shape(w.axes)[1]} wheels, {w.layout} layout, {w.actuator}"),
            ("navigation", "truth state" if scn.navigation.mode == "truth" else "on estimates (MEKF + modal filter)")]
    if _faulty(result):
        e = ", ".join(f"{x:g}" for x in np.asarray(scn.faults.effectiveness))
        rows.append(("faults", f"from t_f = {scn.faults.onset:g} s: effectiveness [{e}]"))
    rows += [("final attitude error", _with_unit(float(result.att_error_deg[-1]) if t.size else nan, "deg")),
             ("settling time, 0.1° band", _with_unit(metrics.get("settle_time", nan), "s", True)),
             ("settling ÷ per-axis reference time", _with_unit(metrics.get("settle_over_bound", nan), "", True)),
             ("rise time (90 % to 10 % of the initial error)", _with_unit(metrics.get("rise_time", nan), "s")),
             ("overshoot", _with_unit(metrics.get("overshoot_pct", nan), "%")),
             ("peak delivered torque", _with_unit(metrics.get("peak_torque", nan), "N m")),
             ("peak body rate", _with_unit(metrics.get("peak_rate_deg_s", nan), "deg/s"))]
    if "track_settle_time" in metrics:
        rows += [("tracking: peak error during the slew", _with_unit(metrics["track_peak_error_slew_deg"], "deg")),
                 ("tracking: settled on the final target", _with_unit(metrics["track_settle_time"], "s", True))]
    if "ape_p95_arcsec" in metrics:
        rows += [("hold phase from", _with_unit(metrics["hold_from_s"], "s")),
                 ("APE / RPE / knowledge, p95", f"{_fmt(metrics['ape_p95_arcsec'])} / "
                  f"{_fmt(metrics['rpe_p95_arcsec'])} / {_fmt(metrics['knowledge_p95_arcsec'])} arcsec")]
    if "hold_error_p95_arcsec" in metrics:
        rows.append(("hold error p95 (jitter)", _with_unit(metrics["hold_error_p95_arcsec"], "arcsec")))
    rows.append(("wall time", f"{result.wall_time:.3g} s"))
    return rows


def _reference_text(scn) -> str:
    r = scn.reference
    if r.kind == "regulate":
        return "regulate to the origin"
    from flexsat.metrics import reference_target
    from flexsat.attitude import mrp_principal_angle

    ang = math.degrees(float(mrp_principal_angle(reference_target(scn))))
    extra = f", from t = {r.t_start:g} s" if r.kind == "slew" and r.t_start > 0 else ""
    return f"{r.kind} (target {ang:.4g}° from the identity{extra})"


def summary_html(result, metrics: dict | None = None) -> str:
    """A short HTML table of one run: status, duration, final error, settling (``SimResult._repr_html_``)."""
    body = "".join(f"<tr><th style='text-align:left'>{_e(k)}</th><td style='text-align:left'>{_e(v)}</td></tr>"
                   for k, v in _summary_rows(result, metrics))
    return f"<table class='flexsat-result'><caption>flexsat SimResult</caption><tbody>{body}</tbody></table>"


def run_report_html(result, figures: Sequence[tuple[str, bytes, str]], *, metrics: dict | None = None,
                    provenance: dict | None = None) -> str:
    """The one-run report: summary, every metric, the figures (PNG bytes, embedded), provenance."""
    from flexsat.metrics import metric_unit
    from flexsat.report.html import _CSS, png_data_uri

    if metrics is None:
        from flexsat.metrics import run_metrics

        metrics = run_metrics(result)
    title = f"flexsat: {result.scenario.name} ({result.scenario.controller.kind})"
    parts = ["<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
             '<meta name="viewport" content="width=device-width, initial-scale=1">',
             f"<title>{_e(title)}</title><style>{_CSS}</style></head><body>", f"<h1>{_e(title)}</h1>"]
    if result.scenario.description:
        parts.append(f"<p>{_e(result.scenario.description)}</p>")
    parts.append('<h2 id="summary">Summary</h2><table id="summary-table"><tbody>'
                 + "".join(f"<tr><th class=l>{_e(k)}</th><td class=l>{_e(v)}</td></tr>"
                           for k, v in _summary_rows(result, metrics)) + "</tbody></table>")
    parts.append('<h2 id="metrics">Metrics</h2><p class=note>Definitions: flexsat.metrics (a settling '
                 "time is the last time the signal is outside its band: 0.1° absolute or 2 % of its peak); inf: "
                 "still outside the band at the end; n/a: the run did not succeed.</p>"
                 '<table id="metrics-table"><thead><tr><th class=l>metric</th><th>value</th><th class=l>unit</th>'
                 "</tr></thead><tbody>"
                 + "".join(f"<tr><td class=l><code>{_e(k)}</code></td><td>{_e(_fmt(v))}</td>"
                           f"<td class=l>{_e(metric_unit(k))}</td></tr>"
                           for k, v in metrics.items()) + "</tbody></table>")
    parts.append('<h2 id="figures">Figures</h2>')
    for name, png, caption in figures:
        parts.append(f'<figure id="{_e(name)}"><img src="{png_data_uri(png)}" alt="{_e(name)}">'
                     f"<figcaption><strong>{_e(name)}.png</strong> — {_e(caption)}</figcaption></figure>")
    if provenance is not None:
        parts.append('<h2 id="provenance">Provenance</h2><pre>'
                     + _e(json.dumps(provenance, indent=2, sort_keys=True, allow_nan=True, default=str)) + "</pre>")
    parts.append("</body></html>")
    return "\n".join(parts) + "\n"
