"""Reproduce the paper's Tables 2-4 and Figs. 4-22 (plus extras) in memory.

:func:`reproduce` runs every scenario the tables need (:func:`plan_runs`), computes
their metrics, and returns a :class:`Reproduction` holding the tables
(:class:`~flexsat.report.tables.ReproTable`), the figures (matplotlib
``Figure`` objects with captions), a momentum-ledger summary and the provenance
record. It writes nothing: :mod:`flexsat.cli.reproduce_cmd` renders and saves.

Which run feeds which row (docs/deviations.md, R1):

========================  =========================================================
Table 2 "No fault"        ``S1``   (no fault, A_d = 0.1, J_true = 1.3 J, ESO on)
Table 2 "Fault"           ``S2``   (E_f = diag(0.6, 0.5, 0.4), otherwise as S1)
Table 2 paper-literal     ``S3a``  (faults and A_d = 2: loss of attitude, not reproducible)
Table 3 "Without ESO"     ``S2_eso_off`` (S2 with ``controller.eso = false``)
Table 3 "With ESO"        ``S2``
Table 4 "This paper"      ``S4``   (J17/delta17 plant, faults, A_d = 0.1, hybrid)
Table 4 "ref[17]"         ``S4_baseline`` (S4 with ``controller.kind = "baseline"``)
extra figures             ``S0`` (wheels return to zero), ``S3b`` (momentum ledger)
========================  =========================================================

Runs are independent and deterministic; with ``jobs > 1`` they run in a small
process pool (results are collected by key, so the output does not depend on
the completion order).
"""

from __future__ import annotations

import hashlib
import logging
import platform
import sys
import time
from dataclasses import dataclass, field, replace
from datetime import datetime, timezone
from typing import Callable, Mapping, Sequence

import numpy as np

from flexsat.params import Scenario
from flexsat.report import figures as F
from flexsat.report import tables as T

__all__ = [
    "QUICK_T_FINAL",
    "RunSpec",
    "FigureItem",
    "Reproduction",
    "plan_runs",
    "run_scenarios",
    "build_tables",
    "build_figures",
    "momentum_summary",
    "reproduce",
]

log = logging.getLogger(__name__)
#: One INFO line per phase (simulations, tables, figures); the CLI shows it at the default verbosity.
phase_log = logging.getLogger("flexsat.phase")

#: Simulated duration of ``--quick`` runs, s. The same window as the full runs (docs/model.md §8): quick mode
#: lowers the fidelity (ideal actuator, 10 ms steps), not the window, so that the 2 %-of-peak settling
#: times stay comparable with the full run and finite for every reproducible row (each run costs ~1 s).
QUICK_T_FINAL = 100.0


@dataclass(frozen=True)
class RunSpec:
    """One closed-loop run of the reproduction.

    key : run name used in tables, figures and provenance (``"S2_eso_off"``).
    scenario : the complete scenario that is simulated.
    label : legend text of the run.
    purpose : what the run is for (one line, shown in the report).
    """

    key: str
    scenario: Scenario
    label: str
    purpose: str


@dataclass(frozen=True)
class FigureItem:
    """A figure of the report: ``name`` is the file stem (``fig04_euler_angles``)."""

    name: str
    figure: object
    caption: str
    group: str
    paper_caption: str = ""


@dataclass
class Reproduction:
    """Everything :func:`reproduce` made, in memory.

    Attributes
    ----------
    runs : key -> :class:`RunSpec`.   results : key -> :class:`flexsat.sim.SimResult`.
    metrics : key -> :class:`flexsat.metrics.Metrics`.
    tables : ``"table2"``/``"table3"``/``"table4"`` -> :class:`~flexsat.report.tables.ReproTable`.
    momentum : rows of :func:`momentum_summary`.
    figures : the paper's figures then the extras, in report order.
    provenance : JSON-ready provenance record.   quick : quick mode.
    """

    runs: dict
    results: dict
    metrics: dict
    tables: dict
    momentum: list
    figures: list = field(default_factory=list)
    provenance: dict = field(default_factory=dict)
    quick: bool = False


# ------------------------------------------------------------------------------------ plan
def _quick(scn: Scenario, t_final: float) -> Scenario:
    """The ``--quick`` variant: ideal actuator, RK4 at 10 ms (docs/model.md §8), ``t_final`` (default the full 100 s)."""
    return replace(
        scn,
        wheels=replace(scn.wheels, actuator="ideal"),
        sim=replace(scn.sim, dt=0.01, t_final=t_final, dt_log=max(scn.sim.dt_log, 0.01)),
    )


