"""Run a campaign: plan chunks, execute them anywhere, store each as it finishes, then consolidate.

:func:`run_campaign` is the whole pipeline::

    open DIR (fresh, or resume with the same fingerprint)
    pending = every (index, variant) with index < runs not yet in DIR/parts
    for each finished chunk (any order, any executor): write DIR/parts/part-*.parquet
    consolidate -> DIR/summary.parquet
    re-run the worst K runs per variant and the first S valid runs -> DIR/trajectories/

Rows depend only on ``(campaign, index, variant)`` (:mod:`flexsat.campaign.cases`),
so the summary is the same for any executor, worker count or chunk size (only
``wall_time_s`` differs). The run function is injectable: any picklable
``run_fn(scenario) -> {metric: float}``.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterator, Sequence

from .cases import (
    ChunkTask,
    RunFunction,
    TrajectoryTask,
    run_chunk,
    default_run_function,
    run_trajectories,
    simulate_trajectory,
)
from .executors import SerialExecutor
from .results import ResultStore
from .spec import Campaign
from .stats import VariantSummary, summarize, worst_runs

__all__ = ["CampaignOutcome", "run_campaign", "plan_chunks", "auto_chunk_size", "select_trajectories",
           "save_trajectories"]

log = logging.getLogger(__name__)
#: One INFO line per phase (run, consolidate, trajectories); the CLI shows it at the default verbosity.
phase_log = logging.getLogger("flexsat.phase")

ProgressFn = Callable[[int, int], None]


@dataclass
class CampaignOutcome:
    """What :func:`run_campaign` did and produced."""

    directory: Path
    summary: Any  # pandas.DataFrame, one row per (index, variant)
    summaries: list[VariantSummary]
    n_new: int
    n_skipped: int
    elapsed_s: float
    trajectories: list[dict] = field(default_factory=list)


def auto_chunk_size(n_pending_runs: int, workers: int) -> int:
    """About four chunks per worker, between 1 and 32 runs each."""
    if n_pending_runs <= 0:
        return 1
    return max(1, min(32, math.ceil(n_pending_runs / (4 * max(1, workers)))))


def plan_chunks(campaign: Campaign, done: set[tuple[int, str]], chunk_size: int) -> Iterator[tuple]:
    """Yield chunks ``((index, (variant, ...)), ...)`` of consecutive pending indices, lazily."""
    names = campaign.variant_names
    chunk = []
    for i in range(campaign.runs):
        todo = tuple(v for v in names if (i, v) not in done)
        if todo:
            chunk.append((i, todo))
            if len(chunk) == chunk_size:
                yield tuple(chunk)
                chunk = []
    if chunk:
        yield tuple(chunk)


def run_campaign(campaign: Campaign, out_dir: str | Path, *, executor=None, resume: bool = False,
                 run_fn: RunFunction | None = None, trajectory_fn: Callable | None = None,
                 trajectories: bool = True, chunk_size: int | None = None, progress: ProgressFn | None = None,
                 command: Sequence[str] | None = None, campaign_path: str | None = None,
                 host_info: bool | None = None) -> CampaignOutcome:
    """Run (or resume) ``campaign`` into ``out_dir``.

    Parameters
    ----------
    executor : :mod:`flexsat.campaign.executors` object (default: serial, in-process). The caller
        owns it (closes it).
    resume : continue a folder that holds the same campaign (skip its finished pairs).
    run_fn : ``run_fn(scenario) -> {metric: float}``; default :func:`~flexsat.campaign.cases.default_run_function`
        (:func:`simulate_and_measure` with the campaign's requirements).
    trajectory_fn : ``trajectory_fn(scenario) -> DataFrame``; default :func:`simulate_trajectory`.
    trajectories : save the worst / sampled trajectories of ``[output]``.
    chunk_size : runs per work unit; default ``campaign.chunk_size`` or :func:`auto_chunk_size`.
    progress : ``progress(done, total)`` after each chunk, counting (index, variant) rows of this
        session.
    command : the command line, for provenance.
    host_info : record the host name and absolute paths in provenance (default: yes unless
        ``FLEXSAT_NO_HOST_INFO`` is set; see :mod:`flexsat.campaign.results`).

    A run that raises or yields NaN becomes a failed row; the campaign goes on. On an
    interruption (``KeyboardInterrupt``) or an executor failure, every finished chunk is already
    on disk and ``resume=True`` continues from there; resuming also repairs a damaged folder
    (:meth:`ResultStore.open`).
    """
    t0 = time.perf_counter()
    executor = executor or SerialExecutor()
    run_fn = run_fn or default_run_function(campaign)
    store = ResultStore(out_dir)
    store.open(campaign, resume=resume, command=command, executor=executor.description,
               campaign_path=campaign_path, host_info=host_info)
    done = store.done_pairs()
    names = campaign.variant_names
    n_skipped = sum(1 for (i, v) in done if i < campaign.runs and v in names)
    total = campaign.runs * len(names) - n_skipped
    pending_runs = sum(1 for i in range(campaign.runs) if any((i, v) not in done for v in names))
    cs = chunk_size or campaign.chunk_size or auto_chunk_size(pending_runs, executor.workers)
    phase_log.info("campaign %s: %d rows to run, %d already done, chunks of %d runs on %s",
                   campaign.name, total, n_skipped, cs, executor.description)
    tasks = (ChunkTask(campaign, items, run_fn) for items in plan_chunks(campaign, done, cs))
    n_new = 0
    if progress:
        progress(0, total)
    for rows in executor.map_unordered(run_chunk, tasks):
        store.write_part(rows)
        n_new += len(rows)
        if progress:
            progress(n_new, total)
    phase_log.info("campaign %s: consolidating %d rows into %s", campaign.name, n_new + n_skipped,
                   Path(out_dir) / "summary.parquet")
    df = store.consolidate(names)
    summaries = summarize(df, names, campaign.output.percentiles_of) if df is not None else []
    traj = []
    if trajectories and df is not None:
        traj = save_trajectories(campaign, store, df, executor, trajectory_fn or simulate_trajectory)
    elapsed = time.perf_counter() - t0
    counts = df["status"].value_counts().to_dict() if df is not None else {}
    store.close_session(rows_new=n_new, rows_skipped=n_skipped, rows_total=0 if df is None else len(df),
                        status_counts={k: int(v) for k, v in counts.items()}, elapsed_s=round(elapsed, 3),
                        chunk_size=cs)
    return CampaignOutcome(Path(out_dir), df, summaries, n_new, n_skipped, elapsed, traj)


def select_trajectories(campaign: Campaign, df) -> dict[tuple[int, str], list[str]]:
    """Pairs to re-run for trajectories, with their roles (``"worst"``, ``"sample"``).

    ``worst``: per variant, the ``output.worst`` worst runs by ``output.rank_by`` among the runs that
    returned metrics (failed-with-NaN first). ``sample``: every variant of the first
    ``output.sample`` indices whose case is valid (an unbiased subsample: indices are i.i.d.), except
    the pairs whose run raised (they have no metrics and would raise again).
    """
    plan = campaign.output
    roles: dict[tuple[int, str], list[str]] = {}
    col = f"metric.{plan.rank_by}"
    if plan.worst > 0 and col in df.columns:
        have = df[df[col].notna()]
        for v in campaign.variant_names:
            for i in worst_runs(have, v, plan.rank_by, plan.worst, plan.rank_order)["index"]:
                roles.setdefault((int(i), v), []).append("worst")
    if plan.sample > 0:
        names = campaign.variant_names
        valid = df.groupby("index")["status"].agg(lambda st: bool((st != "invalid").all()))
        idx = [int(i) for i, ok in valid.items() if ok][: plan.sample]
        # a run that raised has no metrics and would raise again: no trajectory for it
        ran = df[(df["status"] == "ok") | df[col].notna()] if col in df.columns else df[df["status"] == "ok"]
        have = set(zip(ran["index"].astype(int), ran["variant"]))
        for i in idx:
            for v in names:
                if (i, v) in have:
                    roles.setdefault((i, v), []).append("sample")
    return roles


def save_trajectories(campaign: Campaign, store: ResultStore, df, executor, trajectory_fn) -> list[dict]:
    """Re-run the selected pairs (:func:`select_trajectories`) and store their time histories.

    Existing trajectory files are kept (resume). Returns the manifest entries
    ``{index, variant, roles, file, error}``.
    """
    roles = select_trajectories(campaign, df)
    n_have = sum(1 for (i, v) in roles if store.trajectory_path(i, v).is_file())
    phase_log.info("campaign %s: re-running %d runs for trajectories (%d already saved)", campaign.name,
                   len(roles) - n_have, n_have)
    entries = {}
    todo = []
    for (i, v), r in sorted(roles.items()):
        path = store.trajectory_path(i, v)
        entries[(i, v)] = {"index": i, "variant": v, "roles": r, "file": path.name if path.is_file() else None,
                           "error": None}
        if not path.is_file():
            todo.append((i, v))
    tasks = (TrajectoryTask(campaign, (p,), trajectory_fn) for p in todo)
    for res in executor.map_unordered(run_trajectories, tasks):
        for i, v, frame, err in res:
            if frame is not None:
                entries[(i, v)]["file"] = store.write_trajectory(i, v, frame).name
            else:
                entries[(i, v)]["error"] = err
                log.warning("trajectory of run %d (%s) failed: %s", i, v, err)
    out = [entries[k] for k in sorted(entries)]
    if out:
        store.write_manifest(out)
    return out
