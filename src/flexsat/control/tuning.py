"""Controller gains derived from the nominal spacecraft (docs/analysis.md §3). Nominal data only.

Rules (each number's origin is kept in :attr:`Tuning.notes`, which ``flexsat tune`` prints as comments):

* authority: ``a_i = tau_axis,i / J_ii`` with ``tau_axis,i = tau_max / max_j |G^+_ji|`` the largest pure torque
  about body axis ``i`` of the minimum-norm allocation (control/allocation.py); the momentum authority bounds the
  cruise rate, ``omega_cr <= 0.5 h_axis,i / J_ii`` (half the wheels' momentum along the axis);
* bandwidth ``omega_c = min(wanted, omega_f1 / mode_separation, 2 zeta sqrt(a_min / (2 theta_s)),
  omega_cr,max 2 zeta / theta_s)``: below the first mode by the separation factor, and slow enough that the cruise
  rate of a saturated slew of ``theta_s = tuning.slew_deg`` (``omega_cr ~ omega_c theta_s / (2 zeta)`` for the PD)
  is braked with half the torque authority within half the slew and held within half the momentum authority;
* PD (Basilisk mrpFeedback gains, per axis): ``K_i = 4 J_ii omega_c^2`` (``sigma ~ theta / 4``),
  ``P_i = 2 zeta omega_c J_ii``;
* LQR: the weights of :func:`flexsat.control.standard.lqr_weights` at ``omega_c`` with
  ``q_omega = max(4 zeta^2 - 2, 0)`` (the damping ratio of an LQR double integrator with that rate weight) and
  ``q_modes`` raised by bisection until every mode's closed-loop damping ratio of the design model reaches
  ``tuning.modal_damping``;
* hybrid: :func:`hybrid_tuning` (the feedback-linearised loop ``y_ddot = v`` does not depend on the inertia: its
  settings follow ``omega_c``; the MPC weights by bisection on the small-signal loop, checked against the
  scenario's ``[analysis]`` rules on the lifted loop of :func:`flexsat.analysis.loops.hybrid_loop`).

The hybrid's rule reads the analysis floor (:mod:`flexsat.analysis`, imported inside the function): the one
upward import of this module, so that the tuned weights are the ones the margins accept.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from flexsat.control.allocation import pseudo_inverse
from flexsat.params import wheel_momentum_capacity

__all__ = ["Authority", "Tuning", "authority", "bandwidth", "pd_tuning", "hybrid_tuning", "tuned_sections",
           "tuned_scenario"]


@dataclass(frozen=True)
class Authority:
    """Per-axis torque and momentum authority of the nominal wheels and the rigid inertia."""

    J_diag: np.ndarray  # (3,) kg m^2, nominal J_s diagonal
    tau_axis: np.ndarray  # (3,) N m
    h_axis: np.ndarray  # (3,) N m s (inf without a speed limit)
    accel: np.ndarray  # (3,) rad/s^2
    omega_f1: float  # rad/s (inf without modes)


def authority(scenario) -> Authority:
    """:class:`Authority` of a scenario's nominal ``spacecraft`` and ``wheels`` (module docstring)."""
    J = np.asarray(scenario.spacecraft.J_s, dtype=float)
    Jd = np.diag(J).copy()
    G = np.asarray(scenario.wheels.axes, dtype=float)
    Gp = pseudo_inverse(G)
    amax = np.max(np.abs(Gp), axis=0)  # per body axis
    tau_axis = float(scenario.wheels.tau_max) / amax
    hcap = wheel_momentum_capacity(scenario.wheels)
    h_axis = hcap / amax if np.isfinite(hcap) else np.full(3, np.inf)
    wf = np.asarray(scenario.spacecraft.modes.omega_f, dtype=float)
    return Authority(Jd, tau_axis, h_axis, tau_axis / Jd, float(np.min(wf)) if wf.size else np.inf)


@dataclass
class Tuning:
    """Derived values (``values``: dotted scenario path -> value) and why (``notes``: path -> one line)."""

    omega_c: float
    values: dict = field(default_factory=dict)
    notes: dict = field(default_factory=dict)

    def put(self, path, value, note):
        self.values[path] = value
        self.notes[path] = note


def bandwidth(scenario) -> tuple[float, str]:
    """``(omega_c, which rule bounds it)`` of the module docstring."""
    t = scenario.tuning
    au = authority(scenario)
    zeta = float(t.damping)
    theta = np.deg2rad(float(t.slew_deg))
    a_min = float(np.min(au.accel))
    cands = [(au.omega_f1 / float(t.mode_separation), f"first mode {au.omega_f1:.4g} rad/s / separation "
                                                       f"{t.mode_separation:g}"),
             (2.0 * zeta * np.sqrt(a_min / (2.0 * theta)), f"torque authority {a_min:.3g} rad/s^2 braking a "
                                                            f"{t.slew_deg:g} deg slew")]
    w_cr = float(np.min(0.5 * au.h_axis / au.J_diag))
    if np.isfinite(w_cr):
        cands.append((w_cr * 2.0 * zeta / theta, f"momentum authority (cruise rate {w_cr:.3g} rad/s)"))
    if t.bandwidth > 0.0:
        cands.append((float(t.bandwidth), "tuning.bandwidth"))
    w, why = min(cands, key=lambda c: c[0])
    return float(w), why


