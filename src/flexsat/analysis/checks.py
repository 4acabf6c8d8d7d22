"""Checks of the linearisation against the nonlinear plant (docs/analysis.md §1.2).

* :func:`jacobian_check`: the analytic Jacobian of :func:`flexsat.analysis.linear.linearize_plant` against central
  differences of :meth:`flexsat.dynamics.plant.Plant.derivative` (relative, in the max norm of each matrix).
* :func:`chirp_check`: a small-amplitude exponential chirp of body torque about one axis, applied to the nonlinear
  plant (RK4 at ``dt``, the input held over each step), then a zero-input ring-down until the modes have decayed;
  the frequency response ``Y(f) / U(f)`` of the whole record (both start and end at rest, so the ratio of the
  DFTs is the sampled system's response) against the linear model discretised with the same hold, for the outputs
  ``omega_BN_B_dot`` (the plant derivative's rate rows) and ``eta``, on the DFT bins of the band
  ``[f_lo, f_hi]`` where the input has energy (``|U| >= 0.1 max |U|`` in the band) and the response is not in a
  deep anti-resonance (``|H| >= 1e-3`` of its largest value in the band).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flexsat.analysis.linear import LinearModel, discretize_zoh, finite_difference_jacobian

__all__ = ["jacobian_check", "ChirpCheck", "chirp_check"]


def jacobian_check(plant, lin: LinearModel) -> tuple[float, float]:
    """``(err_A, err_B)``: ``max|A - A_fd| / max|A|`` and the same for ``B``."""
    A, B = finite_difference_jacobian(plant, lin)
    return (float(np.max(np.abs(A - lin.A)) / np.max(np.abs(lin.A))),
            float(np.max(np.abs(B - lin.B)) / np.max(np.abs(lin.B))))


@dataclass(frozen=True)
class ChirpCheck:
    """Largest differences between the chirp run's frequency response and the linear model's, over the compared
    bins: magnitude (dB) and phase (deg); ``f_hi`` the top of the band (Hz), ``bins`` the bins compared, ``amplitude``
    the chirp's torque (N m)."""

    max_db: float
    max_deg: float
    f_lo: float
    f_hi: float
    bins: int
    amplitude: float
    worst: str


def chirp_check(plant, lin: LinearModel, G_pinv, *, axis: int = 0, f_lo: float = 0.02, f_hi: float = 33.3,
                t_chirp: float = 200.0, t_ring: float = 400.0, dt: float = 1e-3, amplitude: float = 1e-3) -> ChirpCheck:
    """The chirp comparison of the module docstring, body torque ``amplitude`` (N m) about ``axis`` through the
    minimum-norm allocation ``tau = -G^+ u``."""
    n = plant.n_wheels
    N = plant.n_modes
    idx = lin.meta["state_index"]
    x = lin.meta["x0"].copy()
    ns = int(round((t_chirp + t_ring) / dt))
    t = np.arange(ns) * dt
    k = np.log(f_hi / f_lo) / t_chirp
    ph = 2.0 * np.pi * f_lo * (np.exp(k * np.minimum(t, t_chirp)) - 1.0) / k
    win = np.where(t < t_chirp, np.sin(np.pi * np.minimum(t, t_chirp) / t_chirp) ** 0.25, 0.0)
    u = amplitude * win * np.sin(ph)
    e = np.zeros(3)
    e[axis] = 1.0
    tau_dir = -(G_pinv @ e)
    Y = np.empty((ns, 3 + N))
    wi = slice(3, 6)
    ei = slice(6, 6 + N)
    for j in range(ns):
        tau = u[j] * tau_dir
        xd = plant.derivative(t[j], x, tau)
        Y[j, :3] = xd[wi]
        Y[j, 3:] = x[ei]
        x, _ = plant.step(t[j], x, dt, 1, tau)
    # the linear model at the same hold: outputs omega_dot = A_w x + B_w u and eta
    Bu = lin.B[:, :n] @ tau_dir[:, None]
    C = np.vstack([lin.A[3:6], lin.C[6:6 + N]])
    D = np.vstack([Bu[3:6], np.zeros((N, 1))])
    m = LinearModel(lin.A, Bu, C, D, lin.state_names, ("u",), tuple(f"y{i}" for i in range(3 + N)))
    md = discretize_zoh(m, dt)
    f = np.fft.rfftfreq(ns, dt)
    U = np.fft.rfft(u)
    band = (f >= f_lo) & (f <= f_hi)
    band &= np.abs(U) >= 0.1 * np.max(np.abs(U[band]))
    fb = f[band]
    Hl = md.frequency_response(2.0 * np.pi * fb)[:, :, 0]
    names = ["omega_dot_x", "omega_dot_y", "omega_dot_z"] + [f"eta[{i}]" for i in range(N)]
    worst_db, worst_deg, worst = 0.0, 0.0, ""
    count = 0
    for c in range(3 + N):
        Hn = np.fft.rfft(Y[:, c])[band] / U[band]
        hl = Hl[:, c]
        keep = np.abs(hl) >= 1e-3 * np.max(np.abs(hl))
        if not np.any(keep):
            continue
        ddb = np.abs(20.0 * np.log10(np.abs(Hn[keep]) / np.abs(hl[keep])))
        ddeg = np.abs(np.degrees(np.angle(Hn[keep] / hl[keep])))
        count += int(np.sum(keep))
        if ddb.max() > worst_db or ddeg.max() > worst_deg:
            worst = f"{names[c]} at {fb[keep][np.argmax(ddb)]:.4g} Hz"
        worst_db = max(worst_db, float(ddb.max()))
        worst_deg = max(worst_deg, float(ddeg.max()))
    return ChirpCheck(worst_db, worst_deg, f_lo, f_hi, count, amplitude, worst)
