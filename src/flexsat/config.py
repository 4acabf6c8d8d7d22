"""TOML scenario files <-> :class:`flexsat.params.Scenario`, with strict validation.

A scenario file mirrors the dataclasses of :mod:`flexsat.params` one to one:
top-level ``name`` / ``description``, an optional ``base``, and one table per
section::

    name = "my_case"
    description = "S2 with a wheel bias"
    base = "S2"                      # built-in name, or a path to another .toml (relative to this file)

    [faults]
    bias = [0.05, -0.05, 0.05]       # N m, body-torque sign [C]

    [initial]
    attitude_kind = "euler321_deg"   # "mrp" (3) | "quaternion" (4, scalar first) | "euler321_deg" (3)
    attitude = [30.0, -20.0, 25.0]

    [spacecraft.modes]
    omega_f = [0.7681, 1.1038, 1.8733]

Every parameter's shape, unit, range, description and provenance is declared
once, in :mod:`flexsat.params` (:func:`flexsat.params.param`); the schema, the
per-field checks of :func:`validate_scenario`, the comments of
``dumps_scenario(scn, comments=True)`` (``flexsat config dump``) and
docs/parameters.md (:func:`parameters_markdown`) derive from it.

Rules
-----
* Every field is optional; a missing field takes its value from ``base`` (a
  built-in scenario or another file), else from the dataclass default
  (:class:`flexsat.params.Scenario`). ``name`` and ``description`` are inherited
  the same way.
* Arrays are written as nested lists in numpy's row-major order: a matrix is a
  list of rows. ``wheels.axes`` is the ``(3, n_wheels)`` matrix whose *columns* are the
  spin axes, so its three rows are the body x, y and z components.
* Integers are accepted where a float is expected; floats are never accepted
  where an integer is (``controller.N_p``), and numbers never where a boolean is.
  ``inf`` is accepted only where the range says so (``wheels.tau_max``).
* **Resizing.** When a file changes the number of modes ``n_modes`` (length of
  ``spacecraft.modes.omega_f``) or of wheels ``n_wheels`` (columns of ``wheels.axes``),
  inherited arrays whose size no longer fits are resized automatically *only*
  if they are neutral fills (the fields with a ``fill`` in their declaration,
  :data:`AUTO_SIZED`: initial states and biases all zero, effectiveness and
  truth-mode factors all one). Physical data (``zeta``, ``delta``, ``delta_p``,
  ``I_w``) and non-neutral inherited values (the faults of ``S2``) are never
  guessed: they are rejected with a message naming the field, and the file must
  give them. :func:`validate_scenario` itself never resizes.
* **Every error at once.** Unknown keys and wrong TOML types raise
  :class:`ConfigErrors` (a :class:`flexsat.errors.ConfigError`), one line
  ``FILE: dotted.key: reason`` per problem (with the closest valid key as a
  suggestion). A file whose structure is sound but whose values are not raises
  :class:`flexsat.params.ScenarioErrors` (a :class:`flexsat.params.ParameterError`),
  one ``dotted.field: reason (in FILE)`` line per problem. Values are checked
  only once the structure is sound (a misspelt ``[wheel]`` would otherwise raise
  false alarms about the values it meant to set); a TOML syntax error stops at
  the first.

:func:`dumps_scenario` writes every field, losslessly (floats use ``repr``, so
``loads_scenario(dumps_scenario(s))`` reproduces every array bit for bit; see
:func:`scenario_diff`).
"""

from __future__ import annotations

import contextvars
import dataclasses
import difflib
import functools
import json
import math
import numbers
import os
import re
import textwrap
import tomllib
import typing
from importlib import resources
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np

from flexsat.errors import ConfigError
from flexsat.params import (
    AXIS_NORM_TOL,
    CONTROLLER_ENTRY_POINT_GROUP,
    CONTROLLER_ENTRY_RE,
    DIMENSIONS,
    MAX_STEP_COUNT,
    MEMORY_BUDGET_ENV,
    MEMORY_FRACTION,
    MULTIPLE_RTOL,
    QUATERNION_NORM_TOL,
    SPAN_SV_MIN,
    SYMMETRY_RTOL,
    ParameterError,
    ParamSpec,
    Scenario,
    ScenarioErrors,
    axes_norm_error,
    integer_multiple,
    gib,
    is_symmetric,
    memory_budget,
    physical_memory,
    spans_3d,
    wheel_layout_axes,
)

__all__ = [
    "load_scenario",
    "loads_scenario",
    "scenario_from_dict",
    "scenario_to_dict",
    "dumps_scenario",
    "scenario_notes",
    "validate_scenario",
    "scenario_errors",
    "scenario_diff",
    "list_builtin",
    "load_builtin",
    "builtin_names",
    "resolve_scenario",
    "MissingScenarioFile",
    "load",
    "parse_field_path",
    "field_unit",
    "scenario_with",
    "parameters_markdown",
    "ConfigErrors",
    "ARRAY_SHAPES",
    "AUTO_SIZED",
    "memory_budget",
    "memory_estimate",
    "physical_memory",
    "MEMORY_BUDGET_ENV",
]


class ConfigErrors(ConfigError):
    """Every structural problem of one scenario file (unknown keys, wrong TOML types).

    ``errors`` holds one line ``FILE: dotted.key: reason`` per problem; ``str(err)`` joins them
    with newlines (one line, like any :class:`ConfigError`, when there is one problem).
    """

    def __init__(self, lines):
        self.errors = list(lines)
        super().__init__("\n".join(self.errors))

    def __reduce__(self):
        return (type(self), (self.errors,), self.__dict__)


# ----------------------------------------------------------------------------- schema


@dataclasses.dataclass(frozen=True)
class _Leaf:
    """One scalar or array field of the scenario tree, with its declaration."""

    path: str
    kind: str  # "float" | "int" | "bool" | "str" | "array" | "table"
    spec: ParamSpec
    default: Any
    choices: tuple[str, ...] | None = None

    @property
    def ndim(self) -> int:
        return len(self.spec.shape)


def _build_schema(cls, prefix: str = "", sections: dict | None = None) -> dict[str, Any]:
    """Schema tree of a dataclass: ``{name: _Leaf | subtree}``, from the field declarations and hints."""
    hints = typing.get_type_hints(cls)
    proto = cls()
    out: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        path = f"{prefix}{f.name}"
        val = getattr(proto, f.name)
        if dataclasses.is_dataclass(val):
            if sections is not None:
                sections[path] = type(val)
            out[f.name] = _build_schema(type(val), path + ".", sections)
            continue
        spec = f.metadata.get("flexsat")
        if spec is None:  # pragma: no cover - a new field in params.py without param(...)
            raise TypeError(f"config: field {path} is not declared with flexsat.params.param(...)")
        hint = hints[f.name]
        choices = tuple(typing.get_args(hint)) if typing.get_origin(hint) is typing.Literal else None
        if spec.shape:
            kind = "array"
        elif isinstance(val, bool):
            kind = "bool"
        elif isinstance(val, int):
            kind = "int"
        elif isinstance(val, float):
            kind = "float"
        elif isinstance(val, str):
            kind = "str"
        elif isinstance(val, Mapping):
            kind = "table"  # free keys and TOML values (controller.options)
        else:  # pragma: no cover - a new field type in params.py
            raise TypeError(f"config: no TOML mapping for field {path} of type {type(val).__name__}")
        out[f.name] = _Leaf(path, kind, spec, val, choices)
    return out


#: Section path -> dataclass, in declaration order (``"spacecraft"``, ``"spacecraft.modes"``, ...).
_SECTION_CLASSES: dict[str, type] = {}
_SCHEMA: dict[str, Any] = _build_schema(Scenario, "", _SECTION_CLASSES)
_TOP_EXTRA = ("base", "requirements")  # requirements: flexsat.verification (docs/verification.md)


def _leaves(tree=None):
    tree = _SCHEMA if tree is None else tree
    for v in tree.values():
        if isinstance(v, _Leaf):
            yield v
        else:
            yield from _leaves(v)


_LEAVES: dict[str, _Leaf] = {leaf.path: leaf for leaf in _leaves()}
_ORDER: dict[str, int] = {p: i for i, p in enumerate(_LEAVES)}

#: Expected array shapes (from the declarations): integers and the symbols of
#: :data:`flexsat.params.DIMENSIONS` (``"n_modes"``: length of ``spacecraft.modes.omega_f``,
#: ``"n_wheels"``: columns of ``wheels.axes``, ``"n_attitude"``: 3 or 4 by ``initial.attitude_kind``).
ARRAY_SHAPES: dict[str, tuple] = {p: leaf.spec.shape for p, leaf in _LEAVES.items() if leaf.kind == "array"}

#: Arrays the loaders resize when ``n_modes`` or ``n_wheels`` changes, with their neutral fill value.
AUTO_SIZED: dict[str, float] = {p: leaf.spec.fill for p, leaf in _LEAVES.items() if leaf.spec.fill is not None}

_ATTITUDE_LEN = {"mrp": 3, "quaternion": 4, "euler321_deg": 3}

# ----------------------------------------------------------------------------- helpers

def _suggest(word: str, candidates) -> str:
    candidates = list(candidates)
    m = difflib.get_close_matches(word, candidates, n=1, cutoff=0.6)
    if not m and word:
        m = [c for c in candidates if c.lower().startswith(word.lower())][:1]
    return f" (did you mean '{m[0]}'?)" if m else ""


def _type_name(v) -> str:
    if isinstance(v, bool):
        return "boolean"
    if isinstance(v, numbers.Integral):
        return "integer"
    if isinstance(v, numbers.Real):
        return "float"
    if isinstance(v, str):
        return "string"
    if isinstance(v, Mapping):
        return "table"
    if isinstance(v, (list, tuple, np.ndarray)):
        return "array"
    return type(v).__name__


def _is_real(v) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, (bool, np.bool_))


def _is_int(v) -> bool:
    return isinstance(v, numbers.Integral) and not isinstance(v, (bool, np.bool_))


def _cfg_err(source: str, key: str, reason: str) -> ConfigError:
    return ConfigError(f"{source}: {key}: {reason}")


#: Deepest nesting of an array value the loaders follow (the deepest field is a matrix, 2 levels).
MAX_ARRAY_DEPTH = 16


def _short(v, n: int = 60) -> str:
    """``repr(v)`` cut to ``n`` characters (a message stays one short line whatever the value)."""
    try:
        r = repr(v)
    except ValueError:  # an integer of more than sys.get_int_max_str_digits() digits
        return f"<an integer of {int(v).bit_length()} bits>"
    r = " ".join(r.split())
    return r if len(r) <= n else r[: n - 3] + "..."


def _to_float(v, leaf: _Leaf, source: str) -> float:
    """``float(v)``; an integer too large for a float is a :class:`ConfigError`, not an ``OverflowError``."""
    try:
        return float(v)
    except OverflowError:
        raise _cfg_err(source, leaf.path, f"number out of the float range (an integer of {int(v).bit_length()} "
                       "bits)") from None


def _convert_array(value, leaf: _Leaf, source: str) -> list:
    """Check a (nested) list of numbers is rectangular; return it as nested Python lists of floats."""
    if isinstance(value, np.ndarray):
        if value.dtype.kind not in "iuf":
            raise _cfg_err(source, leaf.path, f"expected an array of numbers, got a {value.dtype} array")
        return value.astype(float).tolist()
    if not isinstance(value, (list, tuple)):
        want = "an array of numbers" if leaf.ndim == 1 else "an array of arrays (a list of rows)"
        raise _cfg_err(source, leaf.path, f"expected {want}, got {_type_name(value)}")

    def walk(v, depth=1):
        if isinstance(v, (list, tuple)):
            if depth > MAX_ARRAY_DEPTH:
                raise _cfg_err(source, leaf.path, f"array nested more than {MAX_ARRAY_DEPTH} levels deep "
                               f"(expected {leaf.ndim})")
            items = [walk(x, depth + 1) for x in v]
            shapes = {s for _, s in items}
            if len(shapes) > 1:
                raise _cfg_err(source, leaf.path, "ragged array: rows have different lengths or depths")
            inner = shapes.pop() if shapes else ()
            return [x for x, _ in items], (len(v),) + inner
        if _is_real(v):
            return _to_float(v, leaf, source), ()
        raise _cfg_err(source, leaf.path, f"expected an array of numbers, found a {_type_name(v)} element")

    out, _ = walk(value)
    return out


def _convert_table(value, leaf: _Leaf, source: str, where: str = "", depth: int = 0) -> dict:
    """A table leaf (``controller.options``): a mapping of string keys to TOML values (strings, booleans,
    integers, floats, arrays and tables of them) -> plain nested Python values."""
    path = leaf.path + where
    if not isinstance(value, Mapping):
        raise _cfg_err(source, path, f"expected a table, got {_type_name(value)} {_short(value)}")
    if depth > MAX_ARRAY_DEPTH:
        raise _cfg_err(source, path, f"tables nested more than {MAX_ARRAY_DEPTH} levels deep")

    def item(v, at: str, d: int):
        if d > MAX_ARRAY_DEPTH:
            raise _cfg_err(source, leaf.path + at, f"nested more than {MAX_ARRAY_DEPTH} levels deep")
        if isinstance(v, (bool, np.bool_)):
            return bool(v)
        if _is_int(v):
            return int(v)
        if _is_real(v):
            return _to_float(v, leaf, source)
        if isinstance(v, str):
            return v
        if isinstance(v, Mapping):
            return _convert_table(v, leaf, source, at, d + 1)
        if isinstance(v, (list, tuple, np.ndarray)):
            return [item(x, f"{at}[{i}]", d + 1) for i, x in enumerate(list(v))]
        raise _cfg_err(source, leaf.path + at, f"expected a string, number, boolean, array or table, got "
                       f"{_type_name(v)} {_short(v)}")

    out = {}
    for k, v in value.items():
        if not isinstance(k, str):
            raise _cfg_err(source, path, f"keys must be strings, got {_type_name(k)} {_short(k)}")
        out[k] = item(v, f"{where}.{k}", depth)
    return out


