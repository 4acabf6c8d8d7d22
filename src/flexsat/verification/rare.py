"""Rare-failure probabilities: importance sampling around counterexamples, and plain Monte Carlo to check it.

The failure probability of a campaign variant is ``p = P(a run fails)`` under the campaign's dispersions,
i.e. the volume of the failure set in the unit cube of :class:`~flexsat.verification.space.DispersionSpace`
(the nominal density is 1 there). Plain Monte Carlo needs about ``100 / p`` runs for a 20 % relative error;
importance sampling draws the runs from a proposal density ``q`` concentrated near the failures and weights
each by ``w = 1 / q(u)``::

    p_hat = (1/n) sum_i w_i 1[fail_i],      se = std(w 1[fail]) / sqrt(n)

which is unbiased for any ``q`` that is positive wherever the nominal density is.

The proposal (docs/verification.md) is a *defensive mixture*: with probability ``alpha`` the nominal
(uniform) density, else a mixture of product truncated normals on ``[0, 1]^d`` centred on the counterexamples
(and the lowest-margin points) that the search found, one bandwidth per coordinate. The defensive part bounds
every weight by ``1 / alpha``, so the estimator's variance is finite whatever the failure set looks like.
Stages refit the centres and bandwidths on the failures found so far; each stage's estimate is unbiased given
the earlier ones and the stages are combined by their sizes, with the variance summed the same way. The
interval is ``p_hat +- z se`` cut at 0; with no failure at all it is ``[0, -ln(1 - confidence) max(w) / n]``
(the zero-count bound of a weighted sum, every weight at most ``max(w)``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from .falsify import evaluate_points
from .requirements import MARGIN_PREFIX, MET_PREFIX, objective
from .space import DispersionSpace

__all__ = ["Proposal", "Estimate", "ISRun", "importance_sampling", "monte_carlo", "mc_estimate", "margin_event",
           "failed", "is_interval"]


def failed(metrics: dict) -> bool:
    """A run fails when a requirement is not met (a campaign row's success test), or it has no margins."""
    met = [v for k, v in metrics.items() if k.startswith(MET_PREFIX)]
    return (not met) or any(v != 1.0 for v in met)


@dataclass(frozen=True)
class Estimate:
    """A probability with its two-sided interval at ``confidence``, the runs and failures it used."""

    p: float
    low: float
    high: float
    runs: int
    hits: int
    method: str
    confidence: float = 0.95
    ess: float = math.nan

    def overlaps(self, other: "Estimate") -> bool:
        return self.low <= other.high and other.low <= self.high

    def describe(self) -> dict[str, Any]:
        return {"p": self.p, "low": self.low, "high": self.high, "runs": self.runs, "hits": self.hits,
                "method": self.method, "confidence": self.confidence, "ess": self.ess}

    def __str__(self) -> str:
        return (f"p = {self.p:.3g} [{self.low:.3g}, {self.high:.3g}] ({self.method}, {self.runs} runs, "
                f"{self.hits} failures, {100 * self.confidence:g} %)")


@dataclass(frozen=True)
class Proposal:
    """``q(u) = alpha + (1 - alpha) (1/K) sum_k prod_j TN(u_j; c_kj, h_j, [0, 1])``."""

    centres: np.ndarray
    bandwidth: np.ndarray
    alpha: float = 0.2

    def sample(self, rng: np.random.Generator, n: int) -> np.ndarray:
        from scipy.stats import truncnorm

        K, d = self.centres.shape
        U = rng.random((n, d))
        kern = rng.random(n) >= self.alpha
        comp = rng.integers(0, K, n)
        for i in np.flatnonzero(kern):
            c, h = self.centres[comp[i]], self.bandwidth
            U[i] = truncnorm.ppf(rng.random(d), (0.0 - c) / h, (1.0 - c) / h, loc=c, scale=h)
        return np.clip(U, 0.0, 1.0)

    def density(self, U: np.ndarray) -> np.ndarray:
        from scipy.stats import truncnorm

        U = np.atleast_2d(U)
        h = self.bandwidth
        acc = np.zeros(U.shape[0])
        for c in self.centres:
            acc += np.prod(truncnorm.pdf(U, (0.0 - c) / h, (1.0 - c) / h, loc=c, scale=h), axis=1)
        return self.alpha + (1.0 - self.alpha) * acc / self.centres.shape[0]


def is_interval(weights: np.ndarray, hits: np.ndarray, confidence: float = 0.95) -> tuple[float, float, float]:
    """``(p_hat, variance of p_hat)`` of one stage, and its largest weight."""
    x = np.asarray(weights, float) * np.asarray(hits, float)
    n = x.size
    var = float(np.var(x, ddof=1)) / n if n > 1 else math.inf
    return float(np.mean(x)), var, float(np.max(weights))


@dataclass
class ISRun:
    """The samples of :func:`importance_sampling`: points, weights, stage, metrics (for other events)."""

    labels: tuple
    U: np.ndarray
    weights: np.ndarray
    stage: np.ndarray
    metrics: list
    proposals: list = field(default_factory=list)
    confidence: float = 0.95

    def estimate(self, event: Callable[[dict], bool] = failed, name: str = "importance sampling") -> Estimate:
        """The probability of ``event`` (a function of a run's metrics; default: the run fails)."""
        from scipy.stats import norm

        hits = np.array([bool(event(m)) for m in self.metrics])
        p_sum, var_sum, n_tot, wmax = 0.0, 0.0, 0, 0.0
        for s in np.unique(self.stage):
            k = self.stage == s
            p, var, wm = is_interval(self.weights[k], hits[k])
            n = int(np.count_nonzero(k))
            p_sum += n * p
            var_sum += n * n * var
            n_tot += n
            wmax = max(wmax, wm)
        p = p_sum / n_tot
        z = float(norm.ppf(0.5 + self.confidence / 2.0))
        x = self.weights * hits
        ess = float(x.sum() ** 2 / np.sum(x**2)) if np.any(x > 0) else 0.0
        if not np.any(hits):
            return Estimate(0.0, 0.0, -math.log(1.0 - self.confidence) * wmax / n_tot, n_tot, 0, name,
                            self.confidence, ess)
        se = math.sqrt(var_sum) / n_tot
        return Estimate(p, max(0.0, p - z * se), p + z * se, n_tot, int(hits.sum()), name, self.confidence, ess)


def _fit(U: np.ndarray, obj: np.ndarray, fail: np.ndarray, max_centres: int, h_min: float, h_max: float,
         h_default: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Centres: up to ``max_centres`` failures drawn at random (spread over the failure set, not only its
    deepest point), topped up with the lowest-margin points when fewer than 3; bandwidth: 1.5 times their
    spread per coordinate, in ``[h_min, h_max]`` (wide rather than narrow: a proposal that misses part of the
    failure set underestimates ``p`` with an interval too narrow to show it)."""
    order = np.argsort(np.where(np.isnan(obj), np.inf, obj))
    fails = np.flatnonzero(fail)
    pick = list(rng.choice(fails, min(max_centres, fails.size), replace=False)) if fails.size else []
    if len(pick) < 3:  # too few failures: the lowest-margin points as well
        pick = list(dict.fromkeys(pick + list(order[:3])))
    C = U[pick]
    h = 1.5 * np.std(C, axis=0, ddof=1) if len(pick) > 1 else np.full(U.shape[1], h_default)
    return C, np.clip(np.nan_to_num(h, nan=h_default), h_min, h_max)


def importance_sampling(campaign, variant: str, centres, *, runs: int = 200, stages: int = 2, seed: int = 0,
                        bandwidth: float | None = None, alpha: float = 0.2, max_centres: int = 30, executor=None,
                        confidence: float = 0.95, event: Callable[[dict], bool] | None = None,
                        progress: Callable[[int, int], None] | None = None) -> ISRun:
    """Importance-sampled runs of ``variant`` around ``centres`` (``(K, dim)`` points of the unit cube, e.g. the
    counterexamples of :func:`flexsat.verification.falsify.falsify`); ``runs`` in all, over ``stages`` stages
    (the first around ``centres`` with ``bandwidth``, by default 1.5 times the centres' spread per coordinate,
    each later one refitted on the failures so far; ``event``, a function of a run's metrics, targets the
    refits at a rarer event than failure, e.g. :func:`margin_event`)."""
    space = DispersionSpace.of(campaign)
    C = np.atleast_2d(np.asarray(centres, dtype=float))
    if C.shape[1] != space.dim:
        raise ValueError(f"centres need {space.dim} coordinates, got {C.shape[1]}")
    rng = np.random.default_rng(seed)
    if bandwidth is None:  # from the centres' spread (1.5 x, within [0.03, 0.3]); 0.1 for a single centre
        h0 = 1.5 * np.std(C, axis=0, ddof=1) if C.shape[0] > 1 else np.full(space.dim, 0.1)
        h0 = np.clip(h0, 0.03, 0.3)
    else:
        h0 = np.full(space.dim, float(bandwidth))
    prop = Proposal(C, h0, float(alpha))
    Us, ws, st, ms, props = [], [], [], [], []
    sizes = [runs // stages + (1 if s < runs % stages else 0) for s in range(stages)]
    done = 0
    for s, n in enumerate(sizes):
        U = prop.sample(rng, n)
        w = 1.0 / prop.density(U)
        recs = evaluate_points(campaign, variant, U, executor=executor, first=done)
        Us.append(U)
        ws.append(w)
        st += [s] * n
        ms += [r["metrics"] for r in recs]
        props.append(prop)
        done += n
        if progress:
            progress(done, runs)
        Uall = np.vstack(Us)
        obj = np.array([objective(campaign.requirements, m) if m else math.nan for m in ms])
        fail = np.array([(event or failed)(m) for m in ms])
        Cn, hn = _fit(Uall, obj, fail, max_centres, 0.03, 0.3, 0.1, rng)
        prop = Proposal(Cn, hn, float(alpha))
    return ISRun(space.labels, np.vstack(Us), np.concatenate(ws), np.array(st), ms, props, confidence)


def monte_carlo(campaign, variant: str, runs: int, *, first: int = 0, executor=None, chunk: int = 8,
                progress: Callable[[int, int], None] | None = None) -> list[dict]:
    """The campaign's own rows of runs ``first .. first + runs - 1`` for ``variant`` (its PCG64 streams: the
    plain Monte Carlo that importance sampling is checked against)."""
    from flexsat.campaign.cases import ChunkTask, default_run_function, run_chunk
    from flexsat.campaign.executors import SerialExecutor

    ex = executor or SerialExecutor()
    fn = default_run_function(campaign)
    idx = list(range(first, first + runs))
    tasks = [ChunkTask(campaign, tuple((i, (variant,)) for i in idx[k:k + chunk]), fn)
             for k in range(0, len(idx), chunk)]
    rows = []
    for batch in ex.map_unordered(run_chunk, tasks):
        rows += batch
        if progress:
            progress(len(rows), runs)
    return sorted(rows, key=lambda r: r["index"])


def mc_estimate(rows: list[dict], confidence: float = 0.95) -> Estimate:
    """Wilson interval of the failure fraction of campaign rows (``success`` false; invalid rows left out)."""
    from flexsat.campaign.stats import wilson_interval

    valid = [r for r in rows if r["status"] != "invalid"]
    k = sum(1 for r in valid if not r["success"])
    lo, hi = wilson_interval(k, len(valid), confidence)
    return Estimate(k / len(valid) if valid else math.nan, lo, hi, len(valid), k, "plain Monte Carlo", confidence)


def margin_event(requirement: str, below: float) -> Callable[[dict], bool]:
    """The event "``requirement``'s margin is below ``below``" (in its unit), e.g. a settling time later than
    the requirement by more than ``-below`` s."""
    key = MARGIN_PREFIX + requirement

    def event(m: dict) -> bool:
        v = m.get(key, -math.inf)
        return bool(math.isnan(v) or v < below)

    return event
