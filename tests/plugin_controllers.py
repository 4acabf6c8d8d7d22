"""Controllers that break the contract in one way each, named by ``controller.entry`` in
tests/test_plugin_controller.py (importable as ``plugin_controllers``: pytest puts tests/ on sys.path)."""

import numpy as np

from flexsat.control.base import ControlOutput


class Exploding:
    """The constructor raises."""

    def __init__(self, scenario, **options):
        raise RuntimeError("no gains for this spacecraft")


class NoUpdate:
    """Has reset but no update."""

    def __init__(self, scenario):
        pass

    def reset(self, t0, meas):
        pass


class ReturnsTuple:
    """update returns a bare tuple instead of a ControlOutput."""

    def __init__(self, scenario):
        pass

    def reset(self, t0, meas):
        pass

    def update(self, t, meas):
        return (np.zeros(3),)


class WrongShape:
    """update returns two wheel torques for three wheels (after ``t_bad``)."""

    def __init__(self, scenario, t_bad=0.0):
        self.t_bad = t_bad

    def reset(self, t0, meas):
        pass

    def update(self, t, meas):
        return ControlOutput(tau_cmd=np.zeros(2 if t >= self.t_bad else 3))


def make_zero(scenario, scale=1.0):
    """A factory function (not a class): a controller that commands zero torque."""
    n = np.asarray(scenario.wheels.axes).shape[1]

    class Zero:
        def reset(self, t0, meas):
            pass

        def update(self, t, meas):
            return ControlOutput(tau_cmd=np.zeros(n) * scale)

    return Zero()
