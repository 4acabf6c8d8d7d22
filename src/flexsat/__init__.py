"""flexsat: attitude control of flexible spacecraft.

Hybrid feedback-linearisation + Lyapunov MPC controller with a cascade extended
state observer, piezoelectric vibration suppression and reaction wheels with
DC-motor dynamics (spec ``model.md``), a validated simulator, the paper
reproduction and Monte Carlo campaigns.
"""

from importlib.metadata import PackageNotFoundError, version

from flexsat.jit import install_when_numba_loads

# the kernel cache keyed on each kernel file's import closure, in place before any kernel is decorated
install_when_numba_loads()

try:
    __version__ = version("flexsat")
except PackageNotFoundError:  # running from a source tree
    __version__ = "0.1.0"

__all__ = ["__version__"]
