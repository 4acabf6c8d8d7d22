"""Exception types that the CLI turns into one-line messages (exit code 2), and the trust switch (docs/security.md)."""

from __future__ import annotations

from flexsat.params import ParameterError

__all__ = ["FlexsatError", "ConfigError", "ParameterError", "InputFileError", "SolverError", "ControllerError",
           "Interrupted", "UNTRUSTED_ENV", "untrusted_mode", "untrusted_refusal"]


class FlexsatError(Exception):
    """Base class of expected, user-facing failures."""


class ConfigError(FlexsatError):
    """A scenario or campaign file is malformed (syntax, unknown key, wrong type).

    The message names the file and the dotted key path.
    """


class InputFileError(FlexsatError):
    """An input table (CSV) is malformed."""


class SolverError(FlexsatError):
    """A numerical solver failed in a way the caller asked to be told about."""


class ControllerError(FlexsatError, ValueError):
    """A user controller broke the controller contract (docs/controllers.md): ``update`` returned something
    other than a :class:`flexsat.control.base.ControlOutput`, or an output of the wrong shape or type.

    The message names the field and what was expected (a ``ValueError`` too, for callers that catch that).
    """


class Interrupted(KeyboardInterrupt):
    """A run stopped by Ctrl-C (SIGINT) at a period boundary: ``result`` is its partial
    :class:`flexsat.sim.SimResult` (``status = "interrupted"``, the log up to the last period done).

    A :class:`KeyboardInterrupt`, so that whatever stops on Ctrl-C (a campaign, a script's loop) still
    stops; the ``flexsat simulate`` command saves ``result`` (marked partial) and exits with 130.
    """

    def __init__(self, result, message: str = ""):
        super().__init__(message)
        self.result = result


#: Environment variable that makes flexsat treat scenario and campaign files as untrusted (docs/security.md):
#: set to ``1`` (the ``flexsat --untrusted`` option sets it for the process and its workers).
UNTRUSTED_ENV = "FLEXSAT_UNTRUSTED"


def untrusted_mode() -> bool:
    """Whether files are untrusted (``$FLEXSAT_UNTRUSTED`` set to anything but ``""`` or ``0``): then nothing
    named in a file is imported or run (``controller.kind = "python"``, ``campaign --run-fn``; docs/security.md)."""
    import os

    return os.environ.get(UNTRUSTED_ENV, "").strip() not in ("", "0")


def untrusted_refusal(what: str) -> str:
    """The reason of the error that refuses user code in untrusted mode (one line; ``what`` names the code)."""
    return (f"{what} would import and run Python code named in the file, and files are untrusted "
            f"(${UNTRUSTED_ENV} / flexsat --untrusted; docs/security.md)")
