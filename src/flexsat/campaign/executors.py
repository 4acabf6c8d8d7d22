"""Where campaign work units run: in-process, a local process pool, or a Dask cluster.

Every executor has the same small interface (the contract):

``map_unordered(fn, tasks)``
    Call ``fn(task)`` for each task and yield the results *as they complete*
    (any order). At most ``max_in_flight`` tasks are submitted at a time, so a
    campaign of millions of runs never builds millions of futures. An exception
    raised by ``fn`` propagates (campaign work functions catch per-run errors
    themselves, so this only happens for infrastructure failures).
``workers``
    Number of parallel slots (used to size chunks).
``description``
    One line for provenance.
``close()``
    Release the processes / connection; executors are context managers.

``fn`` and the tasks must be picklable by reference (module-level functions and
dataclasses of importable modules): process pools pickle them to send them to
workers. Dask is imported only by :class:`DaskExecutor`.

Workers are started with the ``spawn`` context on Linux and ``forkserver`` where
another platform has it, else ``spawn`` (never ``fork``: numba and threads do not
survive it). Compiled numba kernels are cached on disk (``cache=True``), so
workers load rather than recompile them.

Workers die with the campaign process, even after ``kill -9`` (no orphans):

* on Linux each worker asks the kernel for ``SIGKILL`` when its parent dies
  (``prctl(PR_SET_PDEATHSIG)``, prctl(2)); with ``spawn`` the parent is the
  campaign process itself, and the signal arrives even while the worker is inside
  a compiled kernel that holds the GIL;
* everywhere, a daemon thread of each worker waits on
  :func:`multiprocessing.parent_process`'s sentinel (a pipe that reaches EOF, or
  on Windows a process handle that is signalled, when the campaign process ends)
  and exits the worker; it needs the GIL, so it acts between compiled calls.

The helper processes of :mod:`multiprocessing` then end by themselves: the
resource tracker and the forkserver read pipes whose last writers were the
campaign and its workers, reach EOF and exit. Prefer the ``spawn`` default on
Linux; the pool's workers are created by the thread that first calls
``map_unordered`` (``PR_SET_PDEATHSIG`` follows the creating thread), which must
outlive the pool, as :func:`flexsat.campaign.run_campaign` does.
"""

from __future__ import annotations

import concurrent.futures as cf
import logging
import multiprocessing as mp
import os
import re
from typing import Any, Callable, Iterable, Iterator

from flexsat.workers import default_context as _default_context
from flexsat.workers import worker_init as _worker_init

from .spec import CampaignError

__all__ = ["SerialExecutor", "ProcessExecutor", "DaskExecutor", "make_executor", "check_scheduler_address",
           "DEFAULT_CONNECT_TIMEOUT_S"]

log = logging.getLogger(__name__)


class _Base:
    workers: int = 1
    description: str = ""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    def close(self) -> None:
        pass


class SerialExecutor(_Base):
    """Run tasks one after the other in this process (``--jobs 1``)."""

    def __init__(self):
        self.workers = 1
        self.description = "serial (in-process)"

    def map_unordered(self, fn: Callable[[Any], Any], tasks: Iterable[Any]) -> Iterator[Any]:
        for t in tasks:
            yield fn(t)


class ProcessExecutor(_Base):
    """A local :class:`concurrent.futures.ProcessPoolExecutor` with ``jobs`` workers.

    Parameters
    ----------
    jobs : number of worker processes (>= 1).
    context : multiprocessing start method, ``"forkserver"`` or ``"spawn"`` (default: spawn on
        Linux, else forkserver where available).
    max_in_flight : tasks submitted ahead (default ``2 * jobs``).
    """

    def __init__(self, jobs: int, *, context: str | None = None, max_in_flight: int | None = None):
        if jobs < 1:
            raise ValueError(f"jobs must be >= 1, got {jobs}")
        ctx_name = context or _default_context()
        if ctx_name not in ("forkserver", "spawn"):
            raise ValueError(f"context must be 'forkserver' or 'spawn', got {ctx_name!r}")
        self.workers = int(jobs)
        self.max_in_flight = int(max_in_flight or 2 * jobs)
        self._pool = cf.ProcessPoolExecutor(
            max_workers=jobs, mp_context=mp.get_context(ctx_name), initializer=_worker_init,
            initargs=(os.getpid(),),
        )
        self.description = f"local process pool ({jobs} workers, {ctx_name})"

    def map_unordered(self, fn, tasks):
        it = iter(tasks)
        pending: set[cf.Future] = set()
        try:
            for t in it:
                pending.add(self._pool.submit(fn, t))
                if len(pending) >= self.max_in_flight:
                    break
            while pending:
                done, pending = cf.wait(pending, return_when=cf.FIRST_COMPLETED)
                for f in done:
                    yield f.result()
                for t in it:
                    pending.add(self._pool.submit(fn, t))
                    if len(pending) >= self.max_in_flight:
                        break
        finally:
            for f in pending:
                f.cancel()

    def close(self):
        self._pool.shutdown(wait=True, cancel_futures=True)


