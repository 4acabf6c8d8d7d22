"""BLAS/LAPACK threading for reproducible set-up computations (bottom layer).

Every piece of flexsat that factorises or multiplies small matrices during the set-up of a run
(controllers, observers, the closed loop) does so inside :func:`single_threaded_blas`, so that a
result never depends on the caller's thread pool or on the core count.
"""

from __future__ import annotations

import contextlib

__all__ = ["single_threaded_blas"]

_BLAS_CONTROLLER: list = []  # threadpoolctl.ThreadpoolController, created on first use (False: unavailable)


@contextlib.contextmanager
def single_threaded_blas():
    """Limit BLAS/LAPACK to one thread inside the block (``threadpoolctl``; a no-op without it).

    The set-up of a run (Cholesky factor of the MPC Hessian, cost matrices, Lyapunov equation,
    allocation pseudo-inverse) makes a few LAPACK calls on matrices of tens of rows. OpenBLAS runs
    them with one thread per core; when the cores are busy (campaign workers, other processes) its
    thread hand-offs stall for milliseconds per call, which made ``build_controller`` cost 0.1 to
    0.3 s instead of 2 to 10 ms (``benchmarks/``). One thread is always fast at these sizes. The
    numbers also stop depending on the core count (the baseline's differed by ~1e-10 between one and
    two threads). Process-global while active: other threads see one BLAS thread meanwhile.
    """
    if not _BLAS_CONTROLLER:
        try:
            import scipy.linalg  # noqa: F401  (load scipy's OpenBLAS so that it is limited too)
            from threadpoolctl import ThreadpoolController

            _BLAS_CONTROLLER.append(ThreadpoolController())
        except ImportError:
            _BLAS_CONTROLLER.append(False)
    tc = _BLAS_CONTROLLER[0]
    if tc is False:
        yield
        return
    with tc.limit(limits=1, user_api="blas"):
        yield