def _ctrl(scn: Scenario, **changes) -> Scenario:
    return replace(scn, controller=replace(scn.controller, **changes))


def plan_runs(*, quick: bool = False, t_final: float | None = None) -> dict[str, RunSpec]:
    """The runs of the reproduction, built from the built-in scenarios (docs/model.md §9).

    Parameters
    ----------
    quick : ideal actuator at dt = 10 ms and ``t_final = QUICK_T_FINAL`` (CI mode).
    t_final : override the simulated duration of every run, s.
    """
    from flexsat.config import load_builtin

    S = {n: load_builtin(n) for n in ("S0", "S1", "S2", "S3a", "S3b", "S4")}
    hybrid = {n: _ctrl(s, kind="hybrid") for n, s in S.items()}
    specs = [
        RunSpec("S0", hybrid["S0"], "nominal, d = 0 (S0)", "wheels stop by themselves when d = 0 and H_N(0) = 0"),
        RunSpec("S1", _ctrl(hybrid["S1"], eso=True), "no fault (S1)", "Table 2 'No fault'; Figs. 4-10"),
        RunSpec("S2", _ctrl(hybrid["S2"], eso=True), "fault, ESO on (S2)",
                "Table 2 'Fault', Table 3 'With Cascade ESO'; Figs. 4-15"),
        RunSpec("S2_eso_off", _ctrl(hybrid["S2"], eso=False), "fault, ESO off (S2, eso = false)",
                "Table 3 'Without Cascade ESO'; Figs. 11-15"),
        RunSpec("S3a", _ctrl(hybrid["S3a"], eso=True), "paper-literal A_d = 2 with faults (S3a)",
                "Table 2 paper-literal row: loss of attitude (docs/deviations.md §13 #2)"),
        RunSpec("S3b", _ctrl(hybrid["S3b"], eso=True), "A_d = 2, no fault (S3b)",
                "wheel momentum equals the disturbance ledger (docs/deviations.md §13 #1)"),
        RunSpec("S4", hybrid["S4"], "this paper's hybrid (S4)", "Table 4 'Method in this paper'; Figs. 16-22"),
        RunSpec("S4_baseline", _ctrl(S["S4"], kind="baseline"), F.BASELINE_LABEL,
                "Table 4 'Method in ref[17]'; Figs. 16-22"),
    ]
    out = {}
    for sp in specs:
        scn = sp.scenario
        if quick:
            scn = _quick(scn, QUICK_T_FINAL if t_final is None else t_final)
        elif t_final is not None:
            scn = replace(scn, sim=replace(scn.sim, t_final=t_final))
        out[sp.key] = replace(sp, scenario=scn)
    return out


# ------------------------------------------------------------------------------------- run
def _simulate(scn: Scenario):
    from flexsat.config import validate_scenario
    from flexsat.sim import simulate

    validate_scenario(scn)
    return simulate(scn)


def run_scenarios(runs: Mapping[str, RunSpec], *, jobs: int = 1, progress: Callable[[str], None] | None = None,
                  counter: Callable[[int, int], None] | None = None) -> dict:
    """Simulate every run; ``jobs > 1`` uses a process pool (in-memory results, nothing on disk).

    Returns key -> :class:`flexsat.sim.SimResult`, in the order of ``runs``. ``progress`` gets one
    line per finished run, ``counter(done, total)`` the count (a progress bar's callable).
    """
    note = progress or (lambda msg: None)
    count = counter or (lambda done, total: None)
    keys = list(runs)
    # longest first: dc_motor runs dominate; the order does not affect the results
    cost = {k: runs[k].scenario.sim.t_final / runs[k].scenario.sim.dt for k in keys}
    order = sorted(keys, key=lambda k: -cost[k])
    res: dict = {}
    count(0, len(keys))
    if jobs <= 1 or len(keys) == 1:
        for k in order:
            res[k] = _simulate(runs[k].scenario)
            count(len(res), len(keys))
            note(f"ran {k} ({res[k].wall_time:.1f} s)")
    else:
        from flexsat.workers import process_pool

        with process_pool(jobs) as pool:  # workers die with this process, even after kill -9
            fut = {k: pool.submit(_simulate, runs[k].scenario) for k in order}
            for k in order:
                res[k] = fut[k].result()
                count(len(res), len(keys))
                note(f"ran {k} ({res[k].wall_time:.1f} s)")
    return {k: res[k] for k in keys}


