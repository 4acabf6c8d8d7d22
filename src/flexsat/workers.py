"""Worker processes that die with their parent (bottom layer: the campaign pool and ``reproduce --jobs``).

Workers never outlive the process that started them, even after ``kill -9``:

* on Linux each worker asks the kernel for ``SIGKILL`` when its parent dies
  (``prctl(PR_SET_PDEATHSIG)``, prctl(2)); with the ``spawn`` context the parent is the
  process that created the pool, and the signal arrives even inside a compiled kernel;
* everywhere, a daemon thread of each worker waits on :func:`multiprocessing.parent_process`'s
  sentinel and exits the worker when the parent ends (between compiled calls).

The resource tracker and the forkserver of :mod:`multiprocessing` then end by themselves (their
pipes reach EOF). ``PR_SET_PDEATHSIG`` follows the thread that created the worker, which must
outlive the pool. Every worker also limits BLAS to one thread (tiny matrices; ``jobs`` workers on
``jobs`` cores).
"""

from __future__ import annotations

import concurrent.futures as cf
import ctypes
import multiprocessing as mp
import multiprocessing.connection
import os
import signal
import sys
import threading

__all__ = ["default_context", "worker_init", "process_pool"]


def default_context() -> str:
    """``spawn`` on Linux (the workers' parent is the caller: PR_SET_PDEATHSIG watches it), else
    ``forkserver`` where the platform has it, else ``spawn``; never ``fork`` (numba and threads)."""
    if sys.platform.startswith("linux"):
        return "spawn"  # the workers' parent is the campaign: PR_SET_PDEATHSIG watches it
    return "forkserver" if "forkserver" in mp.get_all_start_methods() else "spawn"


_PR_SET_PDEATHSIG = 1  # <linux/prctl.h>


def _exit_when_ready(sentinel) -> None:
    multiprocessing.connection.wait([sentinel])
    os._exit(1)  # the campaign is gone: nothing of this worker's is worth finishing


def _die_with_parent(campaign_pid: int) -> None:
    """Worker initializer: end this worker when process ``campaign_pid`` ends (see the module docstring)."""
    if sys.platform.startswith("linux") and os.getppid() == campaign_pid:
        try:
            ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
        except (OSError, AttributeError):  # pragma: no cover - no prctl in this libc
            pass
        if os.getppid() != campaign_pid:  # the campaign died before prctl took effect
            os._exit(1)
    parent = mp.parent_process()
    if parent is not None and getattr(parent, "sentinel", None) is not None:
        threading.Thread(target=_exit_when_ready, args=(parent.sentinel,), daemon=True,
                         name="flexsat-parent-watch").start()


def worker_init(campaign_pid: int) -> None:
    """Initializer of every pool worker: die with the parent process, then one BLAS thread."""
    _die_with_parent(campaign_pid)
    _one_blas_thread()


def _one_blas_thread() -> None:
    """Worker initializer: limit BLAS to one thread per worker process.

    With ``jobs`` workers on ``jobs`` cores, OpenBLAS helper threads in every
    worker compete for the same cores; the benchmark suite measured 1 -> 2
    worker scaling efficiency of 72 % with them and 84 % without
    (``make bench``, section 1e). The simulations use tiny matrices, so BLAS
    threading never pays here.
    """
    try:
        import numpy  # noqa: F401
        import scipy.linalg  # noqa: F401
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover - threadpoolctl is a dependency
        return
    threadpool_limits(limits=1, user_api="blas")


def process_pool(jobs: int, *, context: str | None = None) -> cf.ProcessPoolExecutor:
    """A :class:`~concurrent.futures.ProcessPoolExecutor` of ``jobs`` workers that die with this process."""
    return cf.ProcessPoolExecutor(max_workers=int(jobs), mp_context=mp.get_context(context or default_context()),
                                  initializer=worker_init, initargs=(os.getpid(),))
