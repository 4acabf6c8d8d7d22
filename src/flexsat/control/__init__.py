"""Flight controllers (docs/model.md §0, §3 to §7). They see nominal parameters only.

Public API::

    from flexsat.control import HybridController, BaselineController, Measurement, ControlOutput
    ctl = HybridController.from_scenario(scn)      # scn.spacecraft (nominal), wheels, piezo, controller
    ctl.reset(0.0, meas)
    out = ctl.update(t, meas)                      # every dt_c; the MPC runs every t_s / dt_c calls

Modules (one concept each): :mod:`~flexsat.control.base` (the Controller protocol and
its records), :mod:`~flexsat.control.allocation` (body torque -> wheels),
:mod:`~flexsat.control.fbl` (nominal feedback linearisation), :mod:`~flexsat.control.mpc_core`
(the condensed-MPC core shared by both outer loops), :mod:`~flexsat.control.lmpc`
(condensed Lyapunov MPC), :mod:`~flexsat.control.eso` (cascade ESO),
:mod:`~flexsat.control.hybrid` (the paper's controller) and
:mod:`~flexsat.control.baseline_smc` (the ref[17]-style baseline, reconstructed); your own
controller, named by ``controller.entry`` in a scenario, is built by :mod:`~flexsat.control.plugin`
(docs/controllers.md).
"""

from flexsat.control.allocation import WheelAllocation, pyramid_axes
from flexsat.control.base import Controller, ControlOutput, Measurement, MPCRecord
from flexsat.control.baseline_smc import BaselineController
from flexsat.control.eso import CascadeESO
from flexsat.control.fbl import NominalModel
from flexsat.control.hybrid import HybridController
from flexsat.control.lmpc import LMPC
from flexsat.control.mpc_core import QPRecord

__all__ = [
    "Controller",
    "Measurement",
    "ControlOutput",
    "MPCRecord",
    "WheelAllocation",
    "pyramid_axes",
    "NominalModel",
    "LMPC",
    "QPRecord",
    "CascadeESO",
    "HybridController",
    "BaselineController",
]