def _convert_leaf(value, leaf: _Leaf, source: str):
    """TOML value -> plain Python value of the leaf's kind (type errors are ConfigError)."""
    if leaf.kind == "table":
        return _convert_table(value, leaf, source)
    if isinstance(value, Mapping):
        want = {"float": "a number", "int": "an integer", "bool": "true or false", "str": "a string", "array": "an array"}
        raise _cfg_err(source, leaf.path, f"expected {want[leaf.kind]}, got a table")
    if leaf.kind == "float":
        if not _is_real(value):
            raise _cfg_err(source, leaf.path, f"expected a number, got {_type_name(value)} {_short(value)}")
        return _to_float(value, leaf, source)
    if leaf.kind == "int":
        if not _is_int(value):
            raise _cfg_err(source, leaf.path, f"expected an integer, got {_type_name(value)} {_short(value)}")
        return int(value)
    if leaf.kind == "bool":
        if not isinstance(value, (bool, np.bool_)):
            raise _cfg_err(source, leaf.path, f"expected true or false, got {_type_name(value)} {_short(value)}")
        return bool(value)
    if leaf.kind == "str":
        if not isinstance(value, str):
            raise _cfg_err(source, leaf.path, f"expected a string, got {_type_name(value)} {_short(value)}")
        return value
    return _convert_array(value, leaf, source)


def _other_sections_with(key: str) -> list[str]:
    return sorted(p.rsplit(".", 1)[0] for p in _LEAVES if p.rsplit(".", 1)[-1] == key and "." in p)



_ORBIT_MOVED = ("the run has one orbit, [environment.orbit] (a = 6378137 m + altitude, i_deg, raan_deg, "
                "argp_deg + f0_deg = the argument of latitude), which the nadir and hill frames read")
#: Keys that were removed, with where their fact lives now (one owner for every fact).
MOVED_KEYS = {
    "reference.altitude": _ORBIT_MOVED, "reference.inclination": _ORBIT_MOVED, "reference.raan": _ORBIT_MOVED,
    "reference.arg_latitude": _ORBIT_MOVED,
    "reference.h_w_max": "the wheels' momentum capacity is min I_w * Omega_max of [wheels] (set wheels.Omega_max)",
}


def _merge(target: dict, data: Mapping, schema: dict, prefix: str, source: str, explicit: set,
           problems: list[str], bad: set) -> None:
    """Overlay ``data`` (one table of the file) onto ``target`` (plain dict of the same section).

    Structural problems are appended to ``problems`` (one message each) and the merge goes on,
    so that every one is reported; a leaf with a wrong type keeps its inherited value.
    """
    for key, value in data.items():
        path = f"{prefix}{key}"
        if key not in schema and path in MOVED_KEYS:
            problems.append(str(_cfg_err(source, path, f"no longer a key: {MOVED_KEYS[path]}")))
            continue
        if key not in schema:
            hint = _suggest(key, schema.keys())
            if not hint:
                elsewhere = _other_sections_with(key)
                if elsewhere:
                    hint = f" (it belongs in [{elsewhere[0]}])"
            problems.append(str(_cfg_err(source, path, f"unknown key{hint}")))
            continue
        sub = schema[key]
        if isinstance(sub, dict):
            if not isinstance(value, Mapping):
                problems.append(str(_cfg_err(source, path, f"expected a table [{path}], got {_type_name(value)}")))
                continue
            _merge(target[key], value, sub, path + ".", source, explicit, problems, bad)
        else:
            try:
                target[key] = _convert_leaf(value, sub, source)
            except ConfigError as exc:
                problems.append(str(exc))
                bad.add(path)
                continue
            explicit.add(path)
def _get(d: dict, path: str):
    for k in path.split("."):
        d = d[k]
    return d


def _set(d: dict, path: str, value) -> None:
    ks = path.split(".")
    for k in ks[:-1]:
        d = d[k]
    d[ks[-1]] = value




def _plain_sizes(merged: dict) -> dict[str, int | None]:
    """``n_modes`` / ``n_wheels`` of a plain scenario dict (``None`` where the defining array is malformed)."""
    out: dict[str, int | None] = {}
    for sym, (path, axis, _) in DIMENSIONS.items():
        if path is None:
            continue
        a = np.asarray(_get(merged, path), dtype=float)
        shape = _LEAVES[path].spec.shape
        fits = a.ndim == len(shape) and all(isinstance(s, str) or a.shape[i] == s for i, s in enumerate(shape))
        out[sym] = int(a.shape[axis]) if fits else None
    return out


def _autosize(merged: dict, explicit: set) -> None:
    """Resize neutral inherited arrays to the file's ``n_modes`` and ``n_wheels`` (module docstring, 'Resizing')."""
    sizes = _plain_sizes(merged)
    for path, fill in AUTO_SIZED.items():
        if path in explicit:
            continue
        shape = ARRAY_SHAPES[path]
        want = sizes.get(shape[0])
        cur = np.asarray(_get(merged, path), dtype=float)
        if want is None or cur.shape == (want,) + shape[1:]:
            continue
        if cur.ndim == len(shape) and np.all(cur == fill):  # one entry (or one row) per mode / wheel
            _set(merged, path, np.full((want,) + shape[1:], fill).tolist())


def _reference_neutral(merged: dict, explicit: set) -> None:
    """An inherited all-zero ``reference.target`` / ``targets`` (no rotation) follows a change of
    ``reference.attitude_kind``: three zeros become the identity quaternion ``[1, 0, 0, 0]`` and back."""
    ref = merged["reference"]
    want = _ATTITUDE_LEN.get(ref["attitude_kind"]) if isinstance(ref["attitude_kind"], str) else None
    if want is None:
        return
    neutral = [1.0, 0.0, 0.0, 0.0] if want == 4 else [0.0, 0.0, 0.0]
    for key, rows in (("target", False), ("targets", True)):
        if f"reference.{key}" in explicit:
            continue
        a = np.asarray(ref[key], dtype=float)
        if a.shape[-1:] == (want,) or a.ndim != (2 if rows else 1):
            continue
        is_neutral = np.all(a == 0.0) if a.shape[-1] == 3 else np.all(a == np.array([1.0, 0.0, 0.0, 0.0]))
        if is_neutral:
            ref[key] = [list(neutral) for _ in range(a.shape[0])] if rows else list(neutral)


def _from_plain(d: Mapping, schema: dict = _SCHEMA, cls=Scenario, prefix: str = ""):
    """Plain nested dict (as from :func:`scenario_to_dict`) -> dataclass tree with float arrays."""
    kwargs = {}
    for f in dataclasses.fields(cls):
        sub = schema[f.name]
        v = d[f.name]
        if isinstance(sub, dict):
            path = prefix + f.name
            kwargs[f.name] = _from_plain(v, sub, _SECTION_CLASSES[path], path + ".")
        elif sub.kind == "array":
            a = np.array(v, dtype=float)
            shape = sub.spec.shape
            if a.size == 0 and len(shape) == 2 and isinstance(shape[1], int):
                a = a.reshape(0, shape[1])  # "[]" for an (n_modes, 3) array with n_modes = 0
            kwargs[f.name] = a
        else:
            kwargs[f.name] = v
    return cls(**kwargs)


# ----------------------------------------------------------------------------- dict <-> scenario


def scenario_to_dict(scn: Scenario) -> dict:
    """Every field of ``scn`` as nested plain Python values (TOML-ready; arrays as nested lists).

    Key order follows the dataclass declarations; sections are dicts, e.g.
    ``d["spacecraft"]["modes"]["omega_f"]``.
    """

    def conv(obj, schema):
        out = {}
        for name, sub in schema.items():
            v = getattr(obj, name)
            if isinstance(sub, dict):
                out[name] = conv(v, sub)
            elif sub.kind == "array":
                out[name] = np.asarray(v, dtype=float).tolist()
            elif sub.kind == "float":
                out[name] = float(v)
            elif sub.kind == "int":
                out[name] = int(v)
            elif sub.kind == "bool":
                out[name] = bool(v)
            elif sub.kind == "table":
                out[name] = _convert_table(v, sub, "scenario")
            else:
                out[name] = str(v)
        return out

    return conv(scn, _SCHEMA)


def scenario_from_dict(d: Mapping, source: str = "<dict>", *, base_dir=None) -> Scenario:
    """Build and validate a :class:`Scenario` from a (partial) nested mapping, e.g. a parsed TOML file.

    Parameters
    ----------
    d : mapping with the layout of the module docstring; every key optional. Values
        may be TOML/Python scalars and nested lists, or numpy scalars and arrays.
    source : name used in error messages (the file name).
    base_dir : directory against which a ``base = "x.toml"`` path is resolved (default: cwd).

    Raises
    ------
    ConfigErrors : unknown keys, wrong types (every one).
    ConfigError : bad ``base``.
    ScenarioErrors : values fail :func:`validate_scenario` (each reason ends with ``(in SOURCE)``).
    """
    return _from_dict(d, source, Path(".") if base_dir is None else Path(base_dir), ())


def _from_dict(d: Mapping, source: str, base_dir: Path, chain: tuple) -> Scenario:
    if not isinstance(d, Mapping):
        raise ConfigError(f"{source}: expected a table at the top level, got {_type_name(d)}")
    start = Scenario()
    if "base" in d:
        start = _resolve_base(d["base"], source, base_dir, chain)
    merged = scenario_to_dict(start)
    explicit: set[str] = set()
    problems: list[str] = []
    bad: set[str] = set()
    body = {k: v for k, v in d.items() if k not in _TOP_EXTRA}
    _merge(merged, body, _SCHEMA, "", source, explicit, problems, bad)
    if problems:  # values are checked once the structure is sound: a misspelt key would cause false alarms
        raise ConfigErrors(problems)
    errors: list[ParameterError] = []
    if "initial.attitude_kind" in explicit and "initial.attitude" not in explicit:
        if merged["initial"]["attitude_kind"] != start.initial.attitude_kind:
            errors.append(ParameterError(
                "initial.attitude",
                f"initial.attitude_kind changed to {merged['initial']['attitude_kind']!r} "
                f"but initial.attitude is not given (the inherited one is {start.initial.attitude_kind!r})",
            ))
            bad.add("initial.attitude")
    _layout_fill(merged, explicit)
    _autosize(merged, explicit)
    _reference_neutral(merged, explicit)
    scn = _from_plain(merged)
    errors += scenario_errors(scn, _bad=frozenset(bad))
    if errors:
        err = ScenarioErrors([ParameterError(e.field, f"{e.reason} (in {source})") for e in errors])
        err.source = source
        raise err
    return scn

def _layout_fill(merged: dict, explicit: set) -> None:
    """``wheels.axes`` from ``wheels.layout`` unless the file gives them (rule ``layout_axes`` compares them).

    An invalid layout or angle leaves the axes as they are: the field checks report it.
    """
    w = merged["wheels"]
    layout, angle = w.get("layout"), w.get("pyramid_angle")
    if "wheels.axes" in explicit or layout not in _LEAVES["wheels.layout"].choices or layout == "custom":
        return
    if not (_is_real(angle) and math.isfinite(float(angle))
            and _LEAVES["wheels.pyramid_angle"].spec.range.contains(float(angle))):
        # the angle's own check reports it; the layout's axes at the default angle keep the wheel count right,
        # so that the per-wheel arrays of the file are not reported against the inherited count (the rule
        # layout_axes, which reads the angle, is skipped)
        w["axes"] = wheel_layout_axes(layout).tolist()
        return
    w["axes"] = wheel_layout_axes(layout, float(angle)).tolist()


def _resolve_base(base, source: str, base_dir: Path, chain: tuple) -> Scenario:
    if not isinstance(base, str):
        raise _cfg_err(source, "base", f"expected a string (built-in name or .toml path), got {_type_name(base)}")
    names = builtin_names()
    if base in names:
        if ("builtin", base) in chain:
            raise _cfg_err(source, "base", f"circular base chain through built-in {base!r}")
        return _load_builtin_uncached(base, chain + (("builtin", base),))
    if base.endswith(".toml"):
        path = (base_dir / base).resolve()
        if ("file", str(path)) in chain:
            raise _cfg_err(source, "base", f"circular base chain through {path}")
        if not path.is_file():
            raise _cfg_err(source, "base", f"no such file {str(path)!r}")
        return _load_path(path, chain + (("file", str(path)),))
    raise _cfg_err(
        source,
        "base",
        f"{base!r} is neither a built-in scenario ({', '.join(names)}) nor a .toml path{_suggest(base, names)}",
    )


def _parse_toml(text: str, source: str) -> dict:
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{source}: TOML syntax error: {exc}") from None
    except RecursionError:  # tomllib parses nested arrays and inline tables recursively
        raise ConfigError(f"{source}: TOML nesting too deep (arrays or inline tables nested hundreds of levels; "
                          f"the deepest scenario value is {max(leaf.ndim for leaf in _LEAVES.values())} levels)"
                          ) from None


def loads_scenario(text: str, source: str = "<string>") -> Scenario:
    """Parse TOML text into a validated :class:`Scenario` (``base`` paths relative to the cwd)."""
    return scenario_from_dict(_parse_toml(text, source), source)


