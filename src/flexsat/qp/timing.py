"""A monotonic clock readable inside compiled kernels (the QP solve times of the compiled MPC step).

:func:`monotonic_ns` is ``clock_gettime(CLOCK_MONOTONIC)`` in nanoseconds, the clock behind
:func:`time.perf_counter` and :func:`time.monotonic_ns` on Linux, called from nopython code. The call is
emitted by symbol name (resolved in the process at load time), not through a ``ctypes`` function pointer,
so the kernels that read the clock stay cacheable.
"""

from __future__ import annotations

from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

__all__ = ["monotonic_ns"]

_CLOCK_MONOTONIC = 1  # <time.h> on Linux


@intrinsic
def monotonic_ns(typingctx):
    """``CLOCK_MONOTONIC`` in integer nanoseconds (nopython only; equals :func:`time.monotonic_ns`)."""

    def codegen(context, builder, signature, args):
        i64 = ir.IntType(64)
        i32 = ir.IntType(32)
        timespec = ir.LiteralStructType([i64, i64])  # struct timespec {time_t tv_sec; long tv_nsec;} (LP64)
        fnty = ir.FunctionType(i32, [i32, timespec.as_pointer()])
        fn = cgutils.get_or_insert_function(builder.module, fnty, "clock_gettime")
        ts = cgutils.alloca_once(builder, timespec)
        builder.call(fn, [ir.Constant(i32, _CLOCK_MONOTONIC), ts])
        sec = builder.load(cgutils.gep_inbounds(builder, ts, 0, 0))
        nsec = builder.load(cgutils.gep_inbounds(builder, ts, 0, 1))
        return builder.add(builder.mul(sec, ir.Constant(i64, 1_000_000_000)), nsec)

    return types.int64(), codegen