DEFAULT_CONNECT_TIMEOUT_S = 5.0

_ADDRESS = re.compile(r"^(?:(?P<scheme>[a-z][a-z0-9+.-]*)://)?(?P<host>\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.-]+)"
                      r"(?::(?P<port>[0-9]{1,5}))?/?$")
_SCHEMES = ("tcp", "tls", "ws", "wss", "ucx")


def check_scheduler_address(address: str) -> None:
    """Refuse what cannot be a dask scheduler address (``[SCHEME://]HOST:PORT``) with :class:`CampaignError`."""
    if address.startswith("inproc://"):
        return  # in-process scheduler (inproc://IP/PID/N), for tests
    m = _ADDRESS.match(address.strip())
    hint = "expected [tcp://]HOST:PORT, e.g. tcp://127.0.0.1:8786"
    if not m:
        raise CampaignError(f"--scheduler {address!r} is not a scheduler address ({hint})")
    scheme = m.group("scheme") or "tcp"
    if scheme not in _SCHEMES:
        raise CampaignError(f"--scheduler {address!r}: unknown protocol {scheme!r} (one of {', '.join(_SCHEMES)})")
    if m.group("port") is None:
        raise CampaignError(f"--scheduler {address!r} has no port ({hint})")
    if m.group("port") is not None and not 0 < int(m.group("port")) < 65536:
        raise CampaignError(f"--scheduler {address!r}: port out of range 1..65535")


class DaskExecutor(_Base):
    """Tasks on an existing ``dask.distributed`` cluster (``--scheduler ADDRESS``).

    Parameters
    ----------
    address : scheduler address (``tcp://host:8786``) or a ``distributed.Client``-compatible
        cluster object (e.g. a ``LocalCluster``).
    max_in_flight : tasks submitted ahead (default ``2 *`` the cluster's total threads).
    connect_timeout : seconds to reach the scheduler before :class:`CampaignError`.

    A malformed address or an unreachable scheduler is a :class:`CampaignError` with one line
    (checked before dask is imported, then by connecting with ``connect_timeout``).

    The workers need flexsat importable (the same environment), and the module of every
    ``controller.entry`` a variant names (``kind = "python"``: each worker imports it by name;
    install it there or put it on the workers' ``PYTHONPATH``, docs/controllers.md); results come back to
    this process, which alone writes files, so workers need no shared file system.
    """

    def __init__(self, address, *, max_in_flight: int | None = None,
                 connect_timeout: float = DEFAULT_CONNECT_TIMEOUT_S):
        if isinstance(address, str):
            check_scheduler_address(address)
        try:
            from distributed import Client  # imported only when a cluster is asked for
        except ImportError:
            raise CampaignError("--scheduler needs dask.distributed: pip install 'flexsat[dask]'") from None
        try:
            self._client = Client(address, set_as_default=False, timeout=connect_timeout)
        except (OSError, TimeoutError) as exc:  # distributed raises OSError("Timed out trying to connect ...")
            first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
            raise CampaignError(f"cannot connect to the dask scheduler at {address}: {first}") from None
        nthreads = sum(self._client.nthreads().values()) or 1
        self.workers = int(nthreads)
        self.max_in_flight = int(max_in_flight or 2 * nthreads)
        addr = getattr(self._client.scheduler, "address", str(address))
        self.description = f"dask.distributed cluster at {addr} ({nthreads} threads)"

    def map_unordered(self, fn, tasks):
        from distributed import as_completed

        it = iter(tasks)
        first = []
        for t in it:
            first.append(self._client.submit(fn, t, pure=False))
            if len(first) >= self.max_in_flight:
                break
        if not first:
            return
        ac = as_completed(first, loop=self._client.loop)
        try:
            for fut in ac:
                result = fut.result()
                fut.release()
                for t in it:
                    ac.add(self._client.submit(fn, t, pure=False))
                    break
                yield result
        finally:
            for fut in list(ac.futures):
                fut.cancel()

    def close(self):
        self._client.close()


def make_executor(jobs: int = 1, scheduler: str | None = None, *,
                  connect_timeout: float = DEFAULT_CONNECT_TIMEOUT_S):
    """``DaskExecutor(scheduler)`` if given, else ``ProcessExecutor(jobs)`` for ``jobs > 1``, else serial.

    ``jobs = 0`` means one worker per CPU core.
    """
    if scheduler is not None:
        return DaskExecutor(scheduler, connect_timeout=connect_timeout)
    if jobs == 0:
        jobs = os.cpu_count() or 1
    if jobs < 0:
        raise CampaignError(f"--jobs must be >= 0, got {jobs}")
    return ProcessExecutor(jobs) if jobs > 1 else SerialExecutor()