def _load_path(path: Path, chain: tuple) -> Scenario:
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: not UTF-8 text (byte {exc.start}); a scenario file must be TOML") from None
    return _from_dict(_parse_toml(text, str(path)), str(path), path.parent, chain)


class MissingScenarioFile(FileNotFoundError, ConfigError):
    """:func:`load_scenario` of a path that is not a file: an ``OSError`` (as before) and a :class:`ConfigError`
    with a one-line message (naming the built-in scenario when the path is one's name)."""


def load_scenario(path) -> Scenario:
    """Read a TOML scenario file (partial files allowed; ``base`` paths relative to the file).

    Raises ``OSError`` if the file cannot be read, :class:`ConfigError` /
    :class:`ParameterError` as :func:`scenario_from_dict`.
    """
    p = Path(path)
    if not p.is_file():
        names = builtin_names()
        hint = (f" ({str(path)!r} is a built-in scenario: flexsat.load({str(path)!r}) or load_builtin)"
                if str(path) in names else "")
        what = "Is a directory, not a scenario file" if p.is_dir() else "No such file"
        raise MissingScenarioFile(f"{str(path)!r}: {what}{hint}")
    return _load_path(p, (("file", str(p.resolve())),))


# ----------------------------------------------------------------------------- TOML writer


def _fmt_scalar(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(v)  # shortest round-trip repr; inf / nan / -0.0 are valid TOML
    if isinstance(v, str):
        return json.dumps(v)  # JSON escapes are a subset of TOML basic-string escapes
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


_BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")


def _fmt_value(v) -> str:
    if isinstance(v, Mapping):  # an inline table (controller.options)
        items = ", ".join(f"{k if _BARE_KEY.match(k) else json.dumps(k)} = {_fmt_value(x)}" for k, x in v.items())
        return "{" + (" " + items + " " if items else "") + "}"
    if isinstance(v, list) and any(isinstance(x, Mapping) for x in v):
        return "[" + ", ".join(_fmt_value(x) for x in v) + "]"
    if isinstance(v, list):
        if v and isinstance(v[0], list):
            rows = "".join(f"    {_fmt_value(r)},\n" for r in v)
            return "[\n" + rows + "]"
        return "[" + ", ".join(_fmt_scalar(x) for x in v) + "]"
    return _fmt_scalar(v)




def _shape_txt(shape: tuple) -> str:
    return "(" + ", ".join(str(s) for s in shape) + ("," if len(shape) == 1 else "") + ")"


def _allowed(leaf: _Leaf) -> str:
    """The allowed values of a leaf in words: an enum, true/false, a range, or ``""``."""
    if leaf.choices is not None:
        return " | ".join(json.dumps(c) for c in leaf.choices)
    if leaf.kind == "bool":
        return "true | false"
    if leaf.kind == "table":
        return "table"
    if leaf.spec.range is not None:
        return str(leaf.spec.range)
    if leaf.kind in ("float", "array"):
        return "finite"
    return ""


def _facts(leaf: _Leaf) -> str:
    """``unit; shape; allowed values`` of a leaf, the part of its comment that is not prose."""
    parts = []
    if leaf.kind in ("float", "int", "array"):
        parts.append("dimensionless" if leaf.spec.unit == "-" else leaf.spec.unit)  # every number states its unit
    elif leaf.spec.unit != "-":
        parts.append(leaf.spec.unit)
    if leaf.spec.shape:
        parts.append(f"shape {_shape_txt(leaf.spec.shape)}")
    allowed = _allowed(leaf)
    if allowed:
        parts.append(allowed)
    return "; ".join(parts)


def _section_doc(cls, quote: str = "") -> str:
    """First paragraph of a section's docstring, on one line (RST ````x```` as ``quote x quote``)."""
    doc = (cls.__doc__ or "").strip().split("\n\n")[0]
    return " ".join(doc.split()).replace("``", quote)


def _comment(text: str, width: int = 100) -> list[str]:
    """``text`` as wrapped TOML comment lines (a bracketed provenance tag is never split)."""
    text = re.sub(r"\[[^\]]*\]$", lambda m: m.group(0).replace(" ", "\xa0"), text)
    lines = textwrap.wrap(text, width=width, initial_indent="# ", subsequent_indent="#   ",
                          break_long_words=False, break_on_hyphens=False)
    return [ln.replace("\xa0", " ") for ln in lines]


def _parses(value_text: str) -> bool:
    try:
        tomllib.loads("x = " + value_text)
    except tomllib.TOMLDecodeError:
        return False
    return True


def _file_comments(text: str) -> dict[str, str]:
    """``{dotted.key: comment}``: the comment a scenario file writes on a key's line or in the lines right above
    it (inside a table), e.g. ``effectiveness = [0.6, 0.5, 0.4] # E_f [P Eq. 27]`` -> ``"E_f [P Eq. 27]"``."""
    notes: dict[str, str] = {}
    table, block, pending = "", [], None  # pending: (path, parts, value text) of a multi-line value
    for raw in text.splitlines():
        ln = raw.strip()
        if pending is not None:
            path, parts, acc = pending
            acc += "\n" + raw
            if not _parses(acc):
                pending = (path, parts, acc)
                continue
            pending = None
            if parts:
                notes[path] = " ".join(parts)
            continue
        if not ln:
            block = []
            continue
        if ln.startswith("#"):
            block.append(ln.lstrip("#").strip())
            continue
        m = re.match(r"\[\s*([A-Za-z0-9_.-]+)\s*\]\s*(#.*)?$", ln)
        if m:
            table, block = m.group(1) + ".", []
            continue
        m = re.match(r"([A-Za-z0-9_-]+)\s*=(.*)$", ln)
        if m:
            path, rest = table + m.group(1), m.group(2)
            parts = list(block) if table else []  # the header comment of a file is not a key's note
            cut = next((i for i, c in enumerate(rest) if c == "#" and _parses(rest[:i])), None)
            if cut is None and "#" in rest and rest.split("#", 1)[0].strip() in ("[", "[["):
                cut = rest.index("#")  # `J_s = [  # comment`: a multi-line array opened on the key's line
            if cut is not None:
                parts.append(rest[cut + 1:].strip())
            if cut is None and not _parses(rest):
                pending = (path, parts, rest)
            elif parts:
                notes[path] = " ".join(parts)
        block = []
    return notes


def _leaf_paths(d: Mapping, prefix: str = "") -> set[str]:
    out: set[str] = set()
    for k, v in d.items():
        if isinstance(v, Mapping):
            out |= _leaf_paths(v, f"{prefix}{k}.")
        else:
            out.add(prefix + k)
    return out


def scenario_notes(spec: str) -> dict[str, str]:
    """``{dotted.key: "FILE: comment"}``: the comments of a scenario file and of its ``base`` chain on the keys
    they set (a key a file sets replaces the note of its base), for ``dumps_scenario(..., notes=...)``.

    ``spec`` is a built-in name or a path, as for :func:`resolve_scenario` (which must have accepted it).
    """
    notes: dict[str, str] = {}
    seen: set[str] = set()

    def visit(name: str, text: str, base_dir: Path) -> None:
        if name in seen:  # a circular chain is the loader's error; never loop here
            return
        seen.add(name)
        d = tomllib.loads(text)
        base = d.get("base")
        if isinstance(base, str):
            if base in builtin_names():
                visit(f"{base}.toml", _builtin_files()[base].read_text(encoding="utf-8"), Path("."))
            elif (base_dir / base).is_file():
                bp = (base_dir / base).resolve()
                visit(str(bp), bp.read_text(encoding="utf-8"), bp.parent)
        own = _file_comments(text)
        label = Path(name).name
        for path in _leaf_paths({k: v for k, v in d.items() if k not in _TOP_EXTRA}):
            notes.pop(path, None)
            if path in own and path in _LEAVES:
                notes[path] = f"{label}: {own[path]}"

    if spec in builtin_names():
        visit(f"{spec}.toml", _builtin_files()[spec].read_text(encoding="utf-8"), Path("."))
    else:
        p = Path(spec).resolve()
        visit(str(p), p.read_text(encoding="utf-8"), p.parent)
    return notes


def dumps_scenario(scn: Scenario, *, comments: bool = False, notes: Mapping[str, str] | None = None) -> str:
    """Full TOML text of ``scn``: every field, lossless (``loads_scenario`` gives it back exactly).

    With ``comments``, each section header is preceded by the section's summary and each key by a
    comment with its unit (``dimensionless`` for a pure number), shape, allowed values, description and
    provenance (``flexsat config dump``); ``notes`` (:func:`scenario_notes`) adds the comment the scenario's
    own file gave a key, e.g. ``# S2.toml: E_f [P Eq. 27]``.
    """
    notes = notes or {}
    d = scenario_to_dict(scn)
    if comments:
        lines = _comment("flexsat scenario: every parameter, each with its unit, shape, allowed values, description "
                         "and provenance tag ([P] paper, [P-fixed] paper corrected, [B] benchmark, [C] chosen, "
                         "[D] derived); docs/parameters.md lists them all.")
    else:
        lines = ["# flexsat scenario: full dump (every field); see flexsat.config for the layout."]

    def key(path: str, name: str, v) -> None:
        if comments:
            leaf = _LEAVES[path]
            facts = _facts(leaf)
            lines.extend(_comment(f"{facts + '. ' if facts else ''}{leaf.spec.description} [{leaf.spec.source}]"))
            if path in notes:
                lines.extend(_comment(notes[path]))
        lines.append(f"{name} = {_fmt_value(v)}")

    def table(path: str, sec: dict):
        lines.append("")
        if comments:
            lines.extend(_comment(_section_doc(_SECTION_CLASSES[path])))
        lines.append(f"[{path}]")
        subs = []
        for k, v in sec.items():
            if isinstance(v, dict) and f"{path}.{k}" not in _LEAVES:
                subs.append((k, v))
            else:
                key(f"{path}.{k}", k, v)
        for k, v in subs:
            table(f"{path}.{k}", v)

    for k, v in d.items():
        if not isinstance(v, dict):
            key(k, k, v)
    for k, v in d.items():
        if isinstance(v, dict):
            table(k, v)
    return "\n".join(lines) + "\n"


# ----------------------------------------------------------------------------- docs/parameters.md


def _md(text: str) -> str:
    return text.replace("|", "\\|")


def _default_txt(leaf: _Leaf) -> str:
    v = leaf.default
    if leaf.kind == "array":
        a = np.asarray(v, dtype=float)
        if a.size and np.all(a == a.ravel()[0]) and a.ndim == 1:
            return f"{a.ravel()[0]:g} each"
        if a.ndim == 2 and a.shape[0] == a.shape[1] and np.array_equal(a, np.eye(a.shape[0])):
            return "identity"
        if a.ndim == 2 and not np.any(a):
            return "zeros"
        if not a.size:
            return "[] (none)"
        return json.dumps(np.vectorize(lambda x: float(f"{x:.12g}"))(a).tolist()).replace('"', "")
    if leaf.kind == "str":
        return json.dumps(v)
    if leaf.kind == "table":
        return _fmt_value(dict(v))
    if leaf.kind == "bool":
        return "true" if v else "false"
    return f"{v:g}" if leaf.kind == "float" else str(v)


def parameters_markdown() -> str:
    """The text of docs/parameters.md: one table per section, generated from the field declarations.

    Write it with ``flexsat config docs > docs/parameters.md``; a test checks the committed page is current.
    """
    out = [
        "# Scenario parameters",
        "",
        "<!-- generated from src/flexsat/params.py by `flexsat config docs > docs/parameters.md`; edit there -->",
        "",
        "Every field of a scenario TOML file, section by section, as declared in `flexsat.params`. Every field is "
        "optional in a file: it defaults to the file's `base` scenario, else to the value below (scenario S0 "
        "with the ESO on). `flexsat config dump [SCENARIO]` writes a complete file with these facts as comments.",
        "",
        "Shapes use the symbols `n_modes` (length of `spacecraft.modes.omega_f`), `n_wheels` (columns of "
        "`wheels.axes`) and `n_attitude` (3, or 4 for a quaternion). Every number must be finite unless its "
        "range says `or inf`; a range applies to each entry of an array. Provenance: [P] the paper, [P-fixed] "
        "the paper corrected (docs/deviations.md), [B] benchmark literature, [C] chosen by flexsat, [D] derived.",
        "",
        "| name | shape | unit | allowed | default | description |",
        "|---|---|---|---|---|---|",
    ]
    for path in ("name", "description"):
        out.append(_md_row(_LEAVES[path], path))
    for sec, cls in _SECTION_CLASSES.items():
        out += ["", f"## [{sec}]", "", _md(_section_doc(cls, "`")), "",
                "| name | shape | unit | allowed | default | description |", "|---|---|---|---|---|---|"]
        for path, leaf in _LEAVES.items():
            if path.rsplit(".", 1)[0] == sec:
                out.append(_md_row(leaf, path.rsplit(".", 1)[1]))
    out += ["", "## Rules across fields", "",
            "Besides each field's own range, `validate_scenario` checks (every violation is reported, one line "
            "each, naming the field):", ""]
    for r in _RULES:
        out.append(f"- {_md(r.doc)}")
    return "\n".join(out) + "\n"


def _md_row(leaf: _Leaf, name: str) -> str:
    shape = _shape_txt(leaf.spec.shape) if leaf.spec.shape else ("table" if leaf.kind == "table" else "scalar")
    unit = leaf.spec.unit
    cells = [f"`{name}`", shape, _md(unit), _md(_allowed(leaf)), _md(_default_txt(leaf)),
             _md(f"{leaf.spec.description} [{leaf.spec.source}]")]
    return "| " + " | ".join(cells) + " |"

# ----------------------------------------------------------------------------- comparison


def scenario_diff(a: Scenario, b: Scenario) -> list[str]:
    """Dotted paths of the fields where ``a`` and ``b`` differ (arrays: exact shape and bits; ``[]`` if equal).

    Dataclass ``==`` cannot compare numpy fields; use ``not scenario_diff(a, b)``.
    NaN compares equal to NaN here, and ``-0.0`` differs from ``0.0``.
    """
    out = []
    for path, leaf in _LEAVES.items():
        va, vb = _getattr_path(a, path), _getattr_path(b, path)
        if leaf.kind in ("array", "float"):
            xa, xb = np.asarray(va, dtype=float), np.asarray(vb, dtype=float)
            if xa.shape != xb.shape or xa.tobytes() != xb.tobytes():
                same_nan = xa.shape == xb.shape and np.array_equal(xa, xb, equal_nan=True) and np.array_equal(
                    np.signbit(xa), np.signbit(xb)
                )
                if not same_nan:
                    out.append(path)
        elif type(va) is not type(vb) or va != vb:
            out.append(path)
    return out


def _getattr_path(obj, path: str):
    for k in path.split("."):
        obj = getattr(obj, k)
    return obj


# ----------------------------------------------------------------------------- validation


#: ``np.float64(2.0)`` / ``np.int64(3)`` / ``np.True_`` in a message: printed as the plain value.
_NP_SCALAR_RE = re.compile(r"np\.(?:float|int|uint)\d*\(([^()]*)\)|np\.(True|False)_")


class _Checks:
    """Collects the errors of one scenario; a field with an error is not used by later rules."""

    def __init__(self, bad=()):
        self.found: list[tuple[tuple, ParameterError]] = []
        self.bad: set[str] = set(bad)
        self.sizes: dict[str, int | None] = {}
        self.attitude_kind: str | None = None
        self.ref_attitude_kind: str | None = None

    def add(self, order: tuple, field: str, reason: str, *, block: bool = True) -> None:
        # a value given as a numpy scalar (the Python API, a campaign's dispersion) prints as a number, not as
        # np.float64(2.0): the reprs of the rules' messages are normalised here, in one place
        reason = _NP_SCALAR_RE.sub(lambda mo: mo.group(1) if mo.group(1) is not None else mo.group(2), reason)
        self.found.append((order, ParameterError(field, reason)))
        if block:
            self.bad.add(field)

    def ok(self, *paths: str) -> bool:
        if not self.bad:
            return True
        return not any(p == b or p.startswith(b + ".") for p in paths for b in self.bad)

    def errors(self) -> list[ParameterError]:
        return [e for _, e in sorted(self.found, key=lambda t: t[0])]


@dataclasses.dataclass(frozen=True)
class _Rule:
    """A rule that ties fields together: runs when none of ``reads`` has an error yet."""

    name: str
    reads: tuple[str, ...]
    doc: str
    fn: Callable
    block: bool


#: The tolerances of :mod:`flexsat.params` that rules cite (their values appear on docs/parameters.md).
_TOLERANCES = {"AXIS_NORM_TOL": AXIS_NORM_TOL, "SPAN_SV_MIN": SPAN_SV_MIN, "SYMMETRY_RTOL": SYMMETRY_RTOL,
               "QUATERNION_NORM_TOL": QUATERNION_NORM_TOL, "MULTIPLE_RTOL": MULTIPLE_RTOL}

#: The cross-field rules of :func:`validate_scenario`, in the order they run.
_RULES: list[_Rule] = []


def _rule(*reads: str, block: bool = True):
    """Register ``fn(scn, sizes) -> iterable of (field, reason)`` as a rule reading ``reads``.

    ``block``: a field the rule finds wrong is not used by later rules (for premises such as
    "``J_s`` is SPD"; timing rules do not block, so that every timing error is reported).
    """

    def deco(fn):
        doc = " ".join((fn.__doc__ or "").split())
        for name, value in _TOLERANCES.items():
            doc = doc.replace(f"`flexsat.params.{name}`", f"`{name}` = {value:.0e}".replace("e-0", "e-"))
        _RULES.append(_Rule(fn.__name__.lstrip("_"), reads, doc, fn, block))
        return fn

    return deco


def _first_bad(a: np.ndarray, mask: np.ndarray) -> str:
    """``x`` or ``x at [i]`` / ``x at [i, j]`` for the first entry where ``mask`` holds."""
    if a.ndim == 0:
        return repr(float(a))
    idx = tuple(int(i) for i in np.argwhere(mask)[0])
    return f"{float(a[idx])!r} at [{', '.join(map(str, idx))}]"


def _check_leaf(scn, leaf: _Leaf, ck: _Checks, order: tuple) -> None:
    """Type, enum, finiteness, range and shape of one field, from its declaration."""
    path, spec = leaf.path, leaf.spec
    v = _getattr_path(scn, path)
    if leaf.kind == "table":
        try:
            _convert_table(v, leaf, "scenario")
        except ConfigError as exc:
            ck.add(order, path, str(exc).split(f"{path}", 1)[-1].lstrip(".: ") or "not a table of TOML values")
        return
    if leaf.kind == "str":
        if not isinstance(v, str):
            ck.add(order, path, f"expected a string, got {_type_name(v)} {_short(v)}")
        elif leaf.choices is not None and v not in leaf.choices:
            opts = ", ".join(repr(c) for c in leaf.choices)
            ck.add(order, path, f"{_short(v)} is not one of {opts}{_suggest(v, leaf.choices)}")
        return
    if leaf.kind == "bool":
        if not isinstance(v, (bool, np.bool_)):
            ck.add(order, path, f"expected true or false, got {_type_name(v)} {_short(v)}")
        return
    if leaf.kind == "int" and not _is_int(v):
        ck.add(order, path, f"expected an integer, got {_type_name(v)} {_short(v)}")
        return
    if leaf.kind == "float" and not _is_real(v):
        ck.add(order, path, f"expected a number, got {_type_name(v)} {_short(v)}")
        return
    rng = spec.range
    if leaf.kind != "array":  # scalar fast path (campaigns validate every case)
        try:
            x = float(v)
        except OverflowError:
            ck.add(order, path, f"out of the float range, got {_short(v)}")
            return
        if math.isnan(x) or (math.isinf(x) and not (rng is not None and rng.allow_inf)):
            ck.add(order, path, f"must be finite, got {x!r}")
        elif rng is not None and not rng.contains(x):
            why = f" ({spec.why})" if spec.why else ""
            unit = f" {spec.unit}" if spec.unit not in ("-", "") else ""
            got = _short(v) if leaf.kind == "int" else repr(x)
            ck.add(order, path, f"{rng.requirement()}{why}, got {got}{unit}")
        return
    a = np.asarray(v)
    if a.dtype.kind not in "iuf":
        ck.add(order, path, f"expected an array of numbers, got dtype {a.dtype}")
        return
    a = a.astype(float)
    allow_inf = rng is not None and rng.allow_inf
    nonfinite = np.isnan(a) | (np.isinf(a) & (not allow_inf))  # -inf with allow_inf: the range rejects it
    if np.any(nonfinite):
        ck.add(order, path, f"must be finite, got {_first_bad(a, nonfinite)}" if a.ndim == 0 else
               f"must be finite, contains {_first_bad(a, nonfinite)}")
        return
    if rng is not None:
        outside = ~rng.contains(a)
        if np.any(outside):
            why = f" ({spec.why})" if spec.why else ""
            ck.add(order, path, f"{rng.requirement()}{why}, got {_first_bad(a, outside)}")
    _check_shape(leaf, a, ck, order)


def _check_shape(leaf: _Leaf, a: np.ndarray, ck: _Checks, order: tuple) -> None:
    shape = leaf.spec.shape
    want = tuple(ck.sizes.get(s) if isinstance(s, str) else s for s in shape)
    if any(w is None for w in want):
        return  # a size that is itself malformed is reported on its defining field
    if a.shape == want:
        return
    syms = [s for s in shape if isinstance(s, str)]
    if syms == ["n_attitude"]:
        note = f" for attitude_kind {ck.attitude_kind!r}"
    elif "n_ref_attitude" in syms:
        note = f" for reference.attitude_kind {ck.ref_attitude_kind!r}"
    elif syms:
        parts = []
        for s in dict.fromkeys(syms):
            parts.append(f"{s} = {ck.sizes[s]} from {DIMENSIONS[s][0]}")
        note = f" ({'; '.join(parts)})"
    else:
        note = ""
    hint = f"; give {leaf.path} explicitly" if syms and syms not in (["n_attitude"], ["n_ref_attitude"]) else ""
    ck.add(order, leaf.path, f"expected shape {_shape_txt(want)}{note}, got {_shape_txt(a.shape)}{hint}")


def _sizes(scn, ck: _Checks) -> None:
    """The sizes of :data:`flexsat.params.DIMENSIONS`; a malformed defining field is reported here."""
    for sym, (path, axis, what) in DIMENSIONS.items():
        if path is None:
            continue
        ck.sizes[sym] = None
        if not ck.ok(path):
            continue
        a = np.asarray(_getattr_path(scn, path))
        shape = _LEAVES[path].spec.shape
        if a.ndim != len(shape) or any(not isinstance(s, str) and a.shape[i] != s for i, s in enumerate(shape)):
            dims = "a 1-D array" if len(shape) == 1 else "shape"
            ck.add((_ORDER[path], 0), path, f"expected {dims} {_shape_txt(shape)} ({what}), got shape "
                   f"{_shape_txt(a.shape)}")
            continue
        ck.sizes[sym] = int(a.shape[axis])
    kind = scn.initial.attitude_kind if ck.ok("initial.attitude_kind") else None
    ck.attitude_kind = kind
    ck.sizes["n_attitude"] = _ATTITUDE_LEN.get(kind) if isinstance(kind, str) else None
    rkind = scn.reference.attitude_kind if ck.ok("reference.attitude_kind") else None
    ck.ref_attitude_kind = rkind
    ck.sizes["n_ref_attitude"] = _ATTITUDE_LEN.get(rkind) if isinstance(rkind, str) else None


def scenario_errors(scn: Scenario, *, memory_budget_bytes: float | None = None,
                    _bad: frozenset = frozenset()) -> list[ParameterError]:
    """Every problem of ``scn``, one :class:`ParameterError` each (``[]`` if it is valid).

    Per field (from its declaration in :mod:`flexsat.params`): type, enum, finiteness, range and
    shape against ``n_modes`` / ``n_wheels`` (:data:`ARRAY_SHAPES`). Then the cross-field rules
    (``_RULES``; listed on docs/parameters.md), each skipped when a field it reads is already wrong.
    Order: fields in declaration order, then the rules. ``memory_budget_bytes`` overrides
    :func:`memory_budget` for the resource rule.
    """
    if not isinstance(scn, Scenario):
        return [ParameterError("scenario", f"expected a flexsat.params.Scenario, got {type(scn).__name__}")]
    ck = _Checks(_bad)
    for i, (path, cls) in enumerate(_SECTION_CLASSES.items()):
        if not ck.ok(path):
            continue
        v = _getattr_path(scn, path)
        if not isinstance(v, cls):
            ck.add((-1, i), path, f"expected a {cls.__name__}, got {type(v).__name__}")
    for path, leaf in _LEAVES.items():
        if ck.ok(path) and leaf.kind in ("str", "int"):
            _check_leaf(scn, leaf, ck, (_ORDER[path], 0))  # enums and integers first: sizes depend on them
    _sizes(scn, ck)
    for path, leaf in _LEAVES.items():
        if ck.ok(path) and leaf.kind not in ("str", "int"):
            _check_leaf(scn, leaf, ck, (_ORDER[path], 1))
    base = len(_ORDER)
    token = _BUDGET.set(memory_budget() if memory_budget_bytes is None else float(memory_budget_bytes))
    try:
        for j, r in enumerate(_RULES):
            if ck.ok(*r.reads):
                try:
                    with np.errstate(all="ignore"):
                        found = list(r.fn(scn, ck.sizes) or ())
                except (np.linalg.LinAlgError, OverflowError, ZeroDivisionError, FloatingPointError) as exc:
                    # values each in range but extreme together (1e300 inertias): a clean error, not a traceback
                    found = [(r.reads[0], f"cannot be checked with {', '.join(r.reads[1:5])}: numerical failure "
                                          f"({type(exc).__name__}); the values are too extreme")]
                for field, reason in found:
                    ck.add((base + j, 0), field, reason, block=r.block)
    finally:
        _BUDGET.reset(token)
    return ck.errors()


def validate_scenario(scn: Scenario, *, memory_budget_bytes: float | None = None) -> None:
    """Check every field of ``scn``; raise :class:`flexsat.params.ScenarioErrors` listing every problem.

    ``ScenarioErrors`` is a :class:`ParameterError` whose ``errors`` hold one error per problem and
    whose ``field`` / ``reason`` are the first's; see :func:`scenario_errors` for what is checked.
    Campaigns call this on dispersed scenarios. It never modifies or resizes anything.
    ``memory_budget_bytes`` overrides :func:`memory_budget` (the resource rule).
    """
    errors = scenario_errors(scn, memory_budget_bytes=memory_budget_bytes)
    if errors:
        raise ScenarioErrors(errors)


def _is_multiple(a: float, b: float) -> bool:
    return integer_multiple(a, b) is not None


#: RK4 stability limit on the negative real axis, |lambda dt| < 2.785.
_RK4_REAL_LIMIT = 2.785


def _spd(path: str, J: np.ndarray, name: str):
    if not is_symmetric(J):
        yield path, f"{name} is not symmetric (max |J - J^T| = {float(np.max(np.abs(J - J.T))):.3g})"
        return
    scale = max(1.0, float(np.max(np.abs(J))))
    ev = np.linalg.eigvalsh(0.5 * (J + J.T))
    if ev[0] <= 1e-12 * scale:
        yield path, f"{name} is not positive definite (eigenvalues {np.array2string(ev, precision=4)})"


def _check_M(J: np.ndarray, GIG: np.ndarray, delta: np.ndarray, which: str, jb_path: str, m_path: str):
    J_b = J - GIG
    ev = np.linalg.eigvalsh(0.5 * (J_b + J_b.T))
    if ev[0] <= 0.0:
        yield jb_path, (f"{which} J_b = J - G diag(I_w) G^T is not positive definite "
                        f"(min eigenvalue {ev[0]:.4g} kg m^2)")
        return
    M = J_b - delta.T @ delta
    ev = np.linalg.eigvalsh(0.5 * (M + M.T))
    if ev[0] <= 0.0:
        yield m_path, (f"{which} M = J_b - delta^T delta is not positive definite (min eigenvalue {ev[0]:.4g} "
                       "kg m^2; the hub equation needs M > 0)")


def _GIG(scn) -> np.ndarray:
    G = np.asarray(scn.wheels.axes, dtype=float)
    return G @ np.diag(np.asarray(scn.wheels.I_w, dtype=float)) @ G.T


@_rule("name")
def _name_nonempty(scn, sizes):
    """`name` is not blank."""
    if not scn.name.strip():
        yield "name", "must be a non-empty string"


@_rule("wheels.axes")
def _wheel_count(scn, sizes):
    """`wheels.axes` has at least 3 columns (wheels)."""
    n = sizes["n_wheels"]
    if n is not None and n < 3:
        yield "wheels.axes", f"needs at least 3 wheels (columns) to span 3-D, got {n}"


@_rule("wheels.axes")
def _axes_unit(scn, sizes):
    """Each column of `wheels.axes` is a unit vector within `flexsat.params.AXIS_NORM_TOL` (one error per column)."""
    G = np.asarray(scn.wheels.axes, dtype=float)
    norms = np.linalg.norm(G, axis=0)
    for i in np.flatnonzero(axes_norm_error(G) > AXIS_NORM_TOL):
        yield "wheels.axes", (f"column {i} (wheel {i} spin axis) has norm {norms[i]:.12g}, must be a unit vector "
                              f"(tolerance {AXIS_NORM_TOL:g})")


@_rule("wheels.layout", "wheels.pyramid_angle", "wheels.axes")
def _layout_axes(scn, sizes):
    """With `wheels.layout` other than `custom`, `wheels.axes` are the layout's (`flexsat.params.wheel_layout_axes`,
    to `flexsat.params.AXIS_NORM_TOL`): give axes only with `layout = "custom"`."""
    w = scn.wheels
    if w.layout == "custom":
        return
    want = wheel_layout_axes(w.layout, w.pyramid_angle)
    G = np.asarray(w.axes, dtype=float)
    if G.shape != want.shape or float(np.max(np.abs(G - want))) > AXIS_NORM_TOL:
        yield "wheels.axes", (f"differ from the axes of wheels.layout = {w.layout!r} (flexsat.params.wheel_layout_axes"
                              f"); omit wheels.axes (they are computed) or set wheels.layout = \"custom\"")


@_rule("wheels.axes")
def _axes_span(scn, sizes):
    """The spin axes span 3-D (smallest singular value of `G` at least `flexsat.params.SPAN_SV_MIN`)."""
    G = np.asarray(scn.wheels.axes, dtype=float)
    if not spans_3d(G):
        sv = np.linalg.svd(G, compute_uv=False)
        yield "wheels.axes", f"spin axes do not span 3-D (rank {int(np.sum(sv >= SPAN_SV_MIN))} < 3)"


@_rule("spacecraft.J_s")
def _inertia_spd(scn, sizes):
    """`spacecraft.J_s` is symmetric (`flexsat.params.SYMMETRY_RTOL`) and positive definite."""
    yield from _spd("spacecraft.J_s", np.asarray(scn.spacecraft.J_s, dtype=float), "J_s")


@_rule("spacecraft.J_s", "wheels.axes", "wheels.I_w", "spacecraft.modes.delta")
def _nominal_M(scn, sizes):
    """Nominal `J_b = J_s - G diag(I_w) G^T` and `M = J_b - delta^T delta` are positive definite."""
    yield from _check_M(np.asarray(scn.spacecraft.J_s, dtype=float), _GIG(scn),
                        np.asarray(scn.spacecraft.modes.delta, dtype=float), "nominal", "wheels.I_w",
                        "spacecraft.modes.delta")


@_rule("faults.bias", "wheels.tau_max")
def _bias_below_limit(scn, sizes):
    """`|faults.bias[i]| < wheels.tau_max` for every wheel (else the saturated command could never cancel it)."""
    bias, tau = np.asarray(scn.faults.bias, dtype=float), scn.wheels.tau_max
    over = np.abs(bias) >= tau
    if np.any(over):
        i = int(np.argmax(over))
        yield "faults.bias", (f"|bias[{i}]| = {abs(bias[i])!r} N m is >= wheels.tau_max = {tau!r} N m: "
                              "the saturated command could never cancel it")


@_rule("wheels.tau_max", "controller.kind")
def _finite_torque_box(scn, sizes):
    """`wheels.tau_max = inf` (no motor limit) only with `controller.kind = "none"`: the hybrid's MPC torque box
    and the baseline's acceleration box are sized from a finite per-wheel limit."""
    if not np.isfinite(scn.wheels.tau_max) and scn.controller.kind != "none":
        yield "wheels.tau_max", (f"inf (no limit) needs controller.kind = \"none\"; the {scn.controller.kind} "
                                 "controller sizes its torque box from a finite limit")


@_rule("uncertainty.delta_J")
def _delta_J_symmetric(scn, sizes):
    """`uncertainty.delta_J` is symmetric (`flexsat.params.SYMMETRY_RTOL`)."""
    if not is_symmetric(scn.uncertainty.delta_J):
        yield "uncertainty.delta_J", "must be symmetric"


@_rule("spacecraft.J_s", "uncertainty.inertia_scale", "uncertainty.delta_J", "wheels.axes", "wheels.I_w",
       "spacecraft.modes.delta")
def _truth_inertia(scn, sizes):
    """Truth `J_true = inertia_scale J_s + delta_J` is positive definite, and so are its `J_b` and `M`."""
    u = scn.uncertainty
    dJ = np.asarray(u.delta_J, dtype=float)
    J_true = u.inertia_scale * np.asarray(scn.spacecraft.J_s, dtype=float) + dJ
    path = "uncertainty.delta_J" if np.any(dJ != 0.0) else "uncertainty.inertia_scale"
    spd = list(_spd(path, J_true, "truth inertia J_true = inertia_scale J_s + delta_J"))
    if spd:
        yield from spd
        return
    yield from _check_M(J_true, _GIG(scn), np.asarray(scn.spacecraft.modes.delta, dtype=float), "truth", path, path)


@_rule("initial.attitude_kind", "initial.attitude")
def _quaternion_unit(scn, sizes):
    """A quaternion `initial.attitude` has unit norm within `flexsat.params.QUATERNION_NORM_TOL`."""
    if scn.initial.attitude_kind == "quaternion":
        qn = float(np.linalg.norm(scn.initial.attitude))
        if abs(qn - 1.0) > QUATERNION_NORM_TOL:
            yield "initial.attitude", f"quaternion must have unit norm (|q| = {qn:.9g})"


@_rule("reference.attitude_kind", "reference.target", "reference.targets")
def _reference_quaternion_unit(scn, sizes):
    """A quaternion `reference.target` and each row of `reference.targets` have unit norm within
    `flexsat.params.QUATERNION_NORM_TOL`."""
    r = scn.reference
    if r.attitude_kind != "quaternion":
        return
    qn = float(np.linalg.norm(r.target))
    if abs(qn - 1.0) > QUATERNION_NORM_TOL:
        yield "reference.target", f"quaternion must have unit norm (|q| = {qn:.9g})"
    rows = np.linalg.norm(np.asarray(r.targets, dtype=float), axis=1)
    for i in np.flatnonzero(np.abs(rows - 1.0) > QUATERNION_NORM_TOL):
        yield "reference.targets", f"row {i}: quaternion must have unit norm (|q| = {rows[i]:.9g})"


@_rule("reference.times")
def _schedule_increasing(scn, sizes):
    """`reference.times` is strictly increasing."""
    t = np.asarray(scn.reference.times, dtype=float)
    bad = np.flatnonzero(np.diff(t) <= 0.0)
    if bad.size:
        i = int(bad[0]) + 1
        yield "reference.times", (f"must be strictly increasing, got times[{i}] = {float(t[i])!r} s after "
                                  f"{float(t[i - 1])!r} s")


@_rule("reference.kind", "reference.transition", "wheels.tau_max")
def _planned_needs_box(scn, sizes):
    """A planned slew (`reference.kind = "slew"`, or `"schedule"` with `transition = "slew"`) needs a finite
    `wheels.tau_max`: the planner sizes it inside the nominal torque box."""
    r = scn.reference
    planned = r.kind == "slew" or (r.kind == "schedule" and r.transition == "slew")
    if planned and not np.isfinite(scn.wheels.tau_max):
        yield "wheels.tau_max", f"inf (no limit): the planned slews of reference.kind = {r.kind!r} need a finite box"


@_rule("reference.kind", "reference.transition", "reference.times", "reference.targets", "reference.attitude_kind",
       "reference.profile", "reference.ramp_fraction", "reference.shaper", "reference.shaper_modes",
       "reference.authority_margin", "reference.rate_limit", "wheels.I_w", "wheels.Omega_max", "reference.momentum_margin",
       "initial.attitude_kind", "initial.attitude", "spacecraft.J_s", "spacecraft.modes.omega_f",
       "spacecraft.modes.zeta", "wheels.axes", "wheels.tau_max", block=False)
def _schedule_slews_fit(scn, sizes):
    """With `reference.kind = "schedule"` and `transition = "slew"`, each planned slew (from the previous target,
    the first from the initial attitude) ends before the next of `reference.times` (docs/guidance.md)."""
    r = scn.reference
    if r.kind != "schedule" or r.transition != "slew" or not np.isfinite(scn.wheels.tau_max):
        return
    from flexsat.guidance import build_reference

    legs = build_reference(scn).legs
    for i in range(len(legs) - 1):
        end = legs[i].plan.t_end
        if end > r.times[i + 1]:
            yield "reference.times", (f"the planned slew to target {i} lasts {legs[i].plan.duration:.4g} s and ends "
                                      f"at {end:.4g} s, after times[{i + 1}] = {float(r.times[i + 1])!r} s")


@_rule("reference.kind", "environment.orbit.kind", "environment.orbit.e")
def _orbit_frames_circular(scn, sizes):
    """The nadir and hill references fly the frames of a circular `environment.orbit` (docs/guidance.md)."""
    o = scn.environment.orbit
    if scn.reference.kind in ("nadir", "hill") and o.kind == "keplerian" and o.e != 0.0:
        yield "environment.orbit.e", (f"{o.e!r}: reference.kind = {scn.reference.kind!r} needs a circular orbit "
                                      "(kind = 'circular' or e = 0)")


@_rule("controller.N_p", "controller.N_u")
def _controller_horizons(scn, sizes):
    """`controller.N_u <= controller.N_p`."""
    c = scn.controller
    if c.N_u > c.N_p:
        yield "controller.N_u", f"control horizon N_u = {c.N_u} exceeds the prediction horizon N_p = {c.N_p}"


@_rule("baseline.N_p", "baseline.N_u")
def _baseline_horizons(scn, sizes):
    """`baseline.N_u <= baseline.N_p`."""
    b = scn.baseline
    if b.N_u > b.N_p:
        yield "baseline.N_u", f"need 1 <= N_u <= N_p = {b.N_p}, got {b.N_u}"


def _multiple_rule(field: str, of: str, *, when: Callable | None = None, extra: str = ""):
    """A timing rule: ``field`` is an integer multiple of ``of`` (within ``MULTIPLE_RTOL``)."""

    def fn(scn, sizes):
        a, b = _getattr_path(scn, field), _getattr_path(scn, of)
        if when is not None and not when(scn):
            return
        if not a / b <= MAX_STEP_COUNT:  # no exact count: sim.t_final is reported by the step-count rule
            if field != "sim.t_final" and of != "sim.dt_log":
                yield field, f"is {a / b:.3g} times {of} = {b!r} s, more than the 2^53 a step count can hold"
            return
        if not _is_multiple(a, b):
            yield field, f"must be an integer multiple of {of} = {b!r} s{extra}, got {a!r} s"

    fn.__name__ = f"{field.replace('.', '_')}_multiple_of_{of.replace('.', '_')}"
    cond = " when `controller.kind = \"baseline\"`" if field == "baseline.t_s" else ""
    cond = " when it is longer" if field == "sim.dt_log" and of == "controller.dt_c" else cond
    fn.__doc__ = f"`{field}` is an integer multiple of `{of}`{cond} (within `flexsat.params.MULTIPLE_RTOL`)."
    reads = (field, of) + (("controller.kind",) if field == "baseline.t_s" else ())
    _rule(*reads, block=False)(fn)


_multiple_rule("controller.t_s", "controller.dt_c")
_multiple_rule("controller.dt_c", "sim.dt")
_multiple_rule("sim.dt_log", "sim.dt")
_multiple_rule("sim.t_final", "controller.dt_c")
_multiple_rule("sim.dt_log", "controller.dt_c", when=lambda s: s.sim.dt_log >= s.controller.dt_c,
               extra=" (the closed loop logs at inner steps)")
_multiple_rule("baseline.t_s", "controller.dt_c",
               when=lambda s: s.controller.kind == "baseline")


@_rule("sensors.kind", "sensors.gyro.rate", "controller.dt_c", block=False)
def _gyro_period(scn, sizes):
    """With `sensors.kind = "modelled"`, the gyro period `1 / sensors.gyro.rate` is an integer multiple of
    `controller.dt_c` (the sensors are sampled at inner updates)."""
    if scn.sensors.kind == "modelled":
        p, dt_c = 1.0 / scn.sensors.gyro.rate, scn.controller.dt_c
        if not (p / dt_c <= MAX_STEP_COUNT and _is_multiple(p, dt_c)):
            yield "sensors.gyro.rate", (f"the period 1/rate = {p!r} s must be an integer multiple of controller.dt_c "
                                        f"= {dt_c!r} s")


@_rule("sensors.kind", "sensors.star_tracker.rate", "sensors.star_tracker.latency", "sensors.gyro.rate",
       "controller.dt_c", block=False)
def _star_tracker_timing(scn, sizes):
    """With `sensors.kind = "modelled"`, the star-tracker period is an integer multiple of the gyro period and
    its latency a whole number (0 included) of `controller.dt_c` below the period."""
    if scn.sensors.kind != "modelled":
        return
    st = scn.sensors.star_tracker
    p, pg, dt_c = 1.0 / st.rate, 1.0 / scn.sensors.gyro.rate, scn.controller.dt_c
    if not (p / pg <= MAX_STEP_COUNT and _is_multiple(p, pg)):
        yield "sensors.star_tracker.rate", (f"the period 1/rate = {p!r} s must be an integer multiple of the gyro "
                                            f"period {pg!r} s")
    if st.latency > 0 and not (st.latency / dt_c <= MAX_STEP_COUNT and _is_multiple(st.latency, dt_c)
                               and st.latency < p):
        yield "sensors.star_tracker.latency", (f"must be a whole number of controller.dt_c = {dt_c!r} s below the "
                                               f"period {p!r} s, got {st.latency!r} s")


@_rule("sensors.star_tracker.outage_start", "sensors.star_tracker.outage_end", "navigation.mode")
def _outage_windows(scn, sizes):
    """Each star-tracker outage window ends after it starts; with `navigation.mode = "estimated"` none covers
    t = 0 (the MEKF starts from the star-tracker sample of t = 0)."""
    st = scn.sensors.star_tracker
    a, b = np.asarray(st.outage_start, dtype=float), np.asarray(st.outage_end, dtype=float)
    bad = np.flatnonzero(b <= a)
    if bad.size:
        i = int(bad[0])
        yield "sensors.star_tracker.outage_end", f"window {i} ends at {b[i]!r} s, not after its start {a[i]!r} s"
    if scn.navigation.mode == "estimated" and np.any((a <= 0.0) & (b > 0.0)):
        yield "sensors.star_tracker.outage_start", ("an outage covers t = 0, where navigation.mode = \"estimated\" "
                                                    "initialises the MEKF from the star tracker")


@_rule("navigation.mode", "sensors.kind")
def _estimated_needs_sensors(scn, sizes):
    """`navigation.mode = "estimated"` needs `sensors.kind = "modelled"` (the estimators run on sensor data)."""
    if scn.navigation.mode == "estimated" and scn.sensors.kind != "modelled":
        yield "navigation.mode", "\"estimated\" needs sensors.kind = \"modelled\" (the filters run on sensor data)"


@_rule("sensor_faults.gyro_kind", "sensor_faults.star_tracker_kind", "sensor_faults.strain_kind",
       "sensor_faults.gyro_end", "sensor_faults.star_tracker_end", "sensor_faults.strain_end",
       "sensor_fdir.enabled", "navigation.mode", block=False)
def _sensor_faults(scn, sizes):
    """Each `sensor_faults` kind is one of its codes (docs/fdir.md §6), each fault ends after its onset; sensor
    faults and `sensor_fdir.enabled` need `navigation.mode = "estimated"` (the sensors are sampled for the
    estimators only)."""
    f = scn.sensor_faults
    for unit in ("gyro", "star_tracker", "strain"):
        kind = np.atleast_1d(np.asarray(getattr(f, f"{unit}_kind"), dtype=float))
        bad = np.flatnonzero(kind != np.round(kind))
        if bad.size:
            yield f"sensor_faults.{unit}_kind", (f"{_first_bad(kind, kind != np.round(kind))} is not a fault code "
                                                 "(a whole number, docs/fdir.md §6)")
        on = np.atleast_1d(np.asarray(getattr(f, f"{unit}_onset"), dtype=float))
        end = np.atleast_1d(np.asarray(getattr(f, f"{unit}_end"), dtype=float))
        late = (kind != 0.0) & (end <= on)
        if late.any():
            i = int(np.flatnonzero(late)[0])
            yield f"sensor_faults.{unit}_end", f"{end[i]!r} s is not after its onset {on[i]!r} s"
    if scn.navigation.mode != "estimated":
        if f.any:
            unit = next(u for u in ("gyro", "star_tracker", "strain") if np.any(np.asarray(getattr(f, f"{u}_kind"))))
            yield f"sensor_faults.{unit}_kind", ("sensor faults need navigation.mode = \"estimated\" (the sensors feed "
                                                 "the estimators)")
        if scn.sensor_fdir.enabled:
            yield "sensor_fdir.enabled", "needs navigation.mode = \"estimated\" (it runs in the navigation step)"


@_rule("sim.t_final", "sim.dt_log", block=False)
def _last_sample_logged(scn, sizes):
    """`sim.dt_log` divides `sim.t_final` (the last sample is logged)."""
    s = scn.sim
    if s.t_final / s.dt_log <= MAX_STEP_COUNT and not _is_multiple(s.t_final, s.dt_log):
        yield "sim.dt_log", (f"must divide sim.t_final = {s.t_final!r} s so that the last sample is logged, "
                             f"got {s.dt_log!r} s")


@_rule("controller.kind", "controller.entry", "controller.options", block=False)
def _python_controller_entry(scn, sizes):
    """`controller.entry` is given exactly when `controller.kind = "python"`, as `package.module:Name` or the name
    of an entry point of the group `flexsat.controllers`; `controller.options` only with `kind = "python"`
    (docs/controllers.md). With `$FLEXSAT_UNTRUSTED` (`flexsat --untrusted`) `kind = "python"` is refused: it would
    import and run code named in the file (docs/security.md)."""
    c = scn.controller
    if c.kind == "python":
        from flexsat.errors import untrusted_mode, untrusted_refusal

        if untrusted_mode():
            yield "controller.kind", untrusted_refusal(f'"python" (controller.entry = {_short(c.entry)})')
            return
        if not c.entry:
            yield "controller.entry", ('is empty; kind "python" needs the controller to build, as '
                                       f'"package.module:Name" or an entry point of {CONTROLLER_ENTRY_POINT_GROUP}')
        elif not CONTROLLER_ENTRY_RE.match(c.entry):
            yield "controller.entry", (f'{_short(c.entry)} is neither "package.module:Name" nor an entry-point name '
                                       f"(letters, digits, _ . -)")
        return
    if c.entry:
        yield "controller.entry", (f'{_short(c.entry)} is given but controller.kind is {c.kind!r}; set kind = '
                                   '"python" or remove the entry')
    if len(c.options):
        yield "controller.options", (f"{len(c.options)} option(s) given but controller.kind is {c.kind!r}; options "
                                     'are for kind = "python" only')


@_rule("wheels.actuator", "sim.integrator", "wheels.R_a", "wheels.L_a", "wheels.tau_c", "sim.dt", block=False)
def _rk4_stable(scn, sizes):
    """With `dc_motor` and `rk4`, `sim.dt` is inside the RK4 stability limit 2.785 / (R_a/L_a + 1/tau_c) of the
    current pole (docs/deviations.md I3)."""
    w, s = scn.wheels, scn.sim
    if w.actuator == "dc_motor" and s.integrator == "rk4":
        lam = w.R_a / w.L_a + 1.0 / w.tau_c
        if s.dt * lam >= _RK4_REAL_LIMIT:
            yield "sim.dt", (f"{s.dt!r} s exceeds the RK4 stability limit {_RK4_REAL_LIMIT / lam:.4g} s of the "
                             f"dc_motor current pole R_a/L_a + 1/tau_c = {lam:.4g} 1/s (use dt = 1e-3 with dc_motor)")

@_rule("wheels.friction", "wheels.f_static", "wheels.f_coulomb", block=False)
def _stribeck_peak(scn, sizes):
    """With `wheels.friction = "stribeck"`, `wheels.f_static >= wheels.f_coulomb` (the breakaway peak is at least
    the Coulomb level)."""
    w = scn.wheels
    if w.friction == "stribeck" and w.f_static < w.f_coulomb:
        yield "wheels.f_static", (f"must be >= wheels.f_coulomb = {w.f_coulomb!r} N m for the stribeck model, "
                                  f"got {w.f_static!r} N m")


@_rule("wheels.w2Hat0_B", "wheels.axes")
def _imbalance_axes(scn, sizes):
    """Each non-zero row of `wheels.w2Hat0_B` is a unit vector perpendicular to its wheel's spin axis (column of
    `wheels.axes`), both to `flexsat.params.AXIS_NORM_TOL` (an all-zero row: Basilisk's default axis)."""
    W = np.asarray(scn.wheels.w2Hat0_B, dtype=float)
    G = np.asarray(scn.wheels.axes, dtype=float)
    for i in range(W.shape[0]):
        w = W[i]
        if not np.any(w):
            continue
        if abs(float(np.linalg.norm(w)) - 1.0) > AXIS_NORM_TOL:
            yield "wheels.w2Hat0_B", (f"row {i} (wheel {i}) has norm {float(np.linalg.norm(w)):.12g}, must be a unit "
                                      f"vector (tolerance {AXIS_NORM_TOL:g}) or all zero for the default axis")
        elif abs(float(w @ G[:, i])) > AXIS_NORM_TOL:
            yield "wheels.w2Hat0_B", (f"row {i} (wheel {i}) is not perpendicular to its spin axis (w2 . g = "
                                      f"{float(w @ G[:, i]):.3g}, tolerance {AXIS_NORM_TOL:g})")


@_rule("wheels.imbalance", "wheels.U_s", "wheels.U_d", "wheels.r_WB_B", "wheels.w2Hat0_B", "initial.theta_w",
       block=False)
def _imbalance_off(scn, sizes):
    """Non-zero `wheels.U_s`, `U_d`, `r_WB_B`, `w2Hat0_B` or `initial.theta_w` need `wheels.imbalance =
    "jitter_simple"` (they would be silently ignored)."""
    if scn.wheels.imbalance != "none":
        return
    for path, v in (("wheels.U_s", scn.wheels.U_s), ("wheels.U_d", scn.wheels.U_d), ("wheels.r_WB_B",
                    scn.wheels.r_WB_B), ("wheels.w2Hat0_B", scn.wheels.w2Hat0_B), ("initial.theta_w",
                    scn.initial.theta_w)):
        if np.any(np.asarray(v, dtype=float)):
            yield path, 'is non-zero but wheels.imbalance is "none"; set imbalance = "jitter_simple" or remove it'


@_rule("wheels.Omega_max", "sim.integrator", block=False)
def _speed_limit_rk4(scn, sizes):
    """A finite `wheels.Omega_max` needs `sim.integrator = "rk4"` (the limit is decided at the start of each RK4
    step, as Basilisk decides it once per update)."""
    if math.isfinite(scn.wheels.Omega_max) and scn.sim.integrator != "rk4":
        yield "wheels.Omega_max", "a finite speed limit needs sim.integrator = \"rk4\" (it is decided per RK4 step)"


@_rule("magnetorquers.axes", "magnetorquers.enabled")
def _rod_axes_unit(scn, sizes):
    """The columns of `magnetorquers.axes` are unit vectors (to `flexsat.params.AXIS_NORM_TOL`) when the rods are
    fitted."""
    if scn.magnetorquers.enabled:
        err = axes_norm_error(np.asarray(scn.magnetorquers.axes, dtype=float))
        if np.any(err > AXIS_NORM_TOL):
            j = int(np.argmax(err))
            yield "magnetorquers.axes", f"column {j + 1} is not a unit vector (| |a| - 1 | = {err[j]:.3g})"


@_rule("momentum.enabled", "magnetorquers.enabled", "environment.magnetic_field", block=False)
def _dumping_needs_rods(scn, sizes):
    """`momentum.enabled` needs `magnetorquers.enabled` and a magnetic field (`environment.magnetic_field` not
    "none")."""
    if scn.momentum.enabled:
        if not scn.magnetorquers.enabled:
            yield "momentum.enabled", "needs magnetorquers.enabled = true (the law commands the rods)"
        if scn.environment.magnetic_field == "none":
            yield "momentum.enabled", "needs environment.magnetic_field (the rods act against the field)"


@_rule("momentum.dt", "controller.dt_c", "momentum.enabled", block=False)
def _momentum_period(scn, sizes):
    """`momentum.dt` is an integer multiple of `controller.dt_c` when `momentum.enabled` (within
    `flexsat.params.MULTIPLE_RTOL`)."""
    a, b = scn.momentum.dt, scn.controller.dt_c
    if scn.momentum.enabled and a / b <= MAX_STEP_COUNT and not _is_multiple(a, b):
        yield "momentum.dt", f"must be an integer multiple of controller.dt_c = {b!r} s, got {a!r} s"


@_rule("environment.orbit.a", "environment.orbit.e", "environment.orbit.kind", "environment.R_ref",
       "environment.gravity_gradient", "environment.magnetic_field", block=False)
def _orbit_above_ground(scn, sizes):
    """With an environment torque on, the periapsis `a (1 - e)` of `environment.orbit` lies above
    `environment.R_ref`."""
    env, o = scn.environment, scn.environment.orbit
    if env.gravity_gradient or env.magnetic_field != "none":
        e = 0.0 if o.kind == "circular" else o.e
        if o.a * (1.0 - e) <= env.R_ref:
            yield "environment.orbit.a", (f"periapsis a (1 - e) = {o.a * (1.0 - e):.6g} m is not above "
                                          f"environment.R_ref = {env.R_ref:.6g} m")


def _igrf_range() -> tuple[float, float] | None:
    """``(first, last)`` decimal years of the IGRF coefficients that ``ppigrf`` evaluates (the header of its
    default ``.shc`` file), or ``None`` when ``ppigrf`` is not installed."""
    import importlib.util

    try:
        spec = importlib.util.find_spec("ppigrf")
    except (ImportError, ValueError):
        spec = None
    if spec is None:
        return None
    return _shc_range(str(Path(spec.origin).parent))


@functools.lru_cache(maxsize=4)
def _shc_range(folder: str) -> tuple[float, float]:
    import ppigrf.ppigrf as _pp

    with open(_pp.shc_fn, encoding="utf-8") as fh:
        for line in fh:
            if line.strip() and not line.lstrip().startswith("#"):
                tok = line.split()  # "1  13 27 2 1 1900.0 2030.0": degrees, number of epochs, ..., first, last
                return float(tok[-2]), float(tok[-1])
    raise OSError(f"{_pp.shc_fn}: no header line")  # pragma: no cover - a damaged installation


def _decimal_year(d) -> float:
    import datetime as _dt

    start = _dt.datetime(d.year, 1, 1)
    end = _dt.datetime(d.year + 1, 1, 1) if d.year < 9999 else _dt.datetime(d.year, 12, 31)
    return d.year + (d - start).total_seconds() / (end - start).total_seconds()


@_rule("environment.magnetic_field", "environment.igrf_epoch", block=False)
def _igrf_epoch(scn, sizes):
    """With `environment.magnetic_field = "igrf"`: the `ppigrf` package is installed (extra `flexsat[igrf]`) and
    `environment.igrf_epoch` is an ISO date (`2025-01-01`, or a date and time without a time zone) inside the
    years of its IGRF coefficients (1900 to 2030 for IGRF-14)."""
    env = scn.environment
    if env.magnetic_field != "igrf":
        return
    import datetime as _dt

    ep = env.igrf_epoch
    try:
        date = _dt.datetime.fromisoformat(ep.strip())
    except (ValueError, TypeError, AttributeError):
        yield "environment.igrf_epoch", f"{_short(ep)} is not an ISO date (write it as 2025-01-01)"
        date = None
    if date is not None and date.tzinfo is not None:
        yield "environment.igrf_epoch", f"{_short(ep)} has a time zone; give the date (UTC) without one"
        date = None
    rng = _igrf_range()
    if rng is None:
        yield "environment.magnetic_field", ("'igrf' needs the ppigrf package, which is not installed: pip install "
                                             "'flexsat[igrf]'")
        return
    if date is not None and not rng[0] <= _decimal_year(date) <= rng[1]:
        yield "environment.igrf_epoch", (f"{_short(ep)} is outside the years of the IGRF coefficients, {rng[0]:g} to "
                                         f"{rng[1]:g}")


@_rule("reference.kind", "reference.transition", "reference.shaper", "reference.shaper_modes",
       "spacecraft.modes.omega_f", "spacecraft.modes.zeta", block=False)
def _shaper_underdamped(scn, sizes):
    """A ZV/ZVD `reference.shaper` of a planned slew cancels the lowest `shaper_modes` nominal modes (0 = all):
    each of them is underdamped, `spacecraft.modes.zeta < 1` (the shaper's impulses are half a damped period
    apart; docs/guidance.md)."""
    r = scn.reference
    planned = r.kind == "slew" or (r.kind == "schedule" and r.transition == "slew")
    if r.shaper == "none" or not planned:
        return
    m = scn.spacecraft.modes
    w, z = np.asarray(m.omega_f, dtype=float).ravel(), np.asarray(m.zeta, dtype=float).ravel()
    if w.size != z.size:
        return
    order = np.argsort(w, kind="stable")
    k = w.size if r.shaper_modes == 0 else min(int(r.shaper_modes), w.size)
    for j in order[:k]:
        if not z[j] < 1.0:
            yield "spacecraft.modes.zeta", (f"mode {int(j)} has zeta = {float(z[j])!r} >= 1 (not underdamped): the "
                                            f"{r.shaper!r} shaper of reference.shaper cannot cancel it; set "
                                            "reference.shaper_modes to the underdamped modes below it or "
                                            'reference.shaper = "none"')
            return


def _rk4_amplification(z):
    """``|R(z)|`` of RK4, ``R(z) = 1 + z + z^2/2 + z^3/6 + z^4/24`` (stable where it is ``<= 1``)."""
    return np.abs(1.0 + z * (1.0 + z * (0.5 + z * (1.0 / 6.0 + z / 24.0))))


def _rk4_radius(direction: complex) -> float:
    """Largest ``r`` with ``|R(s e)| <= 1`` for every ``0 <= s <= r`` along the unit direction ``e``
    (2.785 on the negative real axis, 2.828 on the imaginary axis)."""
    s = np.linspace(0.0, 4.0, 801)[1:]
    bad = np.flatnonzero(_rk4_amplification(s * direction) > 1.0 + 1e-12)
    if bad.size == 0:  # pragma: no cover - every direction of the closed left half-plane leaves by 4
        return 4.0
    hi = float(s[bad[0]])
    lo = hi - 0.005
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _rk4_amplification(mid * direction) <= 1.0 + 1e-12 else (lo, mid)
    return lo


#: Beyond this many modes the flexible poles are estimated mode by mode (diagonal of the coupled modal
#: mass and damping), so that validation stays linear in the mode count.
_RK4_EXACT_MODES = 200


def _flexible_poles(scn) -> np.ndarray:
    """Poles of the truth plant's flexible modes with the piezo strain-rate loop closed (unsaturated).

    Eliminating the hub acceleration of ``J_b omega_dot + delta^T eta_ddot = 0`` from
    ``eta_ddot + (C + delta_p K_p) eta_dot + K eta + delta omega_dot = 0`` (:mod:`flexsat.dynamics.model`)
    gives the modal mass ``M_eta = I - delta J_b^-1 delta^T``; the poles are the eigenvalues of
    ``[[0, I], [-M_eta^-1 K, -M_eta^-1 (C + delta_p K_p)]]`` with the truth ``omega_f omega_f_scale`` and
    ``zeta zeta_scale``, ``J_b = inertia_scale J_s + delta_J - G diag(I_w) G^T`` and ``K_p`` of the loop the
    plant runs (``piezo`` if ``controller.piezo``). Above ``_RK4_EXACT_MODES`` modes: mode by mode.
    """
    u, md = scn.uncertainty, scn.spacecraft.modes
    w = np.asarray(md.omega_f, dtype=float) * np.asarray(u.omega_f_scale, dtype=float)
    z = np.asarray(md.zeta, dtype=float) * np.asarray(u.zeta_scale, dtype=float)
    n = w.shape[0]
    if n == 0:
        return np.zeros(0, dtype=complex)
    delta = np.asarray(md.delta, dtype=float).reshape(n, 3)
    delta_p = np.asarray(md.delta_p, dtype=float).reshape(n, 3)
    J_b = u.inertia_scale * np.asarray(scn.spacecraft.J_s, dtype=float) + np.asarray(u.delta_J, dtype=float) - _GIG(scn)
    p = scn.piezo
    if not scn.controller.piezo or p.mode == "off":
        K_p = np.zeros((3, n))
    elif p.mode == "strain_rate":
        K_p = p.k_p * delta_p.T
    else:  # paper_literal
        K_p = p.P_gain * delta.T
    D = np.linalg.solve(J_b, delta.T)  # J_b^-1 delta^T, (3, n)
    if n > _RK4_EXACT_MODES:
        m = 1.0 - np.einsum("kj,jk->k", delta, D)
        c = 2.0 * z * w + np.einsum("kj,jk->k", delta_p, K_p)
        disc = np.sqrt((c * c - 4.0 * m * w * w).astype(complex))
        return np.concatenate([(-c + disc) / (2.0 * m), (-c - disc) / (2.0 * m)])
    M_eta = np.eye(n) - delta @ D
    C = np.diag(2.0 * z * w) + delta_p @ K_p
    A = np.zeros((2 * n, 2 * n))
    A[:n, n:] = np.eye(n)
    A[n:, :n] = -np.linalg.solve(M_eta, np.diag(w * w))
    A[n:, n:] = -np.linalg.solve(M_eta, C)
    return np.linalg.eigvals(A)


@_rule("sim.integrator", "sim.dt", "spacecraft.modes.omega_f", "spacecraft.modes.zeta", "spacecraft.modes.delta",
       "spacecraft.modes.delta_p", "uncertainty.omega_f_scale", "uncertainty.zeta_scale", "uncertainty.inertia_scale",
       "uncertainty.delta_J", "spacecraft.J_s", "wheels.axes", "wheels.I_w", "piezo.mode", "piezo.k_p",
       "piezo.P_gain", "controller.piezo", block=False)
def _rk4_stable_modes(scn, sizes):
    """With `rk4`, `sim.dt` puts every pole of the truth flexible modes (`omega_f_scale`, `zeta_scale`, the hub
    coupling and the piezo strain-rate loop closed) inside the RK4 stability region: `|R(lambda dt)| <= 1`,
    `R(z) = 1 + z + z^2/2 + z^3/6 + z^4/24`, for `lambda dt` with its real part taken as `-|Re|`; on the real axis
    that is `|lambda| dt <= 2.785`, for a lightly damped mode `|lambda| dt <= 2.828`."""
    if scn.sim.integrator != "rk4":
        return
    dt = float(scn.sim.dt)
    lam = _flexible_poles(scn)
    if lam.size == 0:
        return
    zs = dt * (-np.abs(lam.real) + 1j * np.abs(lam.imag))
    unstable = _rk4_amplification(zs) > 1.0 + 1e-12
    if not np.any(unstable):
        return
    if not np.all(np.isfinite(lam)):
        yield "sim.dt", "the truth flexible-mode poles are not finite (extreme omega_f, zeta or coupling)"
        return
    k = int(np.argmax(np.where(unstable, np.abs(lam), -np.inf)))
    r = _rk4_radius(zs[k] / abs(zs[k]))
    kind = "real" if abs(lam[k].imag) <= 1e-12 * abs(lam[k]) else "oscillatory"
    yield "sim.dt", (f"{dt!r} s is outside the RK4 stability region for the fastest truth flexible-mode/piezo pole, "
                     f"{kind} |lambda| = {abs(lam[k]):.4g} 1/s (|lambda| dt = {abs(lam[k]) * dt:.4g}, the limit in "
                     f"its direction is {r:.4g}; 2.785 on the real axis, 2.828 on the imaginary one): use "
                     f"sim.dt <= {r / abs(lam[k]):.4g} s (and controller.dt_c a multiple of it) or check "
                     "uncertainty.omega_f_scale")


# ----------------------------------------------------------------------------- resource bounds

#: Copies of the log a run holds at its peak: the log matrix, the per-signal arrays, the written table.
LOG_COPIES = 3
#: Bytes per MPC step record (a Python record of eight fields, then a column entry of each).
MPC_RECORD_BYTES = 600

_BUDGET: contextvars.ContextVar[float] = contextvars.ContextVar("flexsat_memory_budget")


def _budget_origin() -> str:
    if os.environ.get(MEMORY_BUDGET_ENV, "").strip():
        return f"${MEMORY_BUDGET_ENV}"
    return f"{MEMORY_FRACTION:.0%} of {physical_memory() / 2**30:.3g} GiB physical memory; set ${MEMORY_BUDGET_ENV}"


def memory_estimate(scn: Scenario) -> dict[str, float]:
    """Estimated peak memory of one ``simulate`` run of ``scn``, bytes, by part (floats: never overflows).

    ``log``: ``LOG_COPIES * 8 * (t_final / dt_log + 1) * columns`` (the columns of
    :data:`flexsat.signals.SIM_SIGNALS` for ``n_modes`` and ``n_wheels``); ``mpc``: ``MPC_RECORD_BYTES`` per MPC
    step; ``qp``: the dense MPC matrices, ``8 (2 n_z N_p n_v N_u + (n_z N_p)^2 + 3 (n_v N_u)^2 + (4 n_v N_u + 1)
    n_v N_u)`` with ``n_z = 6`` for the hybrid (``controller.N_p``, ``N_u``) and ``n_z = 3`` for the baseline's
    kinematic MPC (``baseline.N_p``, ``N_u``), ``n_v = 3`` (the prediction matrix, the stacked weight, the
    Hessian and its factor, the constraint rows). Compare with :func:`memory_budget`.
    """
    from flexsat import signals

    nm = float(np.asarray(scn.spacecraft.modes.omega_f).shape[0])
    nw = float(np.asarray(scn.wheels.axes).shape[-1])
    dc = scn.wheels.actuator == "dc_motor"
    jit = scn.wheels.imbalance != "none"
    stb = scn.wheels.friction == "stribeck"
    cols = float(sum(signals.width(sg, 1, 1, dc) if sg.width in ("1", "3") else
                     {"modes": nm, "wheels": nw, "motor": nw if dc else 0.0, "jitter": nw if jit else 0.0,
                      "jitter3": 3.0 if jit else 0.0, "stribeck": nw if stb else 0.0}[sg.width]
                     for sg in signals.SIM_SIGNALS))
    t_final = float(scn.sim.t_final)
    out = {"log": LOG_COPIES * 8.0 * (t_final / float(scn.sim.dt_log) + 1.0) * cols, "mpc": 0.0, "qp": 0.0}
    kind = scn.controller.kind
    if kind in ("hybrid", "baseline"):
        sec, nz = (scn.controller, 6.0) if kind == "hybrid" else (scn.baseline, 3.0)
        Np, Nu, nv = float(sec.N_p), float(sec.N_u), 3.0
        out["mpc"] = MPC_RECORD_BYTES * (t_final / float(sec.t_s) + 1.0)
        out["qp"] = 8.0 * (2 * nz * Np * nv * Nu + (nz * Np) ** 2 + 3 * (nv * Nu) ** 2 + (4 * nv * Nu + 1) * nv * Nu)
    return out


@_rule("sim.t_final", "sim.dt", "sim.dt_log", "controller.dt_c")
def _step_counts(scn, sizes):
    """The step counts `sim.t_final / sim.dt`, `/ controller.dt_c` and `/ sim.dt_log` are finite and at most
    2^53 (exact integers in a float)."""
    s = scn.sim
    for of in ("sim.dt", "controller.dt_c", "sim.dt_log"):
        n = float(s.t_final) / float(_getattr_path(scn, of))
        if not n <= MAX_STEP_COUNT:
            yield "sim.t_final", (f"{s.t_final!r} s is {n:.3g} steps of {of} = {_getattr_path(scn, of)!r} s, more "
                                  f"than the 2^53 a step count can hold")
            return


@_rule("sim.t_final", "sim.dt_log", "controller.kind", "controller.N_p", "controller.N_u", "controller.t_s",
       "baseline.N_p", "baseline.N_u", "baseline.t_s", "spacecraft.modes.omega_f", "wheels.axes", "wheels.actuator")
def _memory_budget(scn, sizes):
    """The estimated memory of a run (the log of every signal for `sim.t_final / sim.dt_log` samples, the MPC
    records and the dense MPC matrices of `N_p`, `N_u`; `flexsat.config.memory_estimate`) is within the budget:
    `$FLEXSAT_MEMORY_BUDGET_GIB` GiB, else 25 % of the machine's physical memory."""
    est = memory_estimate(scn)
    total = est["log"] + est["mpc"] + est["qp"]
    budget = _BUDGET.get()
    if total <= budget:
        return
    sec = "controller" if scn.controller.kind == "hybrid" else "baseline"
    if est["qp"] >= est["log"] + est["mpc"]:
        c = _getattr_path(scn, sec)
        field, what = f"{sec}.N_p", f"the MPC matrices of N_p = {_short(c.N_p)}, N_u = {_short(c.N_u)}"
    elif est["mpc"] >= est["log"]:  # the records of the MPC steps, not the log, fill the budget
        t_s = _getattr_path(scn, sec).t_s
        field, what = "sim.t_final", (f"the records of {scn.sim.t_final / t_s + 1:.3g} MPC steps "
                                      f"(t_final = {scn.sim.t_final!r} s / {sec}.t_s = {t_s!r} s)")
    else:
        field, what = "sim.t_final", (f"the log of {scn.sim.t_final / scn.sim.dt_log + 1:.3g} samples "
                                      f"(t_final = {scn.sim.t_final!r} s / dt_log = {scn.sim.dt_log!r} s)")
    yield field, (f"the run would need about {gib(total)} of memory ({what}: {gib(max(est.values()))}), more "
                  f"than the budget of {gib(budget)} ({_budget_origin()})")


#: Environment variable of the work budget: the most RK4 steps (``sim.t_final / sim.dt``) one run may take.
WORK_BUDGET_ENV = "FLEXSAT_MAX_RK4_STEPS"
#: Default work budget, RK4 steps of one run: about 25 min at the 1.5 us a step that S2_dump takes on the
#: reference machine (one orbit, 5.7e6 steps, in 8.4 s; docs/momentum.md), 116 days simulated at dt = 0.01 s.
MAX_RK4_STEPS = 1e9
#: Measured cost of one RK4 step of the closed loop (S2_dump: DC motors, environment, MPC), s; for the message.
RK4_STEP_COST_S = 1.5e-6


def work_budget() -> float:
    """RK4 steps one run may take: ``$FLEXSAT_MAX_RK4_STEPS`` if set, else :data:`MAX_RK4_STEPS`
    (docs/deviations.md I25)."""
    env = os.environ.get(WORK_BUDGET_ENV, "").strip()
    if not env:
        return MAX_RK4_STEPS
    try:
        n = float(env)
    except ValueError:
        n = math.nan
    if not (math.isfinite(n) and n >= 1):
        raise ParameterError(WORK_BUDGET_ENV, f"expected a positive number of RK4 steps, got {env!r}")
    return n


@_rule("sim.t_final", "sim.dt")
def _work_budget(scn, sizes):
    """The run's work, `sim.t_final / sim.dt` RK4 steps (every controller update, MPC step and log sample comes
    with at least one), is at most the work budget: `$FLEXSAT_MAX_RK4_STEPS`, else 1e9 (about 25 min at the
    1.5 us a step of S2_dump; docs/deviations.md I25)."""
    n = float(scn.sim.t_final) / float(scn.sim.dt)
    budget = work_budget()
    if n > budget and n <= MAX_STEP_COUNT:  # (above 2^53 the step-count rule reports it)
        origin = f"${WORK_BUDGET_ENV}" if os.environ.get(WORK_BUDGET_ENV, "").strip() else (
            f"the default; set ${WORK_BUDGET_ENV} to allow more")
        hours = n * RK4_STEP_COST_S / 3600.0
        yield "sim.t_final", (f"{scn.sim.t_final!r} s is {n:.3g} RK4 steps of sim.dt = {scn.sim.dt!r} s (about "
                              f"{hours:.3g} h of computing at {RK4_STEP_COST_S * 1e6:.3g} us a step), more than the "
                              f"work budget of {budget:.3g} steps ({origin})")


# ----------------------------------------------------------------------------- built-ins

_BUILTIN_DIR = "scenarios"


def _builtin_files() -> dict[str, Any]:
    root = resources.files("flexsat") / _BUILTIN_DIR
    out = {}
    for entry in root.iterdir():
        if entry.name.endswith(".toml") and entry.is_file():
            out[entry.name[: -len(".toml")]] = entry
    return out


def _natural_key(name: str):
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", name)]


@functools.lru_cache(maxsize=1)
def _builtin_index() -> tuple[str, ...]:
    return tuple(sorted(_builtin_files(), key=_natural_key))


def builtin_names() -> list[str]:
    """Names of the built-in scenarios (``S0``, ``S1``, ...), in natural order."""
    return list(_builtin_index())


def _load_builtin_uncached(name: str, chain: tuple) -> Scenario:
    files = _builtin_files()
    if name not in files:
        names = builtin_names()
        raise ConfigError(
            f"unknown built-in scenario {name!r}{_suggest(name, names)}; available: {', '.join(names)}"
        )
    entry = files[name]
    src = f"builtin:{name}"
    return _from_dict(_parse_toml(entry.read_text(encoding="utf-8"), src), src, Path("."), chain)


@functools.lru_cache(maxsize=None)
def load_builtin(name: str) -> Scenario:
    """The built-in scenario ``name`` (scenarios/NAME.toml; docs/reproducing.md).

    Unknown names raise :class:`ConfigError` listing them.
    """
    return _load_builtin_uncached(name, (("builtin", name),))


def list_builtin() -> list[tuple[str, str]]:
    """``[(name, description), ...]`` of the built-in scenarios, in natural order."""
    return [(n, load_builtin(n).description) for n in builtin_names()]


def resolve_scenario(spec: str) -> Scenario:
    """A built-in name (exact match) or a path to a TOML file -> validated :class:`Scenario`."""
    if spec in builtin_names():
        return load_builtin(spec)
    p = Path(spec)
    if p.is_file():
        return load_scenario(p)
    names = builtin_names()
    raise ConfigError(
        f"{spec!r} is neither a built-in scenario ({', '.join(names)}) nor an existing file{_suggest(spec, names)}"
    )


# ----------------------------------------------------------------------------- the scripting API
def load(spec) -> Scenario:
    """A validated scenario from a built-in name (``"S2"``, see ``flexsat scenarios``) or a TOML path
    (``flexsat.load``).

    Raises :class:`ConfigError` (one line, with the nearest built-in names) for a name that is neither, and the
    errors of :func:`load_scenario` for a file that does not validate.
    """
    if isinstance(spec, Scenario):
        return spec
    if not isinstance(spec, (str, Path)):
        raise ConfigError(f"flexsat.load takes a built-in scenario name or a .toml path, got {_type_name(spec)}")
    return resolve_scenario(str(spec))


_PATH_RE = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*(?:\.[A-Za-z_][A-Za-z0-9_]*)*)((?:\[\s*-?\d+\s*(?:,\s*-?\d+\s*)*\])*)$")


