"""Run handles: a named tuple of per-run data passed across the compiled boundary as one pointer.

A compiled kernel called from Python unboxes every argument on every call: a
:class:`typing.NamedTuple` such as :class:`~flexsat.dynamics.model.PlantModel` (53 fields, 18 arrays)
costs a few microseconds per call, which is most of the Python-to-kernel overhead of the closed
loop's 10^4 inner periods per simulated 100 s. A :class:`RunHandle` wraps such a tuple (the
*payload*, itself a named structure of the caller's, e.g. ``LoopRun``) in a numba
:class:`~numba.experimental.structref.StructRef`: numba then unboxes one reference-counted pointer
and the kernel reads ``handle.payload.<field>`` (the arrays are the caller's own, not copies: what a
kernel writes into them, the caller sees).

Build a handle with :func:`make_handle` (a cached compiled constructor: the proxy's own constructor
would be compiled anew in every process). The payload's class must be importable (a module-level
NamedTuple), so that the kernels taking the handle are cached as every other flexsat kernel.
"""

from __future__ import annotations

from numba import njit, types
from numba.experimental import structref

from flexsat.jit import KERNEL

__all__ = ["RunHandle", "RunHandleType", "make_handle"]


@structref.register
class RunHandleType(types.StructRef):
    """The numba type of a :class:`RunHandle` (one field, ``payload``; its type is the payload's)."""

    def preprocess_fields(self, fields):
        return tuple((name, types.unliteral(typ)) for name, typ in fields)


class RunHandle(structref.StructRefProxy):
    """Python side of a run handle; build it with :func:`make_handle`, read it in kernels as
    ``handle.payload``."""

    @property
    def payload(self):
        """The wrapped named tuple (boxed anew on every access from Python)."""
        return _payload(self)


structref.define_proxy(RunHandle, RunHandleType, ["payload"])


@njit(**KERNEL)
def make_handle(payload):
    """A :class:`RunHandle` holding ``payload`` (a named tuple; its arrays are referenced, not copied)."""
    return RunHandle(payload)


@njit(**KERNEL)
def _payload(handle):
    return handle.payload
