"""Small dense kernels for the filters (explicit loops: on 3x3 to 12x12 matrices they beat a BLAS call,
whose fixed cost is about a microsecond). Each writes or returns a fresh C-contiguous array."""

from __future__ import annotations

import numpy as np
from numba import njit

from flexsat.jit import KERNEL

__all__ = ["mm", "mm_bt", "mv", "inv3", "sym_into", "copy_into"]


@njit(**KERNEL)
def mm(A, B):
    """``A @ B``."""
    n, p = A.shape
    m = B.shape[1]
    C = np.zeros((n, m))
    for i in range(n):
        for k in range(p):
            a = A[i, k]
            if a != 0.0:
                for j in range(m):
                    C[i, j] += a * B[k, j]
    return C


@njit(**KERNEL)
def mm_bt(A, B):
    """``A @ B.T``."""
    n, p = A.shape
    m = B.shape[0]
    C = np.empty((n, m))
    for i in range(n):
        for j in range(m):
            acc = 0.0
            for k in range(p):
                acc += A[i, k] * B[j, k]
            C[i, j] = acc
    return C


@njit(**KERNEL)
def mv(A, x):
    """``A @ x``."""
    n, p = A.shape
    y = np.empty(n)
    for i in range(n):
        acc = 0.0
        for k in range(p):
            acc += A[i, k] * x[k]
        y[i] = acc
    return y


@njit(**KERNEL)
def inv3(S):
    """Inverse of a 3x3 matrix by cofactors (``S`` symmetric positive definite in the filters)."""
    a, b, c = S[0, 0], S[0, 1], S[0, 2]
    d, e, f = S[1, 0], S[1, 1], S[1, 2]
    g, h, k = S[2, 0], S[2, 1], S[2, 2]
    A = e * k - f * h
    B = -(d * k - f * g)
    C = d * h - e * g
    det = a * A + b * B + c * C
    out = np.empty((3, 3))
    out[0, 0] = A / det
    out[1, 0] = B / det
    out[2, 0] = C / det
    out[0, 1] = -(b * k - c * h) / det
    out[1, 1] = (a * k - c * g) / det
    out[2, 1] = -(a * h - b * g) / det
    out[0, 2] = (b * f - c * e) / det
    out[1, 2] = -(a * f - c * d) / det
    out[2, 2] = (a * e - b * d) / det
    return out


@njit(**KERNEL)
def sym_into(Pn, P):
    """``P <- (Pn + Pn^T) / 2``."""
    n = P.shape[0]
    for i in range(n):
        for j in range(n):
            P[i, j] = 0.5 * (Pn[i, j] + Pn[j, i])


@njit(**KERNEL)
def copy_into(A, out):
    """``out[:, :] <- A`` (same shape; a loop: numba's slice assignment compiles the error messages of its
    shape check, about a second of a cold start)."""
    n, m = out.shape
    for i in range(n):
        for j in range(m):
            out[i, j] = A[i, j]
