"""The decay time constant of a flexible mode after a manoeuvre (docs/analysis.md §4.1).

:func:`modal_decay` fits ``log A(t) = a - t / tau`` by least squares to the peak amplitudes ``A`` of the modal
coordinate ``eta_k`` in consecutive windows of two modal periods, from the time the slew has settled (the
run's ``settle_time``, 0.1 deg) to the end, over the windows whose amplitude is above ``floor`` times the first
window's (below that the fit would measure the controller's residual forcing, not the decay). The structural
time constant of the mode is ``1 / (zeta_k omega_k)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["ModalDecay", "modal_decay"]


@dataclass(frozen=True)
class ModalDecay:
    """``tau`` the fitted decay time constant (s; ``inf`` when the amplitude does not fall), ``tau_structural``
    ``1 / (zeta omega)`` (s), ``t_from`` where the fit starts (s), ``windows`` the windows fitted, ``amplitudes``
    their peak amplitudes (kg^1/2 m)."""

    mode: int
    tau: float
    tau_structural: float
    t_from: float
    windows: int
    amplitudes: tuple


def modal_decay(result, scenario, *, mode: int = 0, t_from: float | None = None, floor: float = 1e-3) -> ModalDecay:
    """:class:`ModalDecay` of mode ``mode`` in a :class:`flexsat.sim.SimResult` (module docstring)."""
    from flexsat.metrics import compute_metrics

    md = scenario.spacecraft.modes
    w = float(np.asarray(md.omega_f, dtype=float)[mode])
    z = float(np.asarray(md.zeta, dtype=float)[mode])
    if t_from is None:
        t_from = float(compute_metrics(result, scenario).settle_time)
    t = np.asarray(result.t)
    eta = np.asarray(result.eta)[:, mode]
    win = 2.0 * 2.0 * np.pi / w
    starts = np.arange(t_from, t[-1] - win, win) if np.isfinite(t_from) else np.zeros(0)
    amps = np.array([np.max(np.abs(eta[(t >= a) & (t < a + win)])) for a in starts])
    keep = amps > floor * amps[0] if amps.size else np.zeros(0, bool)
    # stop at the first window below the floor (what follows is the residual)
    if amps.size and not np.all(keep):
        keep[int(np.argmin(keep)):] = False
    tau = np.nan
    if np.sum(keep) >= 3:
        slope = np.polyfit(starts[keep] + win / 2, np.log(amps[keep]), 1)[0]
        tau = -1.0 / slope if slope < 0 else np.inf
    return ModalDecay(mode, float(tau), 1.0 / (z * w), float(t_from), int(np.sum(keep)), tuple(amps[keep]))