# ---------------------------------------------------------------------------------- tables
def build_tables(runs: Mapping[str, RunSpec], results: Mapping, metrics: Mapping) -> dict[str, T.ReproTable]:
    """Tables 2-4 in the paper's rows and columns, with the paper's numbers and the bound beside them."""
    from flexsat.metrics import time_optimal_bound

    def fx(case, key, **kw):
        return T.flexsat_row(case, f"flexsat: {runs[key].label}", key, metrics[key],
                             t_final=runs[key].scenario.sim.t_final, **kw)

    def bnd(case, key):
        return T.bound_row(case, key, time_optimal_bound(runs[key].scenario))

    def trio(table, case, key):
        return [fx(case, key), T.paper_table_row(table, case), bnd(case, key)]

    m3a = metrics["S3a"]
    t3a = runs["S3a"].scenario.sim.t_final
    lit = "Fault, paper-literal A_d = 2 (S3a)"
    s3a_note = (f"not reproducible (docs/deviations.md §13 #2): |d| reaches [4.0, 2.83, 4.0] N m against a faulted authority of "
                f"[3.0, 2.5, 2.0] N m; loss of attitude, error {m3a.final_error_deg:.1f}° at {t3a:g} s")
    t2 = T.ReproTable(
        "table2", "Table 2. Hybrid controller during actuator faults",
        "Paper's Table 2 beside flexsat. Settling: last exit from the 2 %-of-peak band (s); max torque: peak "
        "commanded |u_c,i| (delivered peak in brackets); η in kg^1/2 m. Rows: No fault = S1, Fault = S2 "
        "(both A_d = 0.1, J_true = 1.3 J, ESO on), paper-literal = S3a (A_d = 2 with faults).",
        tuple(trio("table2", "No fault", "S1") + trio("table2", "Fault", "S2")
              + [fx(lit, "S3a", reproducible=False, note=s3a_note), bnd(lit, "S3a")]),
        ("The paper's Fault row was printed for disturbance amplitude 2; at that amplitude the faulted wheels "
         "cannot hold attitude (row S3a). The reproducible Fault row uses A_d = 0.1.",),
    )
    t3 = T.ReproTable(
        "table3", "Table 3. Without vs with the cascade ESO",
        "Paper's Table 3 beside flexsat: S2 (faults, A_d = 0.1, J_true = 1.3 J) with controller.eso = false and "
        "true. Same column definitions as Table 2.",
        tuple(trio("table3", "Without Cascade ESO", "S2_eso_off") + trio("table3", "With Cascade ESO", "S2")),
        ("Without the ESO the nominal MPC + FBL leaves a small offset under the disturbance's constant part "
         "(docs/deviations.md §12 #25); compare the 0.1° band and final-error columns of the checks.",),
    )
    t4 = T.ReproTable(
        "table4", "Table 4. This paper's hybrid vs the ref[17]-style baseline (reconstructed)",
        "Paper's Table 4 beside flexsat on the J17/δ17 plant (paper Eqs. 79-80; S4: faults, A_d = 0.1, "
        "J_true = 1.3 J). The baseline is flexsat's reconstruction of ref [17] from the paper's description "
        "(flexsat.control.baseline_smc), not a reproduction of [17].",
        tuple(trio("table4", "Method in this paper", "S4") + trio("table4", "Method in ref[17]", "S4_baseline")),
    )
    return {"table2": t2, "table3": t3, "table4": t4}


