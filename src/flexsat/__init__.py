"""flexsat: attitude control of flexible spacecraft.

Hybrid feedback-linearisation + Lyapunov MPC controller with a cascade extended
state observer, piezoelectric vibration suppression and reaction wheels with
DC-motor dynamics (docs/model.md), a validated simulator, the paper
reproduction and Monte Carlo campaigns.

The flat namespace, for scripts and notebooks (in the style of python-control's ``ct.*``)::

    import flexsat as fs

    sc = fs.load("S2")                                   # a built-in name or a .toml path
    sc = sc.with_(**{"spacecraft.modes.zeta[1]": 0.01})  # validated copy, fields by dotted path
    res = fs.simulate(sc)                                # a SimResult: res.plot(), res.to_pandas(), res.save(dir)
    fs.run_metrics(res)                                  # the one metric set, units in fs.METRIC_UNITS
    cmp = fs.compare(res, fs.simulate(sc.with_(**{"controller.kind": "baseline"})))
    fs.run_campaign(fs.load_campaign("smoke"), "out/")   # Monte Carlo

Every name is imported on first use (``import flexsat`` loads neither numba nor matplotlib).
"""

from __future__ import annotations

import importlib
from importlib.metadata import PackageNotFoundError, version

from flexsat.jit import install_when_numba_loads

# the kernel cache keyed on each kernel file's import closure, in place before any kernel is decorated
install_when_numba_loads()

try:
    __version__ = version("flexsat")
except PackageNotFoundError:  # running from a source tree
    __version__ = "0.1.0"

#: ``public name -> (module, attribute)``, imported lazily by :func:`__getattr__`.
_LAZY = {
    "load": ("flexsat.config", "load"),
    "load_scenario": ("flexsat.config", "load_scenario"),
    "load_builtin": ("flexsat.config", "load_builtin"),
    "builtin_names": ("flexsat.config", "builtin_names"),
    "validate": ("flexsat.config", "validate_scenario"),
    "dumps": ("flexsat.config", "dumps_scenario"),
    "Scenario": ("flexsat.params", "Scenario"),
    "SimResult": ("flexsat.sim", "SimResult"),
    "run_metrics": ("flexsat.metrics", "run_metrics"),
    "METRIC_UNITS": ("flexsat.metrics", "METRIC_UNITS"),
    "metric_unit": ("flexsat.metrics", "metric_unit"),
    "tracking_metrics": ("flexsat.metrics", "tracking_metrics_of"),
    "Comparison": ("flexsat.report.compare", "Comparison"),
    "load_campaign": ("flexsat.campaign", "load_campaign"),
    "run_campaign": ("flexsat.campaign", "run_campaign"),
    "read_summary": ("flexsat.campaign", "read_summary"),
    "standard_figures": ("flexsat.report.quicklook", "standard_figures"),
    "plot": ("flexsat.report.quicklook", "plot"),
    "FlexsatError": ("flexsat.errors", "FlexsatError"),
    "ConfigError": ("flexsat.errors", "ConfigError"),
    "ParameterError": ("flexsat.params", "ParameterError"),
}

__all__ = ["__version__", "simulate", "compare", "load_result", *sorted(_LAZY)]


def simulate(scenario, **overrides):
    """Run one closed loop: ``scenario`` is a :class:`Scenario`, a built-in name or a .toml path (:func:`load`);
    ``overrides`` change fields by dotted path first (``Scenario.with_``: ``**{"sim.t_final": 20.0}`` or
    ``sim__t_final=20.0``), validated. Returns a :class:`flexsat.sim.SimResult` (``.plot()``, ``.to_pandas()``;
    its metrics: :func:`run_metrics`).

    The scenario is validated (:func:`validate`) before the run; for a custom controller object or a
    reference, use :func:`flexsat.sim.simulate`.
    """
    from flexsat.config import load, validate_scenario
    from flexsat.sim import simulate as _simulate

    scn = load(scenario)
    if overrides:
        scn = scn.with_(**overrides)
    validate_scenario(scn)
    return _simulate(scn)


def compare(*runs, labels=None):
    """Several runs side by side: each a :class:`flexsat.sim.SimResult`, a ``(label, SimResult)`` pair or a
    scenario (a :class:`Scenario`, a built-in name or a path, simulated now). Returns a
    :class:`flexsat.report.compare.Comparison` (``.rows``, ``.to_markdown()``, ``.figures()``); ``labels``
    replaces the default labels (scenario name and controller kind) in order."""
    from flexsat.report.compare import CompareRun, compare_runs, run_label

    items = []
    for r in runs:
        if isinstance(r, tuple) and len(r) == 2:
            items.append(CompareRun(label=str(r[0]), result=r[1]))
            continue
        res = r if hasattr(r, "sigma_BN") and hasattr(r, "scenario") else simulate(r)
        items.append(CompareRun(label=run_label(res), result=res))
    if labels is not None:
        labels = list(labels)
        if len(labels) != len(items):
            from flexsat.errors import FlexsatError

            raise FlexsatError(f"labels: {len(labels)} given for {len(items)} runs (give one per run)")
        items = [CompareRun(label=str(lab), result=it.result) for lab, it in zip(labels, items)]
    return compare_runs(items)


def load_result(directory):
    """A result folder written by ``flexsat simulate --out DIR`` or ``SimResult.save`` (``SimResult.load``)."""
    from flexsat.sim import SimResult

    return SimResult.load(directory)


def __getattr__(name: str):
    try:
        module, attr = _LAZY[name]
    except KeyError:
        raise AttributeError(f"module 'flexsat' has no attribute {name!r}") from None
    value = getattr(importlib.import_module(module), attr)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_LAZY))
