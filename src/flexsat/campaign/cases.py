"""One Monte Carlo case: the dispersed scenario of a run index, and the rows it produces.

A *case* is run ``index`` of a campaign: the base scenario with every dispersion
applied, each from its own random stream (:mod:`flexsat.campaign.seeding`). It
depends only on ``(campaign, index)``, never on the worker, the chunking or the
executor, so a case can be rebuilt anywhere to reproduce a run exactly. Every
variant of a run is evaluated on the *same* case (common random numbers).

A *row* is the result of one ``(index, variant)`` pair, a flat dict::

    index, variant, seed_entropy, seed_spawn_key, status, success, error, wall_time_s,
    disp.<kind>[.<component>] ...   (the values the dispersions set)
    metric.<name> ...              (what the run function returned)

``status`` is ``"ok"``, ``"failed"`` (the run function raised, returned a
non-number, flagged ``has_nan``, or returned NaN for a metric that a success
criterion uses) or ``"invalid"`` (the dispersed scenario fails
:func:`flexsat.config.validate_scenario`; ``error`` holds its message).
``success`` is true only for ``ok`` rows that meet every criterion.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import re
import time
from dataclasses import dataclass
from typing import Any, Callable, Mapping

from flexsat.params import ParameterError, Scenario

from .seeding import dispersion_rng, seed_columns
from .spec import Campaign

__all__ = [
    "Case",
    "RunFunction",
    "build_case",
    "case_scenario",
    "evaluate",
    "ChunkTask",
    "run_chunk",
    "TrajectoryTask",
    "run_trajectories",
    "simulate_and_measure",
    "default_run_function",
    "simulate_trajectory",
    "META_COLUMNS",
    "DISP_PREFIX",
    "METRIC_PREFIX",
    "disp_column",
    "column_units",
]

log = logging.getLogger(__name__)

RunFunction = Callable[[Scenario], Mapping[str, float]]
META_COLUMNS = ("index", "variant", "seed_entropy", "seed_spawn_key", "status", "success", "error", "wall_time_s")
DISP_PREFIX = "disp."
METRIC_PREFIX = "metric."
_MAX_MSG = 400


def disp_column(name: str, suffix: str) -> str:
    """The column of a dispersed value: ``disp.<name>``, ``disp.<name>.<suffix>``, or ``disp.<name>[k]`` for an
    element suffix ``[k]`` (field-path dispersions)."""
    if not suffix:
        return f"{DISP_PREFIX}{name}"
    return f"{DISP_PREFIX}{name}{suffix}" if suffix.startswith("[") else f"{DISP_PREFIX}{name}.{suffix}"


def column_units(campaign: Campaign, names) -> dict[str, str]:
    """``column -> unit`` of the numeric columns of a result table: ``index``, ``success`` and ``wall_time_s``,
    every ``disp.*`` (the unit of the field its dispersion sets) and every ``metric.*``
    (:func:`flexsat.metrics.metric_unit`; a metric of a user run function that flexsat does not define has no
    unit)."""
    from flexsat.metrics import metric_unit

    out = {}
    disps = sorted(campaign.dispersions, key=lambda d: -len(d.name))  # longest name first: zeta vs zeta[1]
    for n in names:
        if n in ("index", "success"):
            out[n] = "-"
        elif n == "wall_time_s":
            out[n] = "s"
        elif n.startswith(METRIC_PREFIX):
            u = metric_unit(n[len(METRIC_PREFIX):])
            if u:
                out[n] = u
        elif n.startswith(DISP_PREFIX):
            rest = n[len(DISP_PREFIX):]
            for d in disps:
                if rest == d.name or rest.startswith(d.name + ".") or rest.startswith(d.name + "["):
                    out[n] = d.column_unit(rest[len(d.name):].lstrip("."))
                    break
    return out


def simulate_and_measure(scenario: Scenario, requirements: tuple = ()) -> dict[str, float]:
    """Default run function: :func:`flexsat.sim.simulate` then :func:`flexsat.metrics.run_metrics`, the metric set
    ``flexsat simulate`` and ``flexsat compare`` report (``track_<name>`` with a reference other than
    ``regulate``, the hold-phase APE / RPE / knowledge error on estimates; NaN for a failed run); with
    ``requirements`` (:mod:`flexsat.verification.requirements`) also each one's ``margin_<name>``,
    ``crit_t_<name>`` and ``met_<name>``."""
    from flexsat.metrics import run_metrics
    from flexsat.sim import simulate

    result = simulate(scenario)
    if result.status == "controller_error":  # the user's controller failed: the row's error says how (entry,
        from flexsat.errors import ControllerError  # method, time), as the exception it raised said before

        raise ControllerError(result.message)
    out = run_metrics(result, scenario)
    if requirements:
        from flexsat.verification.requirements import evaluate_requirements, margins_as_metrics

        out.update(margins_as_metrics(evaluate_requirements(requirements, result, out)))
    return out


def default_run_function(campaign: Campaign) -> RunFunction:
    """:func:`simulate_and_measure`, with the campaign's ``[requirements]`` when it has some (picklable)."""
    if not campaign.requirements:
        return simulate_and_measure
    import functools

    return functools.partial(simulate_and_measure, requirements=campaign.requirements)


