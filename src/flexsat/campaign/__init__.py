"""Monte Carlo robustness campaigns (docs/model.md §2.5 to §2.7, §8, §9).

Modules, one concept each:

* :mod:`~flexsat.campaign.spec`: the campaign file (TOML) model and its strict loader;
* :mod:`~flexsat.campaign.dispersions`: distributions and how each dispersion changes a scenario;
* :mod:`~flexsat.campaign.seeding`: per-run and per-dispersion random streams (``SeedSequence``);
* :mod:`~flexsat.campaign.cases`: the dispersed case of a run index and the rows it yields;
* :mod:`~flexsat.campaign.executors`: serial, local process pool, Dask cluster;
* :mod:`~flexsat.campaign.results`: the crash-safe incremental Parquet store;
* :mod:`~flexsat.campaign.runner`: the pipeline (:func:`run_campaign`);
* :mod:`~flexsat.campaign.stats`: Wilson intervals, empirical percentiles, worst runs;
* :mod:`~flexsat.campaign.plots`, :mod:`~flexsat.campaign.report`: figures and the HTML report;
* :mod:`~flexsat.campaign.fakes`: cheap deterministic run functions for tests and benchmarks.

Shipped campaign files are in ``flexsat/campaigns/`` (:func:`builtin_campaign_path`).
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from .cases import build_case, case_scenario, simulate_and_measure, simulate_trajectory
from .executors import DaskExecutor, ProcessExecutor, SerialExecutor, make_executor
from .results import ResultStore, read_provenance, read_summary, read_trajectories
from .runner import CampaignOutcome, run_campaign
from .spec import Campaign, CampaignError, load_campaign, loads_campaign
from .stats import summarize, wilson_interval

__all__ = [
    "Campaign",
    "CampaignError",
    "CampaignOutcome",
    "load_campaign",
    "loads_campaign",
    "build_case",
    "case_scenario",
    "run_campaign",
    "simulate_and_measure",
    "simulate_trajectory",
    "SerialExecutor",
    "ProcessExecutor",
    "DaskExecutor",
    "make_executor",
    "ResultStore",
    "read_summary",
    "read_provenance",
    "read_trajectories",
    "summarize",
    "wilson_interval",
    "builtin_campaign_names",
    "builtin_campaign_path",
]


def builtin_campaign_names() -> list[str]:
    """Names of the shipped campaign files (``flexsat/campaigns/*.toml``)."""
    root = resources.files("flexsat") / "campaigns"
    return sorted(e.name[:-5] for e in root.iterdir() if e.name.endswith(".toml"))


def builtin_campaign_path(name: str) -> Path:
    """Path of a shipped campaign file by name (``"smoke"``, ...)."""
    from flexsat.errors import ConfigError

    names = builtin_campaign_names()
    if name not in names:
        raise ConfigError(f"unknown built-in campaign {name!r}; available: {', '.join(names)}")
    return Path(str(resources.files("flexsat") / "campaigns" / f"{name}.toml"))