def momentum_summary(runs: Mapping[str, RunSpec], results: Mapping) -> list[dict]:
    """Wheel momentum at the end of S0 and S3b against conservation (docs/deviations.md §13 #1, docs/deviations.md §13 #1).

    ``expected = C_BN(T) (H_N(0) + ledger_N(T))`` is the total body momentum; at rest
    it is all in the wheels, so ``G h_w(T)`` must equal it up to the (small)
    momentum ``J_b ω + δᵀη̇`` left in the hub. Rows are dicts with
    ``run, t_final, hw_1..3, expected_1..3, residual, rel_residual, omega_norm``.
    """
    from flexsat.attitude import mrp_to_dcm

    rows = []
    for key in ("S0", "S3b"):
        r = results[key]
        G = np.asarray(r.scenario.wheels.axes, float)
        hw = G @ r.h_w[-1]
        exp = mrp_to_dcm(r.sigma_BN[-1]) @ (r.H_N[0] + r.ledger_N[-1] - r.ledger_N[0])
        res = float(np.linalg.norm(hw - exp))
        row = {"run": key, "label": runs[key].label, "t_final": float(r.t[-1])}
        row.update({f"hw_{i + 1}": float(hw[i]) for i in range(3)})
        row.update({f"expected_{i + 1}": float(exp[i]) for i in range(3)})
        row.update(residual=res, rel_residual=res / max(float(np.linalg.norm(exp)), 1.0),
                   hw_norm=float(np.linalg.norm(hw)), omega_norm=float(np.linalg.norm(r.omega_BN_B[-1])))
        rows.append(row)
    return rows


# --------------------------------------------------------------------------------- figures
_PAPER_FIGS = {
    4: ("euler_angles", "Flexible satellite euler angles", F.plot_euler_angles),
    5: ("control_torques", "Control Effort Signals", F.plot_torques),
    6: ("modal_displacements", "Flexible satellite's vibration displacements", F.plot_modal_displacements),
    7: ("angular_momentum", "Flexible satellite angular momentum", F.plot_momentum),
    8: ("piezo_inputs", "piezoelectric actuators voltage input", F.plot_piezo_inputs),
    9: ("mrps", "Rodriguez parameters", F.plot_mrps),
    10: ("wheel_speeds", "Reaction wheels motors angular velocities", F.plot_wheel_speeds),
    11: ("control_torques_eso", "Control effort signals", F.plot_torques),
    12: ("euler_angles_eso", "flexible satellite Euler angles", F.plot_euler_angles),
    13: ("modal_displacements_eso", "Flexible appendage's vibration displacements", F.plot_modal_displacements),
    14: ("angular_momentum_eso", "Flexible satellite angular momentums", F.plot_momentum),
    15: ("piezo_inputs_eso", "Piezoelectric voltage inputs", F.plot_piezo_inputs),
    16: ("euler_angles_vs_baseline", "Flexible satellite Euler angles comparison", F.plot_euler_angles),
    17: ("control_torques_vs_baseline", "Control effort signals comparison", F.plot_torques),
    18: ("modal_displacements_vs_baseline", "Flexible appendage's vibration displacements comparison",
         F.plot_modal_displacements),
    19: ("angular_momentum_vs_baseline", "Flexible satellite angular momentums comparison", F.plot_momentum),
    20: ("piezo_inputs_vs_baseline", "Piezoelectric voltage inputs comparison", F.plot_piezo_inputs),
    21: ("mrps_vs_baseline", "Flexible satellite modified Rodriguez parameters(MRPs)comparison", F.plot_mrps),
    22: ("wheel_speeds_vs_baseline", "Flexible satellite reaction wheels motors angular velocities comparison",
         F.plot_wheel_speeds),
}

_WHAT = {
    F.plot_euler_angles: "3-2-1 Euler angles (deg); right column zoomed to ±1° with the ±0.1° band shaded; "
                         "dotted verticals: per-axis reference time of each case (docs/guidance.md)",
    F.plot_torques: "body control torques (N m): commanded u_c in the case's line style, delivered torque dotted; "
                    "grey dashed: ±5 N m command limit; coloured dotted: faulted authority ±E_f u_max",
    F.plot_modal_displacements: "modal displacements η_j (kg^1/2 m, mass-normalised)",
    F.plot_momentum: "body-frame angular momentum (N m s): wheels G h_w in the case's line style, hub + appendages "
                     "J_b ω + δᵀη̇ dotted (which momentum the paper plots is not stated; R8)",
    F.plot_piezo_inputs: "piezo inputs u_p = k_p δ_pᵀη̇ (paper's units)",
    F.plot_mrps: "modified Rodrigues parameters σ_BN (–)",
    F.plot_wheel_speeds: "wheel speeds relative to the hub Ω_i (rad/s)",
}


def _group(n: int) -> tuple[str, tuple[str, ...]]:
    if n <= 10:
        return "§5-1: no fault vs fault", ("S1", "S2")
    if n <= 15:
        return "§5-2: without vs with the cascade ESO", ("S2_eso_off", "S2")
    return "§5-3: this paper vs the ref[17]-style baseline (reconstructed)", ("S4", "S4_baseline")