def simulate_trajectory(scenario: Scenario):
    """Default trajectory function: the :class:`~flexsat.sim.SimResult` as a DataFrame (has ``t``, ``att_error_deg``)."""
    from flexsat.sim import simulate

    return simulate(scenario).to_pandas()


_ANSI = re.compile(r"\x1b\[[0-9;]*[A-Za-z]")


def _one_line(exc: BaseException) -> str:
    msg = _ANSI.sub("", str(exc)).strip().splitlines()
    text = f"{type(exc).__name__}: {msg[0]}" if msg else type(exc).__name__
    return text if len(text) <= _MAX_MSG else text[: _MAX_MSG - 3] + "..."


@dataclass(frozen=True)
class Case:
    """Run ``index``: its seeds, the dispersed values (column -> float) and scenario, or the error."""

    index: int
    seed: dict
    values: dict
    scenario: Scenario | None
    error: str | None = None


def build_case(campaign: Campaign, index: int) -> Case:
    """The dispersed (pre-variant) scenario of run ``index`` (dispersions in ``APPLY_ORDER``).

    No validation here (see :func:`evaluate`); an exception raised by a dispersion
    itself is returned as ``error``.
    """
    scn = campaign.base
    values: dict[str, float] = {}
    try:
        for d in campaign.dispersions:
            rng = dispersion_rng(campaign.seed, index, d.name)
            scn, vals = d.apply(scn, rng)
            for suffix, v in vals.items():
                values[disp_column(d.name, suffix)] = float(v)
    except Exception as exc:  # a dispersion that cannot build its case: the row is invalid
        return Case(index, seed_columns(campaign.seed, index), values, None, _one_line(exc))
    return Case(index, seed_columns(campaign.seed, index), values, scn)


def _named(campaign: Campaign, scn: Scenario, index: int, variant: str) -> Scenario:
    return dataclasses.replace(scn, name=f"{campaign.name}#{index}:{variant}")


def case_scenario(campaign: Campaign, index: int, variant: str, *, validate: bool = True) -> Scenario:
    """The exact scenario that run ``(index, variant)`` simulates (to reproduce it elsewhere).

    Raises :class:`ParameterError` when ``validate`` and the case is invalid.
    """
    case = build_case(campaign, index)
    if case.scenario is None:
        raise ParameterError("dispersion", case.error or "case could not be built")
    scn = _named(campaign, campaign.variant(variant).apply_to(case.scenario), index, variant)
    if validate:
        from flexsat.config import validate_scenario

        validate_scenario(scn)
    return scn


def _criterion_metrics(campaign: Campaign) -> tuple[str, ...]:
    return tuple(dict.fromkeys(c.metric for c in campaign.success))


