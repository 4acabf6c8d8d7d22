"""User controllers named in a scenario: ``controller.kind = "python"`` (docs/controllers.md).

A scenario names its controller by ``controller.entry``:

* ``"package.module:Name"``: ``importlib.import_module("package.module")``, then the attribute
  ``Name`` (dotted attributes allowed: ``"package.module:Class.build"``);
* ``"name"`` (no colon): the entry point ``name`` of the group ``flexsat.controllers``
  (:data:`flexsat.params.CONTROLLER_ENTRY_POINT_GROUP`, ``importlib.metadata``), which an installed
  package declares in its ``pyproject.toml``::

      [project.entry-points."flexsat.controllers"]
      my_pd = "my_package.control:QuaternionPD"

The object is built with the keyword arguments of ``[controller.options]``:
``Name.from_scenario(scenario, **options)`` if ``Name`` has a callable ``from_scenario``, else
``Name(scenario, **options)`` (a class or a factory function). What it builds must have callable
``reset(t0, meas)`` and ``update(t, meas)`` (:class:`flexsat.control.base.Controller`).

The entry is imported by name wherever the run happens: a campaign's workers (local pool or Dask)
each import it, so the module must be importable there (installed, or on ``PYTHONPATH``).
A failure at any step is one :class:`flexsat.params.ParameterError` naming ``controller.entry``
(or ``controller.options``) and the cause; the CLI prints it on one line and exits with status 2.
Once built, every call of the controller's ``reset`` and ``update`` is guarded by :func:`flexsat.sim.simulate`:
an exception (``SystemExit`` too), a malformed or non-finite output, or a call past its time limit
(``$FLEXSAT_CONTROLLER_TIMEOUT_S``) stops the run with a failed result naming the entry, the method and
the time (exit status 1).

Trust: resolving an entry imports and runs the user's code (``flexsat config check`` does it too). With
``$FLEXSAT_UNTRUSTED`` (``flexsat --untrusted``) nothing is imported: :func:`resolve_entry` refuses, as
validation does first (docs/security.md).
"""

from __future__ import annotations

import importlib
import inspect
import logging
from importlib import metadata

from flexsat.params import CONTROLLER_ENTRY_POINT_GROUP, CONTROLLER_ENTRY_RE, ParameterError, Scenario

__all__ = ["resolve_entry", "build_python_controller", "check_python_controller", "check_protocol"]

log = logging.getLogger(__name__)

_FIELD = "controller.entry"


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    text = f"{type(exc).__name__}: {text}" if text else type(exc).__name__
    return text if len(text) <= 300 else text[:297] + "..."


def _entry_point(name: str):
    eps = metadata.entry_points(group=CONTROLLER_ENTRY_POINT_GROUP)
    for ep in eps:
        if ep.name == name:
            return ep
    have = sorted(ep.name for ep in eps)
    listed = f"installed: {', '.join(have)}" if have else "none is installed"
    raise ParameterError(_FIELD, f"{name!r} has no colon, so it names an entry point of the group "
                                 f"{CONTROLLER_ENTRY_POINT_GROUP}, and there is none of that name ({listed}); "
                                 f'use "package.module:Name" to import it directly')


