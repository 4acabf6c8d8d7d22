"""Stability margins of the broken loops, the flexible modes' margins, the closed-loop poles and the rules
(docs/analysis.md §2).

For each broken loop ``L`` (:func:`flexsat.analysis.loops.broken_loop`): python-control's
``stability_margins(L)`` (the smallest gain and phase margins over every crossing, the values
:class:`LoopMargins` ``gm_db``, ``pm_deg`` report) and its ``returnall`` lists split by frequency:

* rigid-body margins: the crossings below ``0.5 omega_f1`` (the first flexible mode; all crossings without
  modes): the gain margin ``rigid_gm_db`` (infinite without a phase crossing there) and the phase margin
  ``rigid_pm_deg``;
* each mode ``k`` (band ``[0.7, 1.3] omega_k``): the peak ``|L|`` in the band. Below 1 the mode is
  *gain-stabilised* with the margin ``-20 log10 max|L|`` dB; above 1 it is *phase-stabilised* and its margin is
  the smallest distance of ``arg L`` to -180 deg over the band's points with ``|L| >= 1`` and its gain crossings
  (the phase a delay or a model error may add before the mode's loop encircles -1).

Rules (``[analysis]``): every loop's rigid-body gain margin ``>= gain_margin_db`` and phase margin
``>= phase_margin_deg``; every mode gain-stabilised by ``>= mode_gain_margin_db``, or (``mode_policy =
"gain_or_phase"``) phase-stabilised with ``>= phase_margin_deg``; and the closed loop stable.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from flexsat.analysis.linear import LinearModel, require_control
from flexsat.analysis.loops import LoopSystem, broken_loop, closed_loop

__all__ = ["crossings", "LoopMargins", "ModeMargin", "Pole", "AnalysisResult", "loop_margins", "closed_loop_poles",
           "analyze",
           "frequency_grid"]


@dataclass(frozen=True)
class ModeMargin:
    """One flexible mode in one broken loop: ``stabilised`` is ``"gain"`` or ``"phase"``, ``margin`` in dB
    (gain) or deg (phase), ``peak_db`` the largest ``|L|`` in the mode's band, at ``omega`` rad/s."""

    mode: int
    omega_f: float
    stabilised: str
    margin: float
    peak_db: float
    omega: float


@dataclass(frozen=True)
class LoopMargins:
    """The margins of one broken loop (module docstring). Frequencies in rad/s, ``inf`` where no crossing."""

    name: str
    where: str
    channel: int
    gm_db: float
    pm_deg: float
    sm: float
    w_gm: float
    w_pm: float
    rigid_gm_db: float
    rigid_pm_deg: float
    w_rigid_pm: float
    modes: tuple = ()
    loop: LinearModel | None = None


@dataclass(frozen=True)
class Pole:
    """A closed-loop pole: ``z`` (discrete), its continuous equivalent ``s = log(z) / dt``, natural frequency
    ``omega_n`` (rad/s), damping ratio ``zeta``, and ``mode`` the structural mode it is nearest to (-1: rigid /
    controller)."""

    z: complex
    s: complex
    omega_n: float
    zeta: float
    mode: int


@dataclass
class AnalysisResult:
    """Everything ``flexsat analyze`` reports: the loops, the poles, the rules and whether they pass."""

    kind: str
    dt: float
    loops: list
    poles: list
    modes: np.ndarray
    rules: dict
    checks: list = field(default_factory=list)  # (what, value, rule, passed)
    note: str = ""

    @property
    def passed(self) -> bool:
        return all(c[3] for c in self.checks)


def _db(x):
    with np.errstate(divide="ignore"):
        return 20.0 * np.log10(x)


#: Lowest frequency of the analysis grid, rad/s.
OMEGA_MIN = 1e-4
#: Points of the log-spaced analysis grid; each mode's band ``[0.7, 1.3] omega_k`` gets ``MODE_POINTS`` more.
GRID_POINTS = 4000
MODE_POINTS = 1500