def evaluate(campaign: Campaign, case: Case, variant: str, run_fn: RunFunction) -> dict[str, Any]:
    """The row of ``(case.index, variant)``: validate, run, classify. Never raises for a bad run."""
    from flexsat.config import validate_scenario

    row: dict[str, Any] = {"index": int(case.index), "variant": variant, **case.seed, "status": "ok",
                           "success": False, "error": None, "wall_time_s": 0.0, **case.values}
    if case.scenario is None:
        row.update(status="invalid", error=case.error)
        return row
    scn = _named(campaign, campaign.variant(variant).apply_to(case.scenario), case.index, variant)
    try:
        validate_scenario(scn)
    except ParameterError as exc:
        row.update(status="invalid", error=str(exc).splitlines()[0] if str(exc) else "invalid scenario")
        return row
    t0 = time.perf_counter()
    try:
        out = run_fn(scn)
    except Exception as exc:  # the campaign goes on; the row records why
        row["wall_time_s"] = time.perf_counter() - t0
        log.debug("run %s:%s raised", case.index, variant, exc_info=True)
        row.update(status="failed", error=_one_line(exc))
        return row
    row["wall_time_s"] = time.perf_counter() - t0
    problems = []
    metrics: dict[str, float] = {}
    for k, v in dict(out).items():
        try:
            if isinstance(v, bool):
                v = float(v)
            metrics[str(k)] = float(v)
        except (TypeError, ValueError):
            problems.append(f"metric {k!r} is not a number ({type(v).__name__})")
    for k, v in metrics.items():
        row[f"{METRIC_PREFIX}{k}"] = v
    missing = [m for m in _criterion_metrics(campaign) if m not in metrics]
    if missing:
        problems.append("run function returned no metric " + ", ".join(repr(m) for m in missing))
    if metrics.get("has_nan", 0.0) != 0.0:
        problems.append("has_nan = 1 (non-finite or truncated trajectory)")
    nan = [m for m in _criterion_metrics(campaign) if m in metrics and math.isnan(metrics[m])]
    if nan:
        problems.append("NaN metric " + ", ".join(nan))
    if problems:
        row.update(status="failed", error="; ".join(problems)[:_MAX_MSG])
        return row
    row["success"] = all(c.passes(metrics) for c in campaign.success)
    return row


@dataclass(frozen=True)
class ChunkTask:
    """A work unit: run indices with the variants still to do for each."""

    campaign: Campaign
    items: tuple  # ((index, (variant, ...)), ...)
    run_fn: RunFunction


def run_chunk(task: ChunkTask) -> list[dict[str, Any]]:
    """Evaluate a chunk (in a worker); one case build per index, shared by its variants."""
    rows = []
    for index, variants in task.items:
        case = build_case(task.campaign, index)
        for v in variants:
            rows.append(evaluate(task.campaign, case, v, task.run_fn))
    return rows


@dataclass(frozen=True)
class TrajectoryTask:
    """Re-run pairs and return their time histories."""

    campaign: Campaign
    pairs: tuple  # ((index, variant), ...)
    trajectory_fn: Callable[[Scenario], Any]


def run_trajectories(task: TrajectoryTask) -> list[tuple[int, str, Any, str | None]]:
    """``[(index, variant, DataFrame | None, error | None), ...]`` for the pairs of ``task``.

    The scenario is the run's own (:func:`case_scenario`) with ``sim.dt_log`` set to
    ``output.trajectory_dt_log`` when given (logging only; the dynamics are unchanged).
    """
    out = []
    dt_log = task.campaign.output.trajectory_dt_log
    for index, variant in task.pairs:
        try:
            scn = case_scenario(task.campaign, index, variant, validate=False)
            if dt_log is not None:
                scn = dataclasses.replace(scn, sim=dataclasses.replace(scn.sim, dt_log=dt_log))
            from flexsat.config import validate_scenario

            validate_scenario(scn)
            df = task.trajectory_fn(scn)
            if "t" not in df.columns:
                df = df.reset_index()
            out.append((index, variant, df, None))
        except Exception as exc:
            out.append((index, variant, None, _one_line(exc)))
    return out
