"""Seeded QP fuzz bank (tests/qp_fuzz.py): the own solver against DAQP and an independent KKT check.

1,500 problems over the six kinds of :data:`qp_fuzz.KINDS` (random, degenerate with known
optimum, badly scaled, rank-deficient, infeasible, MPC-like; ``n <= 60``, ``m <= 250``), each
solved cold and warm. The 10,000-problem bank is the command
``PYTHONPATH=src python tests/qp_fuzz.py --n-problems 10000 --seed 0 [--boundscheck]``.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("daqp")

from qp_fuzz import KINDS, bank, run_bank, summary  # noqa: E402

from flexsat.blas import single_threaded_blas  # noqa: E402

N_PROBLEMS = 1500
SEED = 20261216

# classes of a flexsat/DAQP disagreement in which flexsat's verdict is the checked one
_FLEXSAT_CHECKED = ("flexsat certified optimal", "DAQP fails KKT", "infeasible by construction",
                    "both pass KKT (ill-conditioned)")


@pytest.fixture(scope="module")
def outcomes():
    with single_threaded_blas():
        return run_bank(N_PROBLEMS, SEED)


@pytest.fixture(scope="module")
def stats(outcomes):
    return summary(outcomes)


def test_bank_covers_every_kind_and_verdict(outcomes, stats):
    kinds = {o.kind for o in outcomes}
    assert kinds == set(KINDS)
    assert stats["cold_status"]["optimal"] > 0.6 * N_PROBLEMS
    assert stats["cold_status"]["infeasible"] >= N_PROBLEMS // len(KINDS)  # the infeasible kind at least
    assert max(o.n for o in outcomes) >= 55 and max(o.m for o in outcomes) >= 230


def test_optimal_verdicts_pass_an_independent_kkt_check(stats):
    assert stats["optimal_failing_kkt_cold"] == 0
    assert stats["optimal_failing_kkt_warm"] == 0


def test_infeasible_verdicts_hold(stats):
    assert stats["feasible_called_infeasible"] == 0
    assert stats["infeasible_called_optimal"] == 0
    assert stats["infeasible_uncertified"] == 0


def test_warm_start_never_changes_the_verdict(outcomes, stats):
    """Certified verdicts never contradict; a status differs only where one start could not certify its
    verdict even after the refinement pass ("inaccurate"). On the native build of this machine the
    10,000-problem bank has none; another build (NUMBA_BOUNDSCHECK, another CPU) may round one of
    them differently, hence the allowance of one in a thousand."""
    assert stats["warm_cold_verdicts_contradict"] == 0
    differ = [(o.index, o.cold, o.warm) for o in outcomes if o.cold != o.warm]
    assert all("inaccurate" in (cold, warm) for _, cold, warm in differ), differ
    assert len(differ) <= 0.001 * N_PROBLEMS, differ
    # both certified optimal on a strictly convex QP: the same point up to the conditioning
    assert stats["warm_cold_max_dx"] <= 1e-5


def test_every_disagreement_with_daqp_is_explained(outcomes, stats):
    """Either flexsat's verdict is the certified one, or flexsat says "inaccurate" (rare)."""
    unexplained = [
        (o.index, o.kind, o.daqp_class) for o in outcomes
        if o.daqp_class not in (None, "agree") and not o.daqp_class.endswith(_FLEXSAT_CHECKED)
        and o.cold != "inaccurate"
    ]
    assert not unexplained, unexplained[:10]
    inaccurate = stats["cold_status"].get("inaccurate", 0)
    assert inaccurate <= 0.005 * N_PROBLEMS


def test_feasible_problems_are_solved(outcomes):
    """Feasible by construction: "optimal" except for a few "inaccurate" (on this machine all of the
    badly scaled kind; another CPU's rounding may move one elsewhere, so the kind is not asserted)."""
    bad = [(o.index, o.kind, o.cold) for o in outcomes if o.feasible is True and o.cold != "optimal"]
    assert all(st == "inaccurate" for _, _, st in bad), bad
    assert len(bad) <= 0.005 * N_PROBLEMS


def test_bank_is_reproducible():
    a = [p for _, _, p in bank(12, SEED)]
    b = [p for _, _, p in bank(12, SEED)]
    for p, q in zip(a, b):
        assert p.kind == q.kind
        for name in ("H", "f", "A", "b"):
            assert np.array_equal(getattr(p, name), getattr(q, name))
