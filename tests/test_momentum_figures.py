"""The momentum-management figures draw every panel with units, from a real short run."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from flexsat import config as cfg
from flexsat.report import momentum_figures as MF
from flexsat.sim import simulate


@pytest.fixture(scope="module")
def res():
    s = cfg.load_builtin("S2_dump")
    s = replace(s, wheels=replace(s.wheels, Omega_max=1.0), sim=replace(s.sim, t_final=20.0, dt_log=0.5))
    return simulate(s)


@pytest.mark.parametrize("fn,rows", [(MF.plot_wheel_momentum, 2), (MF.plot_wheel_speed_limits, 2),
                                     (MF.plot_dumping, 3), (MF.plot_environment_torques, 3)])
def test_momentum_figures_label_every_axis_and_draw_data(fn, rows, res):
    from matplotlib.figure import Figure

    fig, axes = fn(res, label="S2_dump")
    assert isinstance(fig, Figure) and axes.shape == (rows, 1)
    for a in axes[:, 0]:
        assert "(" in a.get_ylabel() and a.lines
        assert all(np.all(np.isfinite(ln.get_ydata())) for ln in a.lines)
    assert axes[-1, 0].get_xlabel() == "time (s)"
    with pytest.raises(TypeError):
        fn(res, marker="o")
