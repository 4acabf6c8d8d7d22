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

from importlib import import_module

#: Where each public name lives. The package imports them when first named (PEP 562), so that a run imports, and
#: compiles, only the controllers it uses: a PD run or the open loop never imports the QP (:mod:`flexsat.kernels`).
_EXPORTS = {
    "WheelAllocation": "allocation",
    "pyramid_axes": "allocation",
    "Controller": "base",
    "ControlOutput": "base",
    "Measurement": "base",
    "MPCRecord": "base",
    "BaselineController": "baseline_smc",
    "CascadeESO": "eso",
    "NominalModel": "fbl",
    "HybridController": "hybrid",
    "LMPC": "lmpc",
    "QPRecord": "mpc_core",
}


def __getattr__(name):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'flexsat.control' has no attribute {name!r}")
    value = getattr(import_module(f"flexsat.control.{module}"), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted([*globals(), *_EXPORTS])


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