def frequency_grid(dt: float, modes: np.ndarray, omega_max: float = 0.0, points: int | None = None) -> np.ndarray:
    """The frequency grid of the margins (rad/s): ``GRID_POINTS`` log-spaced from :data:`OMEGA_MIN` to the
    Nyquist frequency ``pi / dt`` (or ``omega_max`` when smaller and > 0), refined with ``MODE_POINTS`` in each
    mode's band. python-control's ``stability_margins`` runs on the loop's frequency response on this grid (an
    ``FRD``): its polynomial method is ill-conditioned for the 20 to 40 states of a flexible loop with a
    rigid-body double integrator (it warns and falls back to a coarse grid)."""
    top = 0.9999 * np.pi / dt if dt > 0 else 1e3
    if omega_max > 0.0:
        top = min(top, omega_max)
    n = GRID_POINTS if points is None else int(points)
    parts = [np.logspace(np.log10(OMEGA_MIN), np.log10(top), n)]
    for w in modes:
        if 0.7 * w < top:
            parts.append(np.linspace(0.7 * w, min(1.3 * w, top), max(MODE_POINTS * n // GRID_POINTS, 50)))
    return np.unique(np.concatenate(parts))


def crossings(w: np.ndarray, H: np.ndarray) -> tuple:
    """Every crossing of a loop's frequency response on the grid ``w``: ``(w_gain, gm_db, w_phase, pm_deg)``:
    the phase crossings (``Im L = 0``, ``Re L < 0``) with the gain margin ``-20 log10 |L|`` there, and the gain
    crossings (``|L| = 1``) with the phase margin ``180 + arg L`` wrapped to ``[0, 180]`` as a distance to the
    critical phase (a phase-stabilised mode crossing at ``arg L = 13 deg`` has 167 deg). Linear interpolation
    between grid points."""
    wg, gmv, wp, pmv = [], [], [], []
    im, mag = H.imag, np.abs(H)
    lm = np.log(np.maximum(mag, 1e-300))
    for i in range(w.size - 1):
        if im[i] == 0.0 or im[i] * im[i + 1] < 0.0:
            f = 0.0 if im[i] == 0.0 else im[i] / (im[i] - im[i + 1])
            re = H[i].real + f * (H[i + 1].real - H[i].real)
            if re < 0.0:
                wg.append(w[i] + f * (w[i + 1] - w[i]))
                gmv.append(-20.0 * np.log10(abs(re)))
        if lm[i] * lm[i + 1] < 0.0 or lm[i] == 0.0:
            f = 0.0 if lm[i] == 0.0 else lm[i] / (lm[i] - lm[i + 1])
            h = H[i] + f * (H[i + 1] - H[i])
            wp.append(w[i] + f * (w[i + 1] - w[i]))
            pmv.append(180.0 - abs(np.degrees(np.angle(h))))
    return np.array(wg), np.array(gmv), np.array(wp), np.array(pmv)


def loop_margins(L: LinearModel, modes: np.ndarray, *, use_control: bool = True,
                 points: int | None = None) -> LoopMargins:
    """:class:`LoopMargins` of one broken loop (module docstring)."""
    grid = frequency_grid(L.dt, modes, points=points)
    H = L.frequency_response(grid)[:, 0, 0]
    wgs, gms, wps, pms = crossings(grid, H)
    if use_control:  # the reported overall margins are python-control's, on the loop's FRD over the grid
        ct = require_control()
        gm, pm, sm, wg, wp, ws = ct.stability_margins(ct.frd(L.to_control(), grid))
    else:  # NumPy only (the tuning's search): the same quantities from the crossings
        gm = float(10.0 ** (-np.min(gms) / 20.0)) if gms.size else np.inf
        k = int(np.argmin(pms)) if pms.size else -1
        pm, wp = (float(pms[k]), float(wps[k])) if k >= 0 else (np.inf, np.nan)
        wg = float(wgs[int(np.argmin(gms))]) if gms.size else np.nan
        sm = float(np.min(np.abs(1.0 + H)))
    wf1 = float(np.min(modes)) if modes.size else np.inf
    lo = 0.5 * wf1
    rg = gms[wgs < lo]
    rp = pms[wps < lo]
    rw = wps[wps < lo]
    rigid_gm = float(np.min(rg)) if rg.size else np.inf
    if rp.size:
        k = int(np.argmin(rp))
        rigid_pm, w_rpm = float(rp[k]), float(rw[k])
    else:
        rigid_pm, w_rpm = np.inf, np.nan
    mm = []
    for k, w in enumerate(modes):
        band = (grid >= 0.7 * w) & (grid <= 1.3 * w)
        if not np.any(band):
            continue  # above the grid (the Nyquist frequency)
        Hb = np.abs(H[band])
        i = int(np.argmax(Hb))
        peak = float(_db(Hb[i]))
        wpk = float(grid[band][i])
        if peak < 0.0:
            mm.append(ModeMargin(k, float(w), "gain", -peak, peak, wpk))
        else:
            # the phase distance to -180 deg wherever |L| >= 1 in the band (at a gain crossing: the phase margin)
            above = Hb >= 1.0
            pmk = float(np.min(180.0 - np.abs(np.degrees(np.angle(H[band][above])))))
            inb = (wps >= 0.7 * w) & (wps <= 1.3 * w)
            if np.any(inb):
                pmk = min(pmk, float(np.min(pms[inb])))
            mm.append(ModeMargin(k, float(w), "phase", pmk, peak, wpk))
    m = L.meta
    return LoopMargins(m["name"], m["where"], m["channel"], float(_db(gm)) if np.isfinite(gm) else np.inf,
                       float(pm), float(sm), float(wg), float(wp), rigid_gm, rigid_pm, w_rpm, tuple(mm), L)


def closed_loop_poles(ls: LoopSystem) -> list:
    """The closed-loop poles (:class:`Pole`) with each one's damping and nearest mode."""
    lam = np.linalg.eigvals(closed_loop(ls)).astype(complex)
    out = []
    for z in lam:
        s = np.log(z) / ls.dt if abs(z) > 0 else complex(-np.inf, 0.0)
        wn = float(abs(s))
        zeta = float(-s.real / wn) if wn > 0 else 1.0
        mode = -1
        for k, w in enumerate(ls.modes):
            if abs(wn - w) < 0.3 * w and abs(s.imag) > 0:
                mode = k
        out.append(Pole(complex(z), complex(s), wn, zeta, mode))
    out.sort(key=lambda p: (p.omega_n, p.s.imag))
    return out


def analyze(ls: LoopSystem, rules, *, use_control: bool = True, points: int | None = None) -> AnalysisResult:
    """Margins of every actuator and sensor break, the closed-loop poles and the rules' checks (``rules`` the
    scenario's :class:`~flexsat.params.AnalysisConfig`). ``use_control = False``: NumPy only (no python-control;
    the overall margins from :func:`crossings`), ``points`` a coarser grid (the tuning's search)."""
    loops = []
    for where, chans in (("input", range(ls.plant.B.shape[1])), ("output", ls.sensor_channels)):
        for c in chans:
            loops.append(loop_margins(broken_loop(ls, where, c), ls.modes, use_control=use_control, points=points))
    poles = closed_loop_poles(ls)
    r = {"gain_margin_db": float(rules.gain_margin_db), "phase_margin_deg": float(rules.phase_margin_deg),
         "mode_gain_margin_db": float(rules.mode_gain_margin_db), "mode_policy": rules.mode_policy}
    res = AnalysisResult(ls.kind, ls.dt, loops, poles, ls.modes, r, note=ls.note)
    rad = max(abs(p.z) for p in poles)
    res.checks.append(("closed loop stable (max |z|)", rad, "< 1", rad < 1.0))
    for lm in loops:
        res.checks.append((f"{lm.name} rigid gain margin (dB)", lm.rigid_gm_db, f">= {r['gain_margin_db']:g}",
                           lm.rigid_gm_db >= r["gain_margin_db"]))
        res.checks.append((f"{lm.name} rigid phase margin (deg)", lm.rigid_pm_deg, f">= {r['phase_margin_deg']:g}",
                           lm.rigid_pm_deg >= r["phase_margin_deg"]))
        for mm in lm.modes:
            if mm.stabilised == "gain":
                res.checks.append((f"{lm.name} mode {mm.mode + 1} gain-stabilised (dB)", mm.margin,
                                   f">= {r['mode_gain_margin_db']:g}", mm.margin >= r["mode_gain_margin_db"]))
            else:
                ok = r["mode_policy"] == "gain_or_phase" and mm.margin >= r["phase_margin_deg"]
                res.checks.append((f"{lm.name} mode {mm.mode + 1} phase-stabilised (deg)", mm.margin,
                                   f">= {r['phase_margin_deg']:g} ({r['mode_policy']})", ok))
    return res