def build_figures(runs: Mapping[str, RunSpec], results: Mapping) -> list[FigureItem]:
    """The paper's Figs. 4-22 (overlays of the runs each figure group compares) and flexsat's extra figures."""
    items: list[FigureItem] = []
    for n, (stem, paper_cap, fn) in _PAPER_FIGS.items():
        group, keys = _group(n)
        cases = [(runs[k].label, results[k]) for k in keys]
        fig, _ = F.compare(fn, cases, title=f"Fig. {n} ({paper_cap}): flexsat, {' vs '.join(runs[k].label for k in keys)}")
        cap = (f"Fig. {n} (paper: “{paper_cap}”). flexsat: {_WHAT[fn]}. Cases: "
               + "; ".join(f"{runs[k].label} = run {k}" for k in keys) + ".")
        items.append(FigureItem(f"fig{n:02d}_{stem}", fig, cap, group, paper_cap))

    extra = "Extra figures (not in the paper)"
    fig, _ = F.plot_momentum_ledger(results["S3b"], label=runs["S3b"].label)
    fig.suptitle("Wheel momentum vs disturbance-momentum ledger, S3b (A_d = 2, no fault)", fontsize=10)
    items.append(FigureItem(
        "extra01_momentum_ledger_S3b", fig,
        "S3b (paper-amplitude disturbance A_d = 2, no fault): the wheels' momentum G h_w (N m s) ends on the "
        "disturbance ledger C_BN (H_N(0) + ∫C_BNᵀd dt) once the body is at rest; no controller can dump it "
        "without an external-torque actuator (docs/deviations.md §13 #1). The paper's claim that the wheels stop after the "
        "manoeuvre is impossible under its own disturbance.", extra))
    fig, _ = F.plot_momentum_decay(results["S0"], label=runs["S0"].label)
    fig.suptitle("Momentum norms, S0 (d = 0, H_N(0) = 0)", fontsize=10)
    items.append(FigureItem(
        "extra02_momentum_decay_S0", fig,
        "S0 (no disturbance, H_N(0) = 0): the wheel and hub momenta (N m s, log scale) both decay to round-off once "
        "the slew ends; total momentum stays 0. The wheels stop by conservation, with no controller term (spec T3).",
        extra))
    fig, _ = F.plot_qp_stats(results["S2"], label=runs["S2"].label)
    fig.suptitle("MPC solver record per step, S2", fontsize=10)
    items.append(FigureItem(
        "extra03_qp_iterations_S2", fig,
        "S2: active-set QP iterations, active-set size, fallback branch (0 full QP, 1 rate rows i = 0 dropped, "
        "2 bounded fallback v_aux,sat; flexsat.control.lmpc) and solve time per MPC step.", extra))
    fig, _ = F.plot_delivered_vs_commanded(results["S2"], label=runs["S2"].label)
    fig.suptitle("Delivered vs commanded body torque under faults, S2", fontsize=10)
    items.append(FigureItem(
        "extra04_delivered_vs_commanded_S2", fig,
        "S2 (E_f = diag(0.6, 0.5, 0.4)): commanded u_c, torque the wheels deliver to the body, and the fault model "
        "E_f u_c + ū (N m). The controller does not know E_f; the ESO absorbs the loss.", extra))
    fig, _ = F.plot_lyapunov(results["S2"], label=runs["S2"].label)
    fig.suptitle("Lyapunov function along the run, S2", fontsize=10)
    items.append(FigureItem(
        "extra05_lyapunov_S2", fig,
        "S2: V(z) = zᵀP_L z at each MPC step (flexsat.control.lmpc), with the steps where the Lyapunov contraction row was "
        "active. With faults and disturbance only ultimate boundedness holds (docs/deviations.md §13 #4).", extra))
    items.append(FigureItem("extra06_loss_of_attitude_S3a", _loss_of_attitude(runs, results),
                            "Paper-literal disturbance with faults (S3a) vs the feasible fault case (S2): "
                            "principal-angle attitude error (deg, log scale) and the disturbance d_i(t) of S3a "
                            "against the faulted authority ±E_f u_max (N m). Axes 1 and 3 are short of authority "
                            "from the start: loss of attitude is physics, not tuning (docs/deviations.md §13 #2).", extra))
    return items


