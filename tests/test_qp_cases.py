"""Random and hand-made QP cases shared by the QP-layer tests (docs/model.md §5 Q1, Q4).

All problems are ``min 1/2 x'Hx + f'x  s.t.  A x <= b`` with ``H`` SPD. The other
``tests/test_qp_*.py`` files import the generators from here (pytest puts the
``tests`` directory on ``sys.path``).
"""

from __future__ import annotations

import numpy as np


def random_spd(rng, n, log10_cond):
    """SPD matrix ``Q diag(10^t) Q'`` with ``t`` spread over ``[0, log10_cond]``."""
    Q, _ = np.linalg.qr(rng.standard_normal((n, n)))
    eig = 10.0 ** rng.uniform(0.0, log10_cond, n)
    H = (Q * eig) @ Q.T
    return 0.5 * (H + H.T)


def random_feasible_qp(rng, n=None, m=None):
    """Random strictly convex QP with a guaranteed feasible point (docs/model.md §5 Q1).

    ``n <= 60``, ``m <= 200``. Rows are dense or sparse Gaussian; ``b = A x_f + s``
    with slack ``s >= 0`` (about 10 % exactly zero, so ``x_f`` is a degenerate
    feasible point); ``f`` pulls the unconstrained minimiser away from ``x_f`` so
    that constraints bind.

    Returns
    -------
    H, f, A, b, x_f
    """
    if n is None:
        n = int(rng.integers(1, 61))
    if m is None:
        m = int(rng.integers(0, 201))
    H = random_spd(rng, n, rng.uniform(0.0, 4.0))
    A = rng.standard_normal((m, n))
    if m and rng.random() < 0.5:
        A *= rng.random((m, n)) < 0.3  # sparse rows (some may be zero rows)
    A *= 10.0 ** rng.uniform(-1.0, 1.0, (m, 1))  # row scaling
    x_f = rng.standard_normal(n)
    slack = rng.exponential(1.0, m) * (rng.random(m) > 0.1)
    b = A @ x_f + slack
    x_target = x_f + 3.0 * rng.standard_normal(n)
    f = -H @ x_target
    return H, f, A, b, x_f


def random_infeasible_qp(rng, kind):
    """Random QP whose feasible set is empty (docs/model.md §5 Q4).

    ``kind``: ``"pair"`` (``a'x <= beta`` and ``-a'x <= -beta - delta`` among
    random feasible rows), ``"box"`` (``x >= 1`` and ``sum x <= n - 1``),
    ``"zero_row"`` (``0'x <= -1``), ``"triangle"`` (three half-planes in a
    2-D subspace with empty intersection).
    """
    n = int(rng.integers(2, 41))
    H = random_spd(rng, n, rng.uniform(0.0, 3.0))
    f = rng.standard_normal(n)
    m0 = int(rng.integers(0, 60))
    A0 = rng.standard_normal((m0, n))
    b0 = A0 @ rng.standard_normal(n) + rng.random(m0)
    if kind == "pair":
        a = rng.standard_normal(n)
        beta = rng.standard_normal()
        delta = 10.0 ** rng.uniform(-3, 0)
        Ab = np.vstack([a, -a])
        bb = np.array([beta, -beta - delta])
    elif kind == "box":
        Ab = np.vstack([-np.eye(n), np.ones((1, n))])
        bb = np.concatenate([-np.ones(n), [n - 1.0]])
    elif kind == "zero_row":
        Ab = np.zeros((1, n))
        bb = np.array([-1.0])
    elif kind == "triangle":
        e1, e2 = np.eye(n)[0], np.eye(n)[1]
        Ab = np.vstack([-e1, -e2, e1 + e2])
        bb = np.array([-1.0, -1.0, 1.0])
    else:
        raise ValueError(kind)
    A = np.vstack([A0, Ab])
    b = np.concatenate([b0, bb])
    perm = rng.permutation(A.shape[0])
    return H, f, A[perm], b[perm]


def test_generators_are_as_advertised():
    rng = np.random.default_rng(0)
    for _ in range(20):
        H, f, A, b, x_f = random_feasible_qp(rng)
        assert np.all(np.linalg.eigvalsh(H) > 0)
        assert np.all(A @ x_f <= b + 1e-12)
        assert H.shape[0] <= 60 and A.shape[0] <= 200
    for kind in ("pair", "box", "zero_row", "triangle"):
        H, f, A, b = random_infeasible_qp(rng, kind)
        assert np.all(np.linalg.eigvalsh(H) > 0)