def parse_field_path(path: str) -> tuple[str, tuple[int, ...]]:
    """``"spacecraft.modes.zeta[1]"`` -> ``("spacecraft.modes.zeta", (1,))``; ``"spacecraft.J_s[0][1]"`` and
    ``"spacecraft.J_s[0, 1]"`` -> ``(..., (0, 1))``. The dotted part must name a scenario field (a leaf of the
    schema, :data:`ARRAY_SHAPES` for arrays), the indices an element of an array field inside its declared number of
    dimensions (the bounds are checked against a scenario by :func:`scenario_with`).

    Raises :class:`ConfigError` naming the path (with the nearest field names for a misspelt one).
    """
    if not isinstance(path, str):
        raise ConfigError(f"a field path is a string like 'spacecraft.modes.zeta[1]', got {_type_name(path)}")
    m = _PATH_RE.match(path.strip())
    if not m:
        raise ConfigError(f"{path!r} is not a field path (dotted names with optional [i] indices, e.g. "
                          "'spacecraft.modes.zeta[1]')")
    dotted = m.group(1)
    idx = tuple(int(x) for x in re.findall(r"-?\d+", m.group(2) or ""))
    leaf = _LEAVES.get(dotted)
    if leaf is None:
        raise ConfigError(f"{dotted!r} is not a scenario field{_suggest(dotted, list(_LEAVES))}")
    if idx:
        if leaf.kind != "array":
            raise ConfigError(f"{path!r}: {dotted} is a {leaf.kind}, not an array, so it takes no index")
        if len(idx) > len(leaf.spec.shape):
            raise ConfigError(f"{path!r}: {dotted} has {len(leaf.spec.shape)} dimension(s), got {len(idx)} indices")
    return dotted, idx