def _loss_of_attitude(runs, results):
    import matplotlib
    from matplotlib.figure import Figure

    with matplotlib.rc_context(F.RC):
        fig = Figure(figsize=(6.8, 7.0), layout="constrained")
        axes = fig.subplots(4, 1, sharex=True, squeeze=False)
        F.compare(F.plot_attitude_error, [(runs["S2"].label, results["S2"]), (runs["S3a"].label, results["S3a"])],
                  axes[0:1, :])
        F.plot_disturbance_authority(results["S3a"], axes[1:4, :], label=runs["S3a"].label, color="tab:red")
        axes[0, 0].set_xlabel("")
        fig.suptitle("Loss of attitude under the paper-literal disturbance with faults (S3a)", fontsize=10)
    return fig


# ------------------------------------------------------------------------------ provenance
def scenario_hash(scn: Scenario) -> str:
    """sha256 of the full scenario TOML (``flexsat.config.dumps_scenario``)."""
    from flexsat.config import dumps_scenario

    return hashlib.sha256(dumps_scenario(scn).encode("utf-8")).hexdigest()


def _provenance(runs, results, *, quick, jobs, command, wall) -> dict:
    import matplotlib
    import numpy
    import scipy

    from flexsat import __version__

    return {
        "package": "flexsat",
        "version": __version__,
        "command": list(command) if command is not None else None,
        "quick": bool(quick),
        "jobs": int(jobs),
        "created_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "platform": {
            "platform": platform.platform(),
            "machine": platform.machine(),
            "python": sys.version.split()[0],
            "implementation": platform.python_implementation(),
        },
        "versions": {"numpy": numpy.__version__, "scipy": scipy.__version__, "matplotlib": matplotlib.__version__},
        "scenarios": {
            k: {"name": sp.scenario.name, "sha256": scenario_hash(sp.scenario), "label": sp.label,
                "purpose": sp.purpose, "t_final": sp.scenario.sim.t_final, "dt": sp.scenario.sim.dt,
                "actuator": sp.scenario.wheels.actuator, "controller": sp.scenario.controller.kind,
                "eso": bool(sp.scenario.controller.eso), "wall_time_s": float(results[k].wall_time)}
            for k, sp in runs.items()
        },
        "wall_time_s": {k: float(v) for k, v in wall.items()},
    }


def reproduce(
    *,
    quick: bool = False,
    jobs: int = 1,
    t_final: float | None = None,
    command: Sequence[str] | None = None,
    figures: bool = True,
    progress: Callable[[str], None] | None = None,
    counter: Callable[[int, int], None] | None = None,
) -> Reproduction:
    """Run the reproduction and return it in memory (nothing is written).

    Parameters
    ----------
    quick : CI mode (:func:`plan_runs`).   jobs : worker processes for the runs.
    t_final : override every run's duration, s.   command : the command line, for provenance.
    figures : build the figures (off for table-only use).
    progress : called with one-line progress messages (the CLI prints them).
    counter : ``counter(done, total)`` as the simulations finish (the CLI's progress bar).

    Each phase (simulations, tables, figures) is logged at INFO on the ``flexsat.phase`` logger.
    """
    from flexsat.metrics import compute_metrics

    note = progress or (lambda msg: None)
    t0 = time.perf_counter()
    runs = plan_runs(quick=quick, t_final=t_final)
    phase_log.info("reproduce: simulating %d runs on %d worker(s)", len(runs), jobs)
    results = run_scenarios(runs, jobs=jobs, progress=note, counter=counter)
    t_sim = time.perf_counter()
    phase_log.info("reproduce: metrics, Tables 2-4 and the momentum ledger")
    metrics = {k: compute_metrics(r) for k, r in results.items()}
    tables = build_tables(runs, results, metrics)
    mom = momentum_summary(runs, results)
    t_tab = time.perf_counter()
    if figures:
        phase_log.info("reproduce: building the figures")
    figs = build_figures(runs, results) if figures else []
    t_fig = time.perf_counter()
    note(f"built {len(figs)} figures ({t_fig - t_tab:.1f} s)")
    wall = {"simulations": t_sim - t0, "tables": t_tab - t_sim, "figures": t_fig - t_tab, "total": t_fig - t0}
    prov = _provenance(runs, results, quick=quick, jobs=jobs, command=command, wall=wall)
    return Reproduction(runs=runs, results=results, metrics=metrics, tables=tables, momentum=mom, figures=figs,
                        provenance=prov, quick=quick)
