"""Quadratic programming for the LNMPC (docs/model.md §5).

Public API::

    from flexsat.qp import QPProblem, QPSolution, WarmStart, make_solver, BACKENDS
    solver = make_solver("active_set", H)      # factors H once
    sol = solver.solve(f, A, b, warm=WarmStart(x=x_prev, active=W_prev))

Problem ``min 1/2 x'Hx + f'x  s.t.  A x <= b``; multipliers ``lam >= 0`` with
``H x + f + A' lam = 0`` (:mod:`flexsat.qp.problem`). The compiled solver kernel
for use from other numba kernels is :func:`flexsat.qp.active_set.active_set_kernel`.
"""

from flexsat.qp.active_set import (
    ActiveSetSolver,
    active_set_kernel,
    factor_hessian,
    make_workspace,
    stack_hessian,
)
from flexsat.qp.backends import BACKENDS, BackendUnavailableError, backend_available, make_solver
from flexsat.qp.problem import STATUSES, QPProblem, QPSolution, WarmStart, duality_gap, kkt_residuals

__all__ = [
    "QPProblem",
    "QPSolution",
    "WarmStart",
    "make_solver",
    "BACKENDS",
    "BackendUnavailableError",
    "backend_available",
    "STATUSES",
    "ActiveSetSolver",
    "active_set_kernel",
    "factor_hessian",
    "stack_hessian",
    "make_workspace",
    "kkt_residuals",
    "duality_gap",
]
