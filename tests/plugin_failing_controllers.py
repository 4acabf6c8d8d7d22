"""User controllers that fail while the loop runs, one way each (tests/test_hardening_user_code.py names them
by ``controller.entry``; importable as ``plugin_failing_controllers``: pytest puts tests/ on sys.path).

Each builds from the scenario, commands zero torque until ``t_bad`` (option, s) and then fails."""

import os
import time
from pathlib import Path

import numpy as np

from flexsat.control.base import ControlOutput


class _Zero:
    def __init__(self, scenario, t_bad=0.3):
        self.n = np.asarray(scenario.wheels.axes).shape[1]
        self.t_bad = t_bad

    def reset(self, t0, meas):
        pass

    def update(self, t, meas):
        return ControlOutput(tau_cmd=np.zeros(self.n))


class ReturnsInf(_Zero):
    """``tau_cmd[1] = +inf`` from ``t_bad`` (the torque limit would clip it and hide it)."""

    def update(self, t, meas):
        tau = np.zeros(self.n)
        if t >= self.t_bad:
            tau[1] = np.inf
        return ControlOutput(tau_cmd=tau)


class ReturnsMinusInf(_Zero):
    def update(self, t, meas):
        tau = np.zeros(self.n)
        if t >= self.t_bad:
            tau[2] = -np.inf
        return ControlOutput(tau_cmd=tau)


class ReturnsNaN(_Zero):
    def update(self, t, meas):
        tau = np.zeros(self.n)
        if t >= self.t_bad:
            tau[0] = np.nan
        return ControlOutput(tau_cmd=tau)


class RaisesInUpdate(_Zero):
    def update(self, t, meas):
        if t >= self.t_bad:
            raise ZeroDivisionError("gain schedule has no entry for this rate")
        return super().update(t, meas)


class RaisesInReset(_Zero):
    def reset(self, t0, meas):
        raise KeyError("x0")


class ExitsZero(_Zero):
    """``SystemExit(0)`` from update (a ``sys.exit()`` left in the user's code)."""

    def update(self, t, meas):
        if t >= self.t_bad:
            raise SystemExit(0)
        return super().update(t, meas)


class ExitsInReset(_Zero):
    def reset(self, t0, meas):
        raise SystemExit("bye")


class _Custom(BaseException):
    pass


class RaisesBaseException(_Zero):
    """Raises a BaseException of its own (neither an Exception nor SystemExit)."""

    def update(self, t, meas):
        if t >= self.t_bad:
            raise _Custom("escape hatch")
        return super().update(t, meas)


class ReturnsDict(_Zero):
    def update(self, t, meas):
        return {"tau_cmd": np.zeros(self.n)}


class ReturnsNone(_Zero):
    def update(self, t, meas):
        return None


class ReturnsStrings(_Zero):
    def update(self, t, meas):
        return ControlOutput(tau_cmd=np.array(["a", "b", "c"]))


class ReturnsMatrix(_Zero):
    def update(self, t, meas):
        return ControlOutput(tau_cmd=np.zeros((self.n, 2)) if t >= self.t_bad else np.zeros(self.n))


class ReturnsBadUc(_Zero):
    def update(self, t, meas):
        return ControlOutput(tau_cmd=np.zeros(self.n), u_c=np.zeros(4))


class SlowForever(_Zero):
    """At ``t_bad``, update does not return for ``hang`` seconds (a loop that swallows exceptions: ``except
    Exception`` would catch an ordinary one)."""

    def __init__(self, scenario, t_bad=0.2, hang=20.0):
        super().__init__(scenario, t_bad)
        self.hang = hang

    def update(self, t, meas):
        if t >= self.t_bad and self.hang:
            end = time.monotonic() + self.hang
            self.hang = 0.0  # (once: without a time limit the run would go on after it)
            while time.monotonic() < end:
                try:
                    time.sleep(0.001)
                except Exception:  # noqa: BLE001 - the point: user code that swallows exceptions
                    pass
        return super().update(t, meas)


class RecursesForever(_Zero):
    def update(self, t, meas):
        def f(n):
            return f(n + 1)

        return f(0)


class MarksImport:
    """Never built in the tests of untrusted mode: importing this module must not happen there."""


if os.environ.get("FLEXSAT_TEST_IMPORT_MARKER"):  # importing this module leaves a marker file
    Path(os.environ["FLEXSAT_TEST_IMPORT_MARKER"]).write_text("imported")