def pd_tuning(scenario) -> Tuning:
    """PD gains (module docstring)."""
    w, why = bandwidth(scenario)
    au = authority(scenario)
    z = float(scenario.tuning.damping)
    tu = Tuning(w)
    tu.put("standard.K", 4.0 * au.J_diag * w * w, f"4 J_ii omega_c^2, omega_c = {w:.4g} rad/s ({why})")
    tu.put("standard.P", 2.0 * z * w * au.J_diag, f"2 zeta omega_c J_ii, zeta = {z:g}")
    return tu


def hybrid_tuning(scenario) -> Tuning:
    """The hybrid's settings from the spacecraft (docs/analysis.md §4), at the bandwidth of :func:`bandwidth`.

    The feedback-linearised error ``y_ddot = v`` (y = sigma_BR) does not depend on the inertia, so the settings
    follow ``omega_c``: the auxiliary law (the Lyapunov row's ``v_aux = -K_e e - K_edot e_dot``) ``K_e =
    omega_c^2``, ``K_edot = 2 zeta omega_c``; the ESO bandwidths ``omega_o1 = 3 omega_c`` and ``omega_o2 =
    min(10 omega_o1, omega_f1 / 2, 0.2 / dt_c)`` (at least ``1.5 omega_o1``); the torque-rate limit ``du_max =
    tau_axis,min t_s / 1 s``; the MPC weights ``Q`` (``R`` kept) from :func:`_mpc_weights` with the first fast-pair
    factor of :data:`MPC_FAST_FACTORS` whose lifted loop meets the scenario's ``[analysis]`` rules."""
    from flexsat.control.eso import bandwidth_gains

    w, why = bandwidth(scenario)
    au = authority(scenario)
    c = scenario.controller
    z = float(scenario.tuning.damping)
    R = np.asarray(c.R, dtype=float)
    r = float(np.mean(R))
    tu = Tuning(w)
    tu.put("controller.K_e", w * w, "omega_c^2 (auxiliary law at the bandwidth)")
    tu.put("controller.K_edot", 2.0 * z * w, f"2 zeta omega_c, zeta = {z:g}")
    wo1 = 3.0 * w
    wo2 = min(10.0 * wo1, au.omega_f1 / 2.0, 0.2 / float(c.dt_c))
    wo2 = max(wo2, 1.5 * wo1)
    tu.put("controller.beta", np.asarray(bandwidth_gains(wo1, wo2), dtype=float),
           f"ESO bandwidths {wo1:.4g} rad/s (3 omega_c) and {wo2:.4g} rad/s (min(10 x, omega_f1 / 2, 0.2 / dt_c))")
    tu.put("controller.du_max", float(np.min(au.tau_axis)) * float(c.t_s) / 1.0,
           f"tau_axis,min t_s / 1 s: the full authority {np.min(au.tau_axis):.3g} N m in one second")
    # the MPC weights: the first fast-pair factor whose loop meets the scenario's [analysis] rules
    from dataclasses import replace

    from flexsat.analysis.loops import hybrid_loop
    from flexsat.analysis.margins import analyze

    base = replace(scenario, tuning=replace(scenario.tuning, mode="manual"),
                   controller=replace(c, **{k.split(".", 1)[1]: v for k, v in tu.values.items()}))
    best = None
    for fac in MPC_FAST_FACTORS:
        qe, qd, w_got = _mpc_weights(c, w, z, r, fast=fac)
        cand = replace(base, controller=replace(base.controller, Q=np.array([qe] * 3 + [qd] * 3)))
        res = analyze(hybrid_loop(cand), scenario.analysis, use_control=False, points=SEARCH_POINTS)
        score = sum(ch[3] for ch in res.checks)
        if best is None or score > best[0]:
            best = (score, len(res.checks), fac, qe, qd, w_got)
        if res.passed:
            break
    score, total, fac, qe, qd, w_got = best
    verdict = "meets the [analysis] rules" if score == total else f"the best found: {score} of {total} checks hold"
    tu.put("controller.Q", np.array([qe] * 3 + [qd] * 3),
           f"bisection on the unconstrained MPC loop (small_signal_loop, no ESO, R kept): slow pole at omega_c = "
           f"{w:.4g} rad/s ({why}; got {w_got:.4g}), fast pair at {fac:g} omega_c, the first of "
           f"{', '.join(f'{f:g}' for f in MPC_FAST_FACTORS)} whose lifted loop {verdict}")
    return tu