def field_unit(path: str) -> str:
    """The unit declared for the scenario field ``path`` (``"spacecraft.modes.zeta[1]"`` -> ``"-"``)."""
    dotted, _ = parse_field_path(path)
    return _LEAVES[dotted].spec.unit


def _set_in(d: dict, dotted: str, idx: tuple[int, ...], value, path: str) -> None:
    keys = dotted.split(".")
    node = d
    for k in keys[:-1]:
        node = node[k]
    if not idx:
        node[keys[-1]] = np.asarray(value, dtype=float).tolist() if isinstance(value, np.ndarray) else value
        return
    arr = node[keys[-1]]
    for depth, i in enumerate(idx):
        if not isinstance(arr, list) or not -len(arr) <= i < len(arr):
            n = len(arr) if isinstance(arr, list) else 0
            raise ConfigError(f"{path!r}: index {i} is out of range (dimension {depth + 1} has {n} elements)")
        if depth == len(idx) - 1:
            arr[i] = np.asarray(value, dtype=float).tolist() if isinstance(value, np.ndarray) else value
        else:
            arr = arr[i]


def scenario_with(scn: Scenario, overrides: Mapping | None = None, /, **dotted) -> Scenario:
    """A validated copy of ``scn`` with fields changed by dotted path (``Scenario.with_``).

    ``overrides`` (a dict) and the keyword arguments map a field path (:func:`parse_field_path`: a scalar, an
    element ``"spacecraft.modes.zeta[1]"`` or a whole array) to its new value; keyword arguments need
    ``**{"a.b": v}`` for dotted names, or ``__`` for the dots (``sim__t_final=20``). The copy goes through the same
    checks as a scenario file (:func:`scenario_from_dict`): a bad value raises :class:`ScenarioErrors` naming the
    field, an unknown path :class:`ConfigError`.
    """
    changes = dict(overrides or {})
    changes.update({k.replace("__", "."): v for k, v in dotted.items()})
    d = scenario_to_dict(scn)
    for path, value in changes.items():
        name, idx = parse_field_path(path)
        _set_in(d, name, idx, value, path)
    return scenario_from_dict(d, source=f"{scn.name}.with_()")
