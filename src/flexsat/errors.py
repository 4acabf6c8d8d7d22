"""Exception types that the CLI turns into one-line messages (exit code 2)."""

from __future__ import annotations

from flexsat.params import ParameterError

__all__ = ["FlexsatError", "ConfigError", "ParameterError", "InputFileError", "SolverError", "ControllerError"]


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
