"""Falsification: a search over a campaign's dispersion space for the case that breaks a requirement.

The search minimises the *objective* :func:`flexsat.verification.requirements.objective`, the smallest
dimensionless margin ``margin / scale`` over the requirements with ``falsify = true``, over the unit cube of
:class:`~flexsat.verification.space.DispersionSpace` (every point an admissible case of the campaign). A point
with a negative objective, or any requirement not met, is a *counterexample*.

The optimiser (docs/verification.md) is CMA-ES (the ``cma`` package, Hansen's reference implementation) with
the cube as its box, started from the best point of a scrambled Sobol design of ``n_init`` points
(:class:`scipy.stats.qmc.Sobol`), restarted from a fresh design point with the initial step when it converges
before the budget is spent. Each generation (a population of points) is evaluated as one batch on a campaign
executor (serial, a process pool, Dask); the results are put back in their order before the optimiser sees them,
so the search, and so every run, is the same on any executor and any number of workers.

After the first counterexample (or the budget), :func:`minimise_counterexample` looks for a minimal one: it sets
each dispersion back to nominal (its base value) in turn and keeps it there when the case still fails, so the
counterexample moves as few parameters from nominal as this greedy pass finds.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from .requirements import CRIT_PREFIX, MARGIN_PREFIX, MET_PREFIX, objective, requirements_toml
from .space import DispersionSpace

__all__ = ["PointTask", "Evaluation", "Falsification", "evaluate_point", "evaluate_points", "falsify",
           "minimise_counterexample", "counterexample_toml", "OBJECTIVE_FLOOR"]

log = logging.getLogger(__name__)

#: The optimiser sees ``max(objective, OBJECTIVE_FLOOR)`` (a diverged run has margin ``-inf``).
OBJECTIVE_FLOOR = -1e3


@dataclass(frozen=True)
class PointTask:
    """Work unit: the runs of one variant at points ``us`` (each with the dispersions in ``nominal`` unapplied)."""

    campaign: Any
    variant: str
    us: tuple
    nominal: frozenset = frozenset()
    first: int = 0


@dataclass
class Evaluation:
    """One run of the search: its number (1-based, in the search's order), point, dispersed values, margins and
    objective; ``status`` ``ok`` / ``invalid`` (the case fails validation; never a counterexample)."""

    number: int
    u: np.ndarray
    nominal: frozenset
    values: dict
    metrics: dict
    objective: float
    status: str = "ok"
    error: str | None = None

    @property
    def counterexample(self) -> bool:
        if self.status != "ok":
            return False
        met = [v for k, v in self.metrics.items() if k.startswith(MET_PREFIX)]
        return (not math.isnan(self.objective) and self.objective < 0) or any(m != 1.0 for m in met)

    def margins(self) -> dict[str, dict[str, float]]:
        """``name -> {margin, crit_time, met}``."""
        out = {}
        for k, v in self.metrics.items():
            if k.startswith(MARGIN_PREFIX):
                n = k[len(MARGIN_PREFIX):]
                out[n] = {"margin": v, "crit_time": self.metrics.get(CRIT_PREFIX + n, math.nan),
                          "met": self.metrics.get(MET_PREFIX + n, 0.0) == 1.0}
        return out

    def describe(self) -> dict[str, Any]:
        return {"number": self.number, "u": [float(x) for x in self.u], "nominal": sorted(self.nominal),
                "values": self.values, "objective": self.objective, "status": self.status, "error": self.error,
                "counterexample": self.counterexample, "margins": self.margins()}


def evaluate_point(task: PointTask) -> list[dict]:
    """Run the points of ``task`` (in a worker); one plain dict per point, in order."""
    from flexsat.campaign.cases import default_run_function
    from flexsat.params import ParameterError

    camp = task.campaign
    space = DispersionSpace.of(camp)
    run_fn = default_run_function(camp)
    out = []
    for k, u in enumerate(task.us):
        u = np.asarray(u, dtype=float)
        _, values = space.case(u, task.nominal)
        rec = {"j": task.first + k, "u": u, "values": values, "metrics": {}, "status": "ok", "error": None}
        try:
            scn = space.scenario(u, task.variant, task.nominal)
        except ParameterError as exc:
            rec.update(status="invalid", error=str(exc).splitlines()[0])
            out.append(rec)
            continue
        rec["metrics"] = {k2: float(v) for k2, v in run_fn(scn).items()}
        out.append(rec)
    return out


def evaluate_points(campaign, variant: str, us, *, nominal=frozenset(), executor=None, first: int = 0,
                    chunk: int = 1) -> list[dict]:
    """Evaluate ``us`` on ``executor`` (default serial); results in the order of ``us``."""
    from flexsat.campaign.executors import SerialExecutor

    ex = executor or SerialExecutor()
    us = [tuple(float(x) for x in u) for u in us]
    tasks = [PointTask(campaign, variant, tuple(us[i:i + chunk]), frozenset(nominal), first + i)
             for i in range(0, len(us), chunk)]
    recs = [r for batch in ex.map_unordered(evaluate_point, tasks) for r in batch]
    return sorted(recs, key=lambda r: r["j"])


@dataclass
class Falsification:
    """What :func:`falsify` did: every evaluation in order, the best, the first counterexample, the minimal one."""

    campaign: str
    variant: str
    seed: int
    budget: int
    labels: tuple
    requirements: tuple
    evaluations: list = field(default_factory=list)
    minimal: Evaluation | None = None
    minimisation_runs: int = 0

    @property
    def runs(self) -> int:
        return len(self.evaluations)

    @property
    def first_counterexample(self) -> Evaluation | None:
        return next((e for e in self.evaluations if e.counterexample), None)

    @property
    def found(self) -> bool:
        return self.first_counterexample is not None

    @property
    def best(self) -> Evaluation | None:
        ok = [e for e in self.evaluations if e.status == "ok" and not math.isnan(e.objective)]
        return min(ok, key=lambda e: e.objective) if ok else None

    def history(self) -> np.ndarray:
        """``(runs, 2)``: each run's objective and the running minimum."""
        obj = np.array([e.objective if e.status == "ok" else np.nan for e in self.evaluations], dtype=float)
        run_min = np.fmin.accumulate(np.where(np.isnan(obj), np.inf, obj)) if obj.size else obj
        return np.column_stack([obj, run_min])

    def describe(self) -> dict[str, Any]:
        f = self.first_counterexample
        return {"campaign": self.campaign, "variant": self.variant, "seed": self.seed, "budget": self.budget,
                "runs": self.runs, "minimisation_runs": self.minimisation_runs, "found": self.found,
                "runs_to_first_counterexample": f.number if f is not None else None,
                "coordinates": list(self.labels),
                "requirements": [r.describe() for r in self.requirements],
                "best": self.best.describe() if self.best else None,
                "first_counterexample": f.describe() if f else None,
                "minimal": self.minimal.describe() if self.minimal else None,
                "history": [e.describe() for e in self.evaluations]}


def _evaluation(rec: dict, number: int, reqs, nominal) -> Evaluation:
    obj = objective(reqs, rec["metrics"]) if rec["status"] == "ok" else math.nan
    return Evaluation(number, np.asarray(rec["u"], float), frozenset(nominal), rec["values"], rec["metrics"], obj,
                      rec["status"], rec["error"])


def falsify(campaign, variant: str | None = None, *, budget: int = 100, seed: int = 0, executor=None,
            method: str = "bo", batch: int = 1, n_init: int | None = None, popsize: int | None = None,
            sigma0: float = 0.3,
            stop_at_first: bool = True, minimise: bool = True,
            progress: Callable[[int, int, float], None] | None = None) -> Falsification:
    """Search ``campaign``'s dispersion space for a counterexample of variant ``variant`` (default: the first).

    Parameters
    ----------
    budget : the most runs the search spends (the minimisation's runs come on top, at most one per dispersion).
    method : ``"bo"`` (Bayesian optimisation, :func:`_bo_propose`) or ``"cma"`` (CMA-ES).
    batch : runs per step of ``bo`` and of the initial design, evaluated together on ``executor`` (the search
        depends on it, not on the executor).
    seed : the seed of the Sobol design and of CMA-ES (the same seed gives the same runs).
    n_init : the initial design's size (default ``max(4, 2 ** ceil(log2(dim + 2)))``).
    popsize : CMA-ES population, the batch evaluated in parallel (default ``max(4, dim)``).
    sigma0 : CMA-ES initial step, in cube units.
    stop_at_first : stop after the batch that holds the first counterexample (else spend the budget).
    minimise : seek a minimal counterexample (:func:`minimise_counterexample`).
    progress : ``progress(runs, budget, best objective)`` after each batch.
    """
    from scipy.stats import qmc

    from flexsat.errors import ConfigError

    if method not in ("bo", "cma"):
        raise ConfigError(f"unknown search method {method!r} (one of bo, cma)")
    if isinstance(batch, bool) or not isinstance(batch, int) or batch < 1:
        raise ConfigError(f"--batch must be a positive integer, got {batch!r}")
    if not campaign.requirements:
        raise ConfigError(f"{campaign.source}: the campaign has no [requirements] to falsify")
    if not any(r.falsify for r in campaign.requirements):
        raise ConfigError(f"{campaign.source}: every requirement has falsify = false: nothing to search")
    variant = variant or campaign.variant_names[0]
    campaign.variant(variant)  # a one-line error for an unknown name
    if isinstance(budget, bool) or not isinstance(budget, int) or budget < 1:
        raise ConfigError(f"--budget must be a positive integer, got {budget!r}")
    space = DispersionSpace.of(campaign)
    d = space.dim
    if d == 0:
        raise ConfigError(f"{campaign.source}: the campaign has no dispersion to search over")
    if method == "cma" and d < 2:
        raise ConfigError(f"{campaign.source}: CMA-ES needs at least 2 coordinates (this campaign has 1): use bo")
    reqs = campaign.requirements
    out = Falsification(campaign.name, variant, int(seed), budget, space.labels, reqs)
    n_init = n_init or max(4, 2 ** math.ceil(math.log2(d + 2)))
    popsize = popsize or max(4, d)
    rng = np.random.default_rng(seed)

    def run_batch(us) -> list[Evaluation]:
        us = list(us)[: budget - out.runs]
        recs = evaluate_points(campaign, variant, us, executor=executor, first=out.runs)
        evs = [_evaluation(r, out.runs + k + 1, reqs, ()) for k, r in enumerate(recs)]
        out.evaluations.extend(evs)
        if progress:
            b = out.best
            progress(out.runs, budget, b.objective if b else math.nan)
        return evs

    def done() -> bool:
        return out.runs >= budget or (stop_at_first and out.found)

    sobol = qmc.Sobol(d, scramble=True, seed=rng)
    design = sobol.random(max(n_init, 2))
    first = []
    for k in range(0, n_init, batch):  # batch by batch: a serial search stops at its first counterexample
        if done():
            break
        first += run_batch(design[k:min(k + batch, n_init)])
    if method == "bo":
        while not done():
            X = np.array([e.u for e in out.evaluations])
            y = np.array([_key(e.objective) for e in out.evaluations])
            run_batch(_bo_propose(X, y, rng, batch))
    starts = [e.u for e in sorted(first, key=lambda e: _key(e.objective))] or [design[0]]
    restart = 0
    if method == "cma":
        import cma
    while method == "cma" and not done():
        x0 = starts[0] if restart == 0 else sobol.random(1)[0]
        es = cma.CMAEvolutionStrategy(list(np.clip(x0, 0.0, 1.0)), sigma0,
                                      {"bounds": [0.0, 1.0], "popsize": popsize, "seed": int(rng.integers(1, 2**31)),
                                       "verbose": -9, "verb_log": 0, "verb_disp": 0})
        while not done() and not es.stop():
            xs = es.ask()
            evs = run_batch(np.clip(np.asarray(xs), 0.0, 1.0))
            if len(evs) < len(xs):
                break
            es.tell(xs, [_key(e.objective) for e in evs])
        restart += 1
    if minimise and out.found:
        target = out.first_counterexample if stop_at_first else min(
            (e for e in out.evaluations if e.counterexample), key=lambda e: e.objective)
        out.minimal, out.minimisation_runs = minimise_counterexample(campaign, variant, target, executor=executor)
    return out


def _bo_propose(X: np.ndarray, y: np.ndarray, rng: np.random.Generator, q: int) -> np.ndarray:
    """``q`` new points by Bayesian optimisation: a Gaussian process (scikit-learn; Matern 5/2 with one length
    scale per coordinate, a white-noise term, hyperparameters by maximum likelihood) of the objective (clipped
    below at -1), the expected improvement over the best value maximised over 4000 uniform candidates and 1000
    perturbations of the five best points; a batch by the kriging believer (each chosen point added at its
    predicted mean, the kernel kept)."""
    import warnings

    from scipy.stats import norm
    from sklearn.exceptions import ConvergenceWarning
    from sklearn.gaussian_process import GaussianProcessRegressor
    from sklearn.gaussian_process.kernels import ConstantKernel, Matern, WhiteKernel

    d = X.shape[1]
    y = np.maximum(np.asarray(y, float), -1.0)
    kernel = (ConstantKernel(1.0, (1e-3, 1e3)) * Matern(np.full(d, 0.3), (1e-2, 1e1), nu=2.5)
              + WhiteKernel(1e-4, (1e-8, 1e-1)))
    gp = GaussianProcessRegressor(kernel, normalize_y=True, n_restarts_optimizer=2,
                                  random_state=int(rng.integers(2**31)))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        gp.fit(X, y)
    chosen = []
    Xb, yb = X.copy(), y.copy()
    for _ in range(q):
        best = np.argsort(yb)[:5]
        local = Xb[rng.choice(best, 1000)] + rng.normal(0.0, 1.0, (1000, d)) * rng.choice([0.01, 0.05, 0.15],
                                                                                          (1000, 1))
        cand = np.clip(np.vstack([rng.random((4000, d)), local]), 0.0, 1.0)
        mu, sd = gp.predict(cand, return_std=True)
        sd = np.maximum(sd, 1e-12)
        z = (yb.min() - mu) / sd
        ei = sd * (z * norm.cdf(z) + norm.pdf(z))
        x = cand[int(np.argmax(ei))]
        chosen.append(x)
        if len(chosen) < q:  # kriging believer
            Xb = np.vstack([Xb, x])
            yb = np.append(yb, gp.predict(x[None, :])[0])
            gp = GaussianProcessRegressor(gp.kernel_, normalize_y=True, optimizer=None).fit(Xb, yb)
    return np.array(chosen)


def _key(obj: float) -> float:
    """What the optimiser sees: NaN (an invalid case) as a large value, ``-inf`` as the floor."""
    if math.isnan(obj):
        return 1e6
    return max(obj, OBJECTIVE_FLOOR)


def minimise_counterexample(campaign, variant: str, ce: Evaluation, *, executor=None) -> tuple[Evaluation, int]:
    """A counterexample with as few dispersions applied as a greedy pass finds, and the runs it spent.

    Each dispersion of the campaign in turn is set back to nominal (not applied) on top of those already
    there; it stays at nominal when the case still fails. The result is ``ce`` itself when no dispersion can go.
    """
    reqs = campaign.requirements
    best = ce
    nominal = set(ce.nominal)
    runs = 0
    for d in campaign.dispersions:
        if d.name in nominal:
            continue
        trial = frozenset(nominal | {d.name})
        rec = evaluate_points(campaign, variant, [ce.u], nominal=trial, executor=executor)[0]
        runs += 1
        ev = _evaluation(rec, ce.number, reqs, trial)
        if ev.counterexample:
            nominal.add(d.name)
            best = ev
    return best, runs


def counterexample_toml(campaign, variant: str, ev: Evaluation, *, title: str = "counterexample") -> str:
    """A scenario file of the counterexample ``ev``: the full scenario (:func:`flexsat.config.dumps_scenario`,
    lossless) and the campaign's ``[requirements]``, so that ``flexsat simulate FILE`` re-runs it bit for bit
    and reports its margins."""
    from flexsat.config import dumps_scenario

    space = DispersionSpace.of(campaign)
    scn = space.scenario(ev.u, variant, ev.nominal, name=f"{campaign.name}-{variant}-{title}")
    head = [f"# {title} of campaign {campaign.name}, variant {variant} (flexsat falsify; docs/verification.md)",
            f"# search run {ev.number}; dispersions at nominal: {', '.join(sorted(ev.nominal)) or 'none'}",
            "# unit-cube coordinates: " + ", ".join(f"{lab} = {float(x)!r}" for lab, x in zip(space.labels, ev.u))]
    for k, v in ev.values.items():
        head.append(f"#   {k} = {v!r}")
    for n, m in ev.margins().items():
        head.append(f"#   requirement {n}: margin {m['margin']:.6g} at t = {m['crit_time']:.6g} s"
                    f" ({'met' if m['met'] else 'VIOLATED'})")
    return "\n".join(head) + "\n" + dumps_scenario(scn) + "\n" + requirements_toml(campaign.requirements)