def _mpc_poles(config) -> tuple[float, float]:
    """``(slowest, fastest)`` natural frequencies (rad/s) of the hybrid's rigid small-signal loop at ``b = 1``
    without the ESO (:func:`flexsat.control.hybrid.small_signal_loop`); NaN when it is unstable."""
    from dataclasses import replace

    from flexsat.control.hybrid import small_signal_loop

    lam = np.linalg.eigvals(small_signal_loop(replace(config, eso=False), 1.0)).astype(complex)
    if np.max(np.abs(lam)) >= 1.0:
        return np.nan, np.nan
    lam = lam[np.abs(lam) > 1e-12]
    wn = np.abs(np.log(lam) / float(config.t_s))
    return float(np.min(wn)), float(np.max(wn))


#: The hybrid's tuned MPC puts its fast pole pair at one of these multiples of the bandwidth (its slow real pole at
#: it): the first whose lifted loop (flexsat.analysis.loops.hybrid_loop) meets the scenario's [analysis] rules.
MPC_FAST_FACTORS = (12.0, 8.0, 16.0, 24.0, 33.0, 48.0)
#: Log-spaced points of the frequency grid of that search (flexsat.analysis.margins.frequency_grid).
SEARCH_POINTS = 1000


def _mpc_weights(config, w: float, zeta: float, r: float, fast: float = 12.0) -> tuple[float, float, float]:
    """``(Q_e, Q_edot, omega_slow)``: MPC weights whose unconstrained loop (horizon ``N_p t_s``, often much shorter
    than ``1 / omega_c``) has its slow real pole at ``w`` and its fast pair at ``fast w``: with a short
    horizon the slow pole follows ``Q_e / Q_edot`` (the surface ``e + (Q_edot / Q_e) e_dot = 0``) and the pair the
    overall scale. Two nested bisections on the small-signal loop."""
    from dataclasses import replace

    def poles(alpha, ratio):
        return _mpc_poles(replace(config, Q=np.array([alpha] * 3 + [alpha * ratio] * 3), R=np.full(3, r)))

    def alpha_for(ratio):
        lo, hi = 1e-9 * r, 1e9 * r
        for _ in range(80):
            mid = np.sqrt(lo * hi)
            f = poles(mid, ratio)[1]
            if not f >= fast * w:  # too slow, or unstable (tiny weights): raise the scale
                lo = mid
            else:
                hi = mid
            if hi / lo < 1.0 + 1e-4:
                break
        return hi

    lo, hi = 1e-3 / w, 1e3 / w  # ratio Q_edot / Q_e, s^2-ish
    for _ in range(60):
        mid = np.sqrt(lo * hi)
        sl = poles(alpha_for(mid), mid)[0]
        if not sl <= w:  # too fast: more rate weight
            lo = mid
        else:
            hi = mid
        if hi / lo < 1.0 + 1e-3:
            break
    a = alpha_for(hi)
    return float(a), float(a * hi), poles(a, hi)[0]


def tuned_sections(scenario, kind: str | None = None) -> Tuning:
    """The tuning of ``kind`` (default ``scenario.controller.kind``): pd, lqr or hybrid."""
    kind = kind or scenario.controller.kind
    if kind == "pd":
        return pd_tuning(scenario)
    if kind == "lqr":
        from flexsat.control.standard import lqr_tuning

        return lqr_tuning(scenario)
    if kind == "hybrid":
        return hybrid_tuning(scenario)
    from flexsat.params import ParameterError

    raise ParameterError("controller.kind", f"no tuning rule for kind {kind!r} (pd, lqr, hybrid)")


#: The hybrid tunings of this process, keyed on the pickled nominal sections they read (:func:`tuned_scenario`).
_TUNED: dict = {}


def tuned_scenario(scenario):
    """``scenario`` with the hybrid's ``[controller]`` settings replaced by :func:`hybrid_tuning` when
    ``tuning.mode = "spacecraft"`` and ``controller.kind = "hybrid"``; otherwise ``scenario`` itself (the paper's
    scenarios keep their printed gains: their ``tuning.mode`` is the default ``auto``)."""
    if scenario.tuning.mode != "spacecraft" or scenario.controller.kind != "hybrid":
        return scenario
    import pickle
    from dataclasses import replace

    key = pickle.dumps((scenario.spacecraft, scenario.wheels, scenario.piezo, scenario.controller, scenario.tuning,
                        scenario.analysis))
    tu = _TUNED.get(key)
    if tu is None:  # a campaign builds one controller per run from the same nominal data: tune once per process
        tu = _TUNED[key] = hybrid_tuning(scenario)
    upd = {k.split(".", 1)[1]: v for k, v in tu.values.items()}
    return replace(scenario, controller=replace(scenario.controller, **upd))
