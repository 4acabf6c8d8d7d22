"""Input shapers for the flexible modes: ZV, ZVD and their multi-mode convolution.

A shaper is a train of impulses ``A_k`` at times ``t_k`` (``sum A_k = 1``, ``A_k > 0``); convolving a command
with it cancels the residual vibration of a mode of natural frequency ``w`` and damping ``z``
(Singer & Seering, "Preshaping command inputs to reduce system vibration", ASME J. Dyn. Sys. Meas. Control 112,
1990; Singhose, Seering & Singer, "Residual vibration reduction using vector diagrams to generate shaped inputs",
ASME J. Mech. Des. 116, 1994)::

    K = exp(-z pi / sqrt(1 - z^2)),   T = pi / (w sqrt(1 - z^2))   (half the damped period)
    ZV : A = [1, K] / (1 + K)                at [0, T]
    ZVD: A = [1, 2K, K^2] / (1 + K)^2        at [0, T, 2T]

ZV cancels the mode exactly at the design frequency; ZVD also zeroes the derivative of the residual with
respect to frequency, so it stays small for a frequency error (residual amplitude ratio ``cos^2(pi r / 2)`` for
an undamped mode at ``r = w_true / w``, against ``|cos(pi r / 2)|`` for ZV). A shaper for several modes is the
convolution of the single-mode shapers (its duration is the sum of theirs). Because every ``A_k > 0`` and
``sum A_k = 1``, a shaped profile is a convex combination of shifted copies: its peak acceleration and rate are
at most those of the unshaped profile and its total rotation is the same (docs/guidance.md).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

__all__ = ["Shaper", "zv", "zvd", "convolve", "identity", "mode_shaper", "modal_response", "modal_energy"]


class Shaper(NamedTuple):
    """Impulse train: ``amplitudes[k]`` at ``times[k]`` (s, ascending from 0); the amplitudes sum to 1."""

    times: np.ndarray
    amplitudes: np.ndarray

    @property
    def duration(self) -> float:
        """Time of the last impulse, s (what the shaper adds to a command's length)."""
        return float(self.times[-1]) if self.times.size else 0.0

    def residual_ratio(self, omega: float, zeta: float = 0.0) -> float:
        """Residual vibration of a mode (``omega``, ``zeta``) after the impulses, relative to one unit impulse:
        ``V = exp(-z w t_N) |sum_k A_k exp(z w t_k) exp(i w_d t_k)|`` (Singer & Seering 1990)."""
        wd = omega * math.sqrt(max(1.0 - zeta * zeta, 0.0))
        tN = self.duration
        c = np.sum(self.amplitudes * np.exp(zeta * omega * (self.times - tN)) * np.exp(1j * wd * self.times))
        return float(abs(c))


def identity() -> Shaper:
    """The unit impulse at 0 (no shaping)."""
    return Shaper(np.zeros(1), np.ones(1))


def _kT(omega: float, zeta: float) -> tuple[float, float]:
    if not (omega > 0.0 and 0.0 <= zeta < 1.0):
        raise ValueError(f"a shaper needs omega > 0 and 0 <= zeta < 1, got omega = {omega!r}, zeta = {zeta!r}")
    s = math.sqrt(1.0 - zeta * zeta)
    return math.exp(-zeta * math.pi / s), math.pi / (omega * s)


def zv(omega: float, zeta: float = 0.0) -> Shaper:
    """Zero-vibration shaper of one mode: ``[1, K] / (1 + K)`` at ``[0, T]``."""
    K, T = _kT(omega, zeta)
    return Shaper(np.array([0.0, T]), np.array([1.0, K]) / (1.0 + K))


def zvd(omega: float, zeta: float = 0.0) -> Shaper:
    """Zero-vibration-and-derivative shaper of one mode: ``[1, 2K, K^2] / (1 + K)^2`` at ``[0, T, 2T]``."""
    K, T = _kT(omega, zeta)
    return Shaper(np.array([0.0, T, 2.0 * T]), np.array([1.0, 2.0 * K, K * K]) / (1.0 + K) ** 2)


def convolve(a: Shaper, b: Shaper) -> Shaper:
    """The shaper of ``a`` followed by ``b``: impulses at ``t_i + t_j`` with ``A_i B_j`` (coincident times merged)."""
    t = (a.times[:, None] + b.times[None, :]).ravel()
    A = (a.amplitudes[:, None] * b.amplitudes[None, :]).ravel()
    order = np.argsort(t, kind="stable")
    t, A = t[order], A[order]
    keep_t, keep_A = [t[0]], [A[0]]
    for ti, Ai in zip(t[1:], A[1:]):
        if ti - keep_t[-1] <= 1e-12 * max(1.0, abs(ti)):
            keep_A[-1] += Ai
        else:
            keep_t.append(ti)
            keep_A.append(Ai)
    return Shaper(np.array(keep_t), np.array(keep_A))


def mode_shaper(kind: str, omega, zeta) -> Shaper:
    """Multi-mode shaper ``kind`` (``"none"``, ``"zv"``, ``"zvd"``) for the modes ``omega`` (rad/s), ``zeta``."""
    out = identity()
    if kind == "none":
        return out
    one = {"zv": zv, "zvd": zvd}[kind]
    for w, z in zip(np.atleast_1d(omega), np.atleast_1d(zeta)):
        out = convolve(out, one(float(w), float(z)))
    return out


def modal_response(t, accel_B, omega, zeta, delta):
    """Open-loop response of decoupled modes to a body acceleration: ``eta_j`` and ``eta_dot_j`` on the grid ``t``.

    Each mode obeys ``eta_ddot + 2 zeta w eta_dot + w^2 eta = -delta_j . a(t)`` (the modal equation of
    docs/conventions.md with the hub acceleration ``a = omega_dot`` prescribed), from rest; ``a`` is linear
    between the samples (``scipy.signal.lsim``, exact for that input). Returns ``(eta, eta_dot)``, ``(n, m)``.
    """
    from scipy import signal

    t = np.asarray(t, dtype=float)
    a = np.asarray(accel_B, dtype=float).reshape(t.size, 3)
    omega, zeta = np.atleast_1d(np.asarray(omega, dtype=float)), np.atleast_1d(np.asarray(zeta, dtype=float))
    delta = np.asarray(delta, dtype=float).reshape(omega.size, 3)
    eta = np.zeros((t.size, omega.size))
    eta_dot = np.zeros_like(eta)
    for j, (w, z) in enumerate(zip(omega, zeta)):
        sys = signal.StateSpace([[0.0, 1.0], [-w * w, -2.0 * z * w]], [[0.0], [1.0]], np.eye(2), np.zeros((2, 1)))
        _, y, _ = signal.lsim(sys, -(a @ delta[j]), t, interp=True)
        eta[:, j], eta_dot[:, j] = y[:, 0], y[:, 1]
    return eta, eta_dot


def modal_energy(eta, eta_dot, omega):
    """Energy of each mode ``E_j = (eta_dot_j^2 + w_j^2 eta_j^2) / 2`` (unit modal mass), ``(n, m)``."""
    omega = np.atleast_1d(np.asarray(omega, dtype=float))
    return 0.5 * (np.asarray(eta_dot) ** 2 + (omega[None, :] * np.asarray(eta)) ** 2)