def resolve_entry(entry: str):
    """The object that ``entry`` names (``"package.module:Name"`` or an entry-point name).

    Raises
    ------
    ParameterError : on ``controller.entry``, one line: a malformed entry, a module that cannot be
        imported (with the import's own error), a missing attribute, an unknown entry point.
    """
    from flexsat.errors import untrusted_mode, untrusted_refusal

    if untrusted_mode():  # (validation refuses it first; this holds for every caller)
        raise ParameterError("controller.kind", untrusted_refusal(f'"python" (controller.entry = {entry!r})'))
    if not isinstance(entry, str) or not CONTROLLER_ENTRY_RE.match(entry):
        raise ParameterError(_FIELD, f'{entry!r} is neither "package.module:Name" nor an entry-point name')
    if ":" not in entry:
        ep = _entry_point(entry)
        try:
            return ep.load()
        except Exception as exc:  # the user's module: any import-time error is theirs
            raise ParameterError(_FIELD, f"entry point {entry!r} ({ep.value}) cannot be loaded: "
                                         f"{_one_line(exc)}") from None
    mod_name, attr = entry.split(":", 1)
    try:
        obj = importlib.import_module(mod_name)
    except ModuleNotFoundError as exc:
        missing = exc.name or mod_name
        where = "" if missing == mod_name else f" (it imports {missing!r}, which is missing)"
        raise ParameterError(_FIELD, f"{entry!r}: cannot import module {mod_name!r}{where}; install it or put "
                                     "its folder on PYTHONPATH (on every worker of a campaign too)") from None
    except Exception as exc:  # a module that raises while importing
        raise ParameterError(_FIELD, f"{entry!r}: importing {mod_name!r} failed: {_one_line(exc)}") from None
    for i, part in enumerate(attr.split(".")):
        if not hasattr(obj, part):
            owner = mod_name if i == 0 else f"{mod_name}:{'.'.join(attr.split('.')[:i])}"
            names = [n for n in dir(obj) if not n.startswith("_")]
            import difflib

            near = difflib.get_close_matches(part, names, n=1, cutoff=0.6)
            hint = f" (did you mean {near[0]!r}?)" if near else ""
            raise ParameterError(_FIELD, f"{entry!r}: {owner!r} has no attribute {part!r}{hint}")
        obj = getattr(obj, part)
    return obj


def check_protocol(obj, what: str) -> None:
    """Raise :class:`ParameterError` on ``controller.entry`` unless ``obj`` has callable ``reset`` and ``update``."""
    missing = [m for m in ("reset", "update") if not callable(getattr(obj, m, None))]
    if missing:
        raise ParameterError(_FIELD, f"{what} built a {type(obj).__name__}, which has no callable "
                                     f"{' or '.join(missing)}; a controller needs reset(t0, meas) and "
                                     "update(t, meas) -> ControlOutput (docs/controllers.md)")


def _builder(scenario: Scenario):
    """``(how, build, options)``: the callable that builds the controller of ``scenario`` and its keyword
    arguments, checked against its signature (no construction)."""
    cfg = scenario.controller
    entry = cfg.entry
    target = resolve_entry(entry)
    options = dict(cfg.options)
    factory = getattr(target, "from_scenario", None)
    if callable(factory):
        how, build = f"{entry}.from_scenario", factory
    elif callable(target):
        how, build = entry, target
    else:
        raise ParameterError(_FIELD, f"{entry!r} is a {type(target).__name__}, not a class or function that "
                                     "builds a controller")
    try:
        sig = inspect.signature(build)
    except (TypeError, ValueError):  # a builtin without a signature: the call itself will say
        sig = None
    if sig is not None:
        try:
            sig.bind(scenario, **options)
        except TypeError as exc:
            raise ParameterError("controller.options", f"{how}(scenario, **options) does not accept the options "
                                                       f"{sorted(options)}: {exc}") from None
    return how, build, options


def check_python_controller(scenario: Scenario) -> None:
    """Check that the controller of a ``kind = "python"`` scenario can be built: build it once and
    drop it (:func:`build_python_controller`; its errors). Campaigns call it when they load, so that
    a bad entry or option stops them before any run, and ``flexsat config check`` does."""
    build_python_controller(scenario)


def build_python_controller(scenario: Scenario):
    """The controller of a ``controller.kind = "python"`` scenario (module docstring).

    ``scenario`` is passed whole, like to the built-in controllers' ``from_scenario``; the controller
    must read only its nominal sections (``spacecraft``, ``wheels``, ``piezo``, ``controller``),
    never ``faults``, ``disturbance``, ``uncertainty`` or ``initial`` (docs/controllers.md).

    Raises
    ------
    ParameterError : on ``controller.entry`` or ``controller.options``, one line (module docstring).
    """
    how, build, options = _builder(scenario)
    try:
        ctl = build(scenario, **options)
    except ParameterError:
        raise
    except Exception as exc:  # the user's constructor
        # an argument the constructor behind a from_scenario(scenario, **options) does not take is the options' fault
        field = "controller.options" if isinstance(exc, TypeError) and "argument" in str(exc) and options else _FIELD
        raise ParameterError(field, f"{how}(scenario, **options) failed: {_one_line(exc)}") from None
    check_protocol(ctl, how)
    log.debug("built controller %s with %s", type(ctl).__name__, how)
    return ctl
