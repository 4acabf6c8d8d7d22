"""Frozen parameter dataclasses for a flexsat scenario, each field declared once with its facts.

Every field of a section is declared with :func:`param`: its default, unit, shape
(symbolic: ``("n_modes",)``, ``(3, "n_wheels")``), allowed range, description and
provenance tag ([P] paper, [P-fixed] paper corrected, [B] benchmark literature,
[C] chosen by the project, [D] derived). Enum choices come from the ``Literal``
annotation. The validator, the TOML schema and ``flexsat config dump`` of
:mod:`flexsat.config` and the page docs/parameters.md derive from these
declarations (:func:`param_spec`); rules that tie several fields together (SPD
inertia, ``M`` positive definite, axes spanning 3-D, timing multiples) are
explicit in :func:`flexsat.config.validate_scenario`. The tolerances of those
rules are the constants below, shared with the plant.

Arrays are stored as read-only ``numpy`` arrays of ``float64`` so that the
dataclasses are immutable in practice and hashable by identity. All validation
lives in :func:`flexsat.config.validate_scenario` (the TOML loaders call it;
programmatic users and campaigns call it themselves: this floor does not import
:mod:`flexsat.config`). Dataclass ``==`` cannot compare the array fields: use
:func:`flexsat.config.scenario_diff`.

Sign convention for the wheels (Basilisk, docs/conventions.md): a wheel motor torque
``u_s > 0`` spins the wheel up and pushes the hub by ``-u_s g``. The *body*
torque command of the controllers is ``u_c`` (3-vector); wheel commands are
``u_s,c = -G^+ u_c`` (:mod:`flexsat.control.allocation`).
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from typing import Literal

import numpy as np

__all__ = [
    "ParameterError",
    "ScenarioErrors",
    "Range",
    "ParamSpec",
    "param",
    "param_spec",
    "DIMENSIONS",
    "AXIS_NORM_TOL",
    "SYMMETRY_RTOL",
    "SPAN_SV_MIN",
    "QUATERNION_NORM_TOL",
    "MULTIPLE_RTOL",
    "MEMORY_BUDGET_ENV",
    "MEMORY_FRACTION",
    "MAX_STEP_COUNT",
    "memory_budget",
    "physical_memory",
    "gib",
    "integer_multiple",
    "axes_norm_error",
    "is_symmetric",
    "spans_3d",
    "FlexModes",
    "Spacecraft",
    "Piezo",
    "Wheels",
    "WheelLayout",
    "wheel_layout_axes",
    "wheel_momentum_capacity",
    "PYRAMID_ISOTROPIC_DEG",
    "Faults",
    "WheelFaults",
    "WHEEL_FAULT_KINDS",
    "Fdir",
    "Disturbance",
    "Uncertainty",
    "InitialState",
    "ControllerConfig",
    "BaselineConfig",
    "StandardConfig",
    "TuningConfig",
    "AnalysisConfig",
    "SimConfig",
    "OrbitParams",
    "Environment",
    "Magnetorquers",
    "MomentumManagement",
    "ReferenceConfig",
    "StarTrackerSensor",
    "GyroSensor",
    "TachometerSensor",
    "StrainSensor",
    "Sensors",
    "Navigation",
    "SensorFaults",
    "SENSOR_FAULT_KINDS",
    "SensorFdir",
    "Scenario",
    "OptionsTable",
    "CONTROLLER_ENTRY_RE",
    "CONTROLLER_ENTRY_POINT_GROUP",
    "J_S_PAPER",
    "DELTA_BENCHMARK",
    "DELTA_P_PAPER",
]


class ParameterError(ValueError):
    """A parameter is malformed or physically impossible.

    ``field`` is the dotted path of the offending parameter (for example
    ``"spacecraft.J_s"``), ``reason`` says what is wrong. ``str(err)`` is a
    one-line message suitable for a command-line user.
    """

    def __init__(self, field: str, reason: str):
        self.field = field
        self.reason = reason
        super().__init__(f"{field}: {reason}")

    def __reduce__(self):
        return (type(self), (self.field, self.reason), self.__dict__)


class ScenarioErrors(ParameterError):
    """Every problem found in one scenario (raised by :func:`flexsat.config.validate_scenario`).

    ``errors`` lists one :class:`ParameterError` per problem, in declaration order of the
    fields, then of the cross-field rules. ``field`` and ``reason`` are those of the first,
    so code written for a single :class:`ParameterError` keeps working. ``str(err)`` has one
    line ``field: reason`` per error; its first line is the first error.
    """

    def __init__(self, errors):
        errors = list(errors)
        if not errors:
            raise ValueError("ScenarioErrors needs at least one error")
        self.errors = errors
        ValueError.__init__(self, "\n".join(str(e) for e in errors))
        self.field = errors[0].field
        self.reason = errors[0].reason

    def __reduce__(self):
        return (type(self), (self.errors,), self.__dict__)


# --- tolerances shared by the validator and the plant ----------------------------------------------

#: A wheel spin axis g_i is a unit vector when ``| |g_i| - 1 | <= AXIS_NORM_TOL``.
AXIS_NORM_TOL = 1e-9
#: A matrix ``A`` is symmetric when ``max|A - A^T| <= SYMMETRY_RTOL * max(1, max|A|)``.
SYMMETRY_RTOL = 1e-10
#: The spin axes span 3-D when the smallest singular value of ``G`` is ``>= SPAN_SV_MIN``.
SPAN_SV_MIN = 1e-6
#: A quaternion initial attitude must have ``| |q| - 1 | <= QUATERNION_NORM_TOL``.
QUATERNION_NORM_TOL = 1e-6
#: ``a`` is an integer multiple ``k >= 1`` of ``b`` when ``|a/b - k| <= MULTIPLE_RTOL * k``.
MULTIPLE_RTOL = 1e-9


def integer_multiple(a: float, b: float) -> int | None:
    """``k >= 1`` with ``|a/b - k| <= MULTIPLE_RTOL k`` (``a`` is ``k`` steps of ``b``), else ``None``."""
    with np.errstate(all="ignore"):
        r = a / b
    if not math.isfinite(r):  # a huge quotient (t_final = 1e308): no finite count of steps
        return None
    k = round(r)
    return int(k) if k >= 1 and abs(r - k) <= MULTIPLE_RTOL * k else None


#: Environment variable that sets the memory budget of one run, in GiB (:func:`memory_budget`).
MEMORY_BUDGET_ENV = "FLEXSAT_MEMORY_BUDGET_GIB"
#: Default memory budget of one run: this fraction of the machine's physical memory.
MEMORY_FRACTION = 0.25
#: Step counts are floats in the timing checks: above 2**53 they are no longer exact integers.
MAX_STEP_COUNT = 2.0**53
#: Memory assumed where the physical memory cannot be read (``os.sysconf``), bytes.
_FALLBACK_MEMORY = 8 * 2**30


def physical_memory() -> float:
    """The machine's physical memory in bytes (``os.sysconf``; :data:`_FALLBACK_MEMORY` where unknown)."""
    try:
        return float(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (AttributeError, ValueError, OSError):  # pragma: no cover - not POSIX
        return float(_FALLBACK_MEMORY)


def memory_budget() -> float:
    """Bytes one run may use: ``$FLEXSAT_MEMORY_BUDGET_GIB`` GiB if set, else :data:`MEMORY_FRACTION` of the
    physical memory. ``flexsat.config.validate_scenario(scn, memory_budget_bytes=...)`` overrides it for one
    call."""
    env = os.environ.get(MEMORY_BUDGET_ENV, "").strip()
    if env:
        try:
            gib = float(env)
        except ValueError:
            gib = math.nan
        if not (math.isfinite(gib) and gib > 0):
            raise ParameterError(MEMORY_BUDGET_ENV, f"expected a positive number of GiB, got {env!r}")
        return gib * 2**30
    return MEMORY_FRACTION * physical_memory()


def gib(nbytes: float) -> str:
    """``"1.23 GiB"`` (a memory estimate in a message)."""
    return f"{nbytes / 2**30:.3g} GiB" if math.isfinite(nbytes) else "more than 1e308 bytes"


def axes_norm_error(G) -> np.ndarray:
    """``| |g_i| - 1 |`` per column of the ``(3, n)`` axes matrix ``G`` (compare with :data:`AXIS_NORM_TOL`)."""
    return np.abs(np.linalg.norm(np.asarray(G, dtype=float), axis=0) - 1.0)


def is_symmetric(A) -> bool:
    """``max|A - A^T| <= SYMMETRY_RTOL max(1, max|A|)`` (:data:`SYMMETRY_RTOL`)."""
    A = np.asarray(A, dtype=float)
    return float(np.max(np.abs(A - A.T))) <= SYMMETRY_RTOL * max(1.0, float(np.max(np.abs(A))))


def spans_3d(G) -> bool:
    """The columns of ``G`` span 3-D: smallest singular value ``>= SPAN_SV_MIN`` (:data:`SPAN_SV_MIN`)."""
    G = np.asarray(G, dtype=float)
    return G.shape[0] == 3 and G.shape[1] >= 3 and float(np.linalg.svd(G, compute_uv=False)[-1]) >= SPAN_SV_MIN


# --- field declarations --------------------------------------------------------------------------


@dataclass(frozen=True)
class Range:
    """Allowed values of a number (each entry of an array): ``lo < x`` or ``lo <= x``, likewise ``hi``.

    NaN is never allowed. ``inf`` is allowed only with ``allow_inf`` (and only where the range
    has no upper bound); otherwise every value must be finite.
    """

    lo: float = -math.inf
    hi: float = math.inf
    lo_open: bool = False
    hi_open: bool = False
    allow_inf: bool = False

    def contains(self, a):
        """Whether ``a`` lies in the range: a bool for a number, a boolean mask for an array."""
        if isinstance(a, (int, float)):
            return (a > self.lo if self.lo_open else a >= self.lo) and (a < self.hi if self.hi_open else a <= self.hi)
        a = np.asarray(a, dtype=float)
        ok = (a > self.lo) if self.lo_open else (a >= self.lo)
        ok &= (a < self.hi) if self.hi_open else (a <= self.hi)
        return ok

    def requirement(self) -> str:
        """``"must be > 0"``, ``"must be in [0, 1]"``, ``"must be 0"``: the phrase of a violation."""
        txt = str(self)
        return f"must be {'in ' if txt[0] in '[(' else ''}{txt}"

    def __str__(self) -> str:
        lo, hi = _num(self.lo), _num(self.hi)
        if self.lo == self.hi:
            txt = lo
        elif math.isinf(self.hi) and math.isinf(self.lo):
            txt = "any"
        elif math.isinf(self.hi):
            txt = f"{'>' if self.lo_open else '>='} {lo}"
        elif math.isinf(self.lo):
            txt = f"{'<' if self.hi_open else '<='} {hi}"
        else:
            txt = f"{'(' if self.lo_open else '['}{lo}, {hi}{')' if self.hi_open else ']'}"
        return f"{txt} or inf" if self.allow_inf else txt


def _num(x: float) -> str:
    return f"{x:g}"


def gt(x: float, *, allow_inf: bool = False) -> Range:
    """``> x``."""
    return Range(lo=x, lo_open=True, allow_inf=allow_inf)


def ge(x: float) -> Range:
    """``>= x``."""
    return Range(lo=x)


def between(lo: float, hi: float, *, lo_open: bool = False, hi_open: bool = False) -> Range:
    """``[lo, hi]`` with optionally open ends."""
    return Range(lo=lo, hi=hi, lo_open=lo_open, hi_open=hi_open)


_TAGS = ("P-fixed", "P", "B", "C", "D")


@dataclass(frozen=True)
class ParamSpec:
    """The facts of one parameter field (the ``"flexsat"`` entry of its dataclass field metadata).

    unit : SI unit, ``"-"`` when dimensionless.
    description : one or two sentences, user-facing (docs/parameters.md, ``flexsat config dump``).
    source : provenance, starting with a tag ``P``, ``P-fixed``, ``B``, ``C`` or ``D`` (e.g. ``"P Table 1, B"``).
    shape : ``()`` for a scalar; an array's shape with integers and the symbols of :data:`DIMENSIONS`.
    range : allowed values (:class:`Range`); ``None`` for booleans, strings and unrestricted numbers
        (which must still be finite).
    why : appended to a range violation, in parentheses.
    fill : the neutral value with which the TOML loaders may resize an inherited all-``fill`` array
        when ``n_modes`` or ``n_wheels`` changes (``None``: never resized, the file must give it).
    """

    unit: str
    description: str
    source: str
    shape: tuple = ()
    range: Range | None = None
    why: str = ""
    fill: float | None = None

    def __post_init__(self):
        tag = self.source.replace(",", " ").split()[0] if self.source else ""
        if tag not in _TAGS:
            raise ValueError(f"provenance {self.source!r} must start with one of {', '.join(_TAGS)}")
        for s in self.shape:
            if isinstance(s, str) and s not in DIMENSIONS:
                raise ValueError(f"unknown dimension symbol {s!r} (one of {', '.join(DIMENSIONS)})")


#: Symbolic array dimensions: symbol -> (defining field, axis of that field, what it counts).
#: ``n_attitude`` is 3 or 4 by ``initial.attitude_kind`` (set by :func:`flexsat.config.validate_scenario`).
DIMENSIONS: dict[str, tuple[str | None, int, str]] = {
    "n_modes": ("spacecraft.modes.omega_f", 0, "one entry per mode"),
    "n_wheels": ("wheels.axes", 1, "one column per wheel"),
    "n_attitude": (None, 0, "3, or 4 for a quaternion"),
    "n_rods": ("magnetorquers.axes", 1, "one column per magnetorquer rod"),
    "n_schedule": ("reference.times", 0, "one entry per schedule target"),
    "n_ref_attitude": (None, 0, "3, or 4 for a quaternion (reference.attitude_kind)"),
    "n_outages": ("sensors.star_tracker.outage_start", 0, "one entry per star-tracker outage window"),
}


def param(default, unit: str, description: str, source: str, *, shape: tuple = (), range: Range | None = None,
          why: str = "", fill: float | None = None):
    """A dataclass field whose metadata holds its :class:`ParamSpec`; arrays get a fresh copy of ``default``."""
    spec = ParamSpec(unit=unit, description=description, source=source, shape=tuple(shape), range=range, why=why,
                     fill=fill)
    md = {"flexsat": spec}
    if isinstance(default, Mapping):  # a table field (controller.options): a fresh read-only copy each
        table = dict(default)
        return field(default_factory=lambda: OptionsTable(table), metadata=md)
    if shape:
        value = tuple(default)
        return field(default_factory=lambda: np.array(value, dtype=float), metadata=md)
    return field(default=default, metadata=md)


def param_spec(cls_or_obj, name: str) -> ParamSpec | None:
    """The :class:`ParamSpec` of field ``name`` of a section dataclass (``None`` for sub-sections)."""
    for f in fields(cls_or_obj):
        if f.name == name:
            return f.metadata.get("flexsat")
    raise KeyError(name)


def _arr(x) -> np.ndarray:
    a = np.array(x, dtype=float, copy=True)
    a.setflags(write=False)
    return a


class _Section:
    """Base of the section dataclasses: array fields (``shape != ()``) become read-only float arrays."""

    def __post_init__(self):
        for f in fields(self):
            spec = f.metadata.get("flexsat")
            if spec is not None and spec.shape:
                object.__setattr__(self, f.name, _arr(getattr(self, f.name)))
            elif spec is not None and isinstance(getattr(self, f.name), Mapping):
                object.__setattr__(self, f.name, OptionsTable(getattr(self, f.name)))


#: The entry-point group a ``controller.entry`` without a colon names (``importlib.metadata``).
CONTROLLER_ENTRY_POINT_GROUP = "flexsat.controllers"
#: A ``controller.entry``: ``package.module:Name`` (``Name`` may be dotted, ``module:Class.build``) or the
#: name of an entry point of :data:`CONTROLLER_ENTRY_POINT_GROUP` (no colon).
CONTROLLER_ENTRY_RE = re.compile(r"^(?:[A-Za-z_]\w*(?:\.[A-Za-z_]\w*)*:[A-Za-z_]\w*(?:\.[A-Za-z_]\w*)*"
                                 r"|[A-Za-z0-9_][\w.\-]*)$")


class OptionsTable(Mapping):
    """A read-only mapping of TOML values: the keyword arguments of a ``controller.kind = "python"``
    controller (``controller.options``). Compares equal to a ``dict`` with the same items; pickles."""

    __slots__ = ("_d",)

    def __init__(self, data=()):
        self._d = dict(data)

    def __getitem__(self, key):
        return self._d[key]

    def __iter__(self):
        return iter(self._d)

    def __len__(self) -> int:
        return len(self._d)

    def __repr__(self) -> str:
        return f"OptionsTable({self._d!r})"

    def __reduce__(self):
        return (OptionsTable, (self._d,))


# --- reference data ------------------------------------------------------------------------------

#: Total spacecraft inertia incl. wheels, kg m^2 [P Table 1, B].
J_S_PAPER = ((350.0, 3.0, 4.0), (3.0, 270.0, 10.0), (4.0, 10.0, 190.0))
#: Rigid-elastic coupling, rows = modes, kg^1/2 m [P, B]; 4th row is the benchmark's 4th mode.
DELTA_BENCHMARK = (
    (6.45637, 1.27814, 2.15629),
    (-1.25819, 0.91756, -1.67264),
    (1.11687, 2.48901, -0.83674),
    (1.23637, -2.65810, -1.12530),
)
OMEGA_F_BENCHMARK = (0.7681, 1.1038, 1.8733, 2.5496)
ZETA_BENCHMARK = (0.0056, 0.0086, 0.0128, 0.0252)
#: Piezo influence matrix, rows = modes [P Table 1]; source of the values not found.
DELTA_P_PAPER = ((70.26, -4.23, 2.34), (4.80, 31.96, 1.24), (-1.05, 2.55, 29.84))

_GT0 = gt(0.0)
_GE0 = ge(0.0)


@dataclass(frozen=True)
class FlexModes(_Section):
    """Flexible appendage modes: ``eta_ddot + C eta_dot + K eta + delta omega_dot = -delta_p^T u_p``
    with ``C = diag(2 zeta_j omega_f,j)`` and ``K = diag(omega_f,j^2)`` (paper Eqs. 12-13)."""

    omega_f: np.ndarray = param(
        OMEGA_F_BENCHMARK[:3], "rad/s", "Natural frequencies Omega_j of the flexible modes; their number sets n_modes "
        "(benchmark 4th mode 2.5496).", "P, B", shape=("n_modes",), range=_GT0, why="natural frequencies")
    zeta: np.ndarray = param(
        ZETA_BENCHMARK[:3], "-", "Modal damping ratios xi_j (benchmark 4th mode 0.0252).", "B",
        shape=("n_modes",), range=_GE0, why="damping ratios")
    delta: np.ndarray = param(
        DELTA_BENCHMARK[:3], "kg^1/2 m", "Rigid-elastic coupling matrix, one row per mode (benchmark row 4: "
        "[1.23637, -2.6581, -1.1253]).", "P, B", shape=("n_modes", 3))
    delta_p: np.ndarray = param(
        DELTA_P_PAPER, "-", "Piezo influence matrix, one row per mode (origin of the paper's values not found).",
        "P Table 1", shape=("n_modes", 3))

    @property
    def n_modes(self) -> int:
        return int(self.omega_f.shape[0])

    @property
    def C(self) -> np.ndarray:
        """Modal damping ``diag(2 xi_j Omega_j)``, 1/s."""
        return np.diag(2.0 * self.zeta * self.omega_f)

    @property
    def K(self) -> np.ndarray:
        """Modal stiffness ``diag(Omega_j^2)``, 1/s^2."""
        return np.diag(self.omega_f**2)


@dataclass(frozen=True)
class Spacecraft(_Section):
    """Spacecraft mass properties: total inertia and flexible modes (nominal, the controller's model)."""

    J_s: np.ndarray = param(
        J_S_PAPER, "kg m^2", "Total inertia including the wheels' spin inertia (docs/conventions.md); symmetric "
        "positive definite; default eigenvalues 188.7, 271.1, 350.2.", "P Table 1, B", shape=(3, 3))
    modes: FlexModes = field(default_factory=FlexModes)


@dataclass(frozen=True)
class Piezo(_Section):
    """Piezoelectric strain-rate loop, run inside the plant as an analog loop (docs/deviations.md §12 #19)."""

    mode: Literal["strain_rate", "paper_literal", "off"] = param(
        "strain_rate", "-", "Piezo law: strain_rate = collocated u_p = k_p delta_p^T eta_dot; paper_literal = "
        "u_p = delta^T P eta_dot with P = P_gain I; off = no piezo input.", "P-fixed")
    k_p: float = param(5e-4, "-", "Strain-rate gain of the strain_rate law.", "C", range=_GE0)
    P_gain: float = param(0.3, "-", "The paper's gain P of the paper_literal law.", "P", range=_GE0)
    u_max: float = param(100.0, "-", "Saturation of each piezo input, paper units (not binding at the default "
                         "k_p).", "C", range=_GT0)


WheelLayout = Literal["custom", "pyramid", "orthogonal", "orthogonal_skew"]
#: Pyramid cant angle ``acos(1/sqrt 3)`` in degrees: four wheels with ``G G^T = (4/3) I`` (isotropic).
PYRAMID_ISOTROPIC_DEG = math.degrees(math.acos(1.0 / math.sqrt(3.0)))


def wheel_layout_axes(layout: str, pyramid_angle: float = PYRAMID_ISOTROPIC_DEG) -> np.ndarray:
    """Spin axes ``G`` (3 x n, unit columns to rounding) of a standard wheel layout.

    ``"orthogonal"``: ``I_3``. ``"orthogonal_skew"``: ``[I_3, (1, 1, 1)/sqrt 3]`` (the 4th wheel at
    54.74 deg from each axis). ``"pyramid"``: ``g_i = [sin b cos a_i, sin b sin a_i, cos b]`` with
    azimuths ``a_i = 0, 90, 180, 270`` deg about body z and cant angle ``b = pyramid_angle`` (deg) from
    body z (the convention of :func:`flexsat.control.allocation.pyramid_axes`).
    """
    if layout == "orthogonal":
        return np.eye(3)
    if layout == "orthogonal_skew":
        return np.hstack([np.eye(3), np.full((3, 1), 1.0 / math.sqrt(3.0))])
    if layout == "pyramid":
        s, c = math.sin(math.radians(pyramid_angle)), math.cos(math.radians(pyramid_angle))
        return np.array([[s, 0.0, -s, 0.0], [0.0, s, 0.0, -s], [c, c, c, c]])
    raise ValueError(f"no standard axes for wheel layout {layout!r} (custom gives them explicitly)")


@dataclass(frozen=True)
class Wheels(_Section):
    """Reaction wheels and their DC motors; columns of ``axes`` are the spin axes ``g_i`` (matrix ``G``).

    ``layout`` other than ``"custom"`` computes ``axes`` (:func:`wheel_layout_axes`): the TOML loaders fill
    them in; in Python write ``Wheels(layout="pyramid", axes=wheel_layout_axes("pyramid"))``.
    """

    layout: WheelLayout = param(
        "custom", "-", "Spin-axis layout: custom (axes as given), pyramid (4 wheels at azimuths 0, 90, 180, 270 "
        "deg about body z, cant pyramid_angle from z), orthogonal (3 wheels on x, y, z) or orthogonal_skew (x, y, "
        "z and a 4th along (1, 1, 1)/sqrt 3); anything but custom computes axes (docs/spacecraft.md).", "C")
    pyramid_angle: float = param(
        PYRAMID_ISOTROPIC_DEG, "deg", "Cant angle of each pyramid spin axis from the body z axis (layout = "
        "pyramid); the default acos(1/sqrt 3) gives G G^T = (4/3) I.", "C", range=between(0.0, 90.0, lo_open=True,
                                                                                         hi_open=True))
    axes: np.ndarray = param(
        np.eye(3).tolist(), "-", "Unit spin axes g_i as the columns of a (3, n_wheels) matrix (rows are the body "
        "x, y, z components); at least 3 wheels, spanning 3-D; their number sets n_wheels.",
        "P", shape=(3, "n_wheels"))
    I_w: np.ndarray = param(
        (10.0,) * 3, "kg m^2", "Axial spin inertia of each wheel (unrealistically large, 0.1 is an option: "
        "docs/deviations.md §12 #14).", "P", shape=("n_wheels",), range=_GT0, why="wheel spin inertia")
    actuator: Literal["ideal", "dc_motor"] = param(
        "dc_motor", "-", "Wheel actuator: ideal (torque in = torque out) or dc_motor (armature circuit with a "
        "current loop).", "C")
    tau_max: float = param(
        5.0, "N m", "Per-wheel motor torque command limit, applied by the controllers and clipped by the plant; "
        "inf = no limit (docs/deviations.md I2).", "P u_max = 5", range=gt(0.0, allow_inf=True))
    R_a: float = param(1.0, "Ohm", "Armature resistance.", "P", range=_GT0)
    L_a: float = param(5e-3, "H", "Armature inductance.", "C", range=_GT0)
    K_m: float = param(0.2, "N m/A", "Motor torque constant.", "P", range=_GT0)
    K_b: float = param(0.2, "V s/rad", "Back-EMF constant (= K_m; paper 5e-4, docs/deviations.md §12 #6).", "C",
                       range=_GE0)
    b: float = param(1.21e-3, "N m s/rad", "Viscous bearing friction on the wheel speed relative to the hub.", "P",
                     range=_GE0)
    e_max: float = param(28.0, "V", "Motor voltage limit.", "C", range=_GT0)
    tau_c: float = param(0.01, "s", "Time constant of the motor current loop.", "C", range=_GT0)
    b_hat: float = param(1.21e-3, "N m s/rad", "Friction coefficient the current loop compensates (= b).", "C",
                         range=_GE0)
    Omega_max: float = param(
        math.inf, "rad/s", "Wheel speed limit (Basilisk RW Omega_max): at |Omega| >= Omega_max a motor command that "
        "would spin the wheel further up is zeroed, decided at the start of each RK4 step; inf = no limit "
        "(typical 300 to 700 rad/s).", "B Basilisk reactionWheelStateEffector", range=gt(0.0, allow_inf=True))
    friction: Literal["none", "coulomb", "stribeck"] = param(
        "none", "-", "Bearing friction of Basilisk's RW model: none; coulomb = f_coulomb sign(Omega) + b Omega; "
        "stribeck = sqrt(2e) (f_static - f_coulomb) exp(-x^2/2) x/sqrt(2) + f_coulomb tanh(10 Omega/beta_static) + "
        "b Omega with x = Omega/beta_static while a wheel spins up from rest, the coulomb law once it slows down "
        "(Basilisk's per-wheel flag, docs/model.md §2.9); both ramp linearly to 0 for |Omega| < omega_limit_cycle. "
        "With friction "
        "the ideal actuator also feels the viscous b.", "B Basilisk reactionWheelStateEffector")
    f_coulomb: float = param(0.0, "N m", "Coulomb friction torque (typical 0.005 to 0.05).", "B", range=_GE0)
    f_static: float = param(0.0, "N m", "Static (breakaway) friction peak of the stribeck model, >= f_coulomb.",
                            "B", range=_GE0)
    beta_static: float = param(1.0, "rad/s", "Stribeck velocity (width of the static-friction peak).", "B",
                               range=_GT0)
    omega_limit_cycle: float = param(1e-4, "rad/s", "Half-width of the linear friction ramp through Omega = 0 "
                                     "(Basilisk omegaLimitCycle; avoids a discontinuity at rest).", "B",
                                     range=_GT0)
    imbalance: Literal["none", "jitter_simple"] = param(
        "none", "-", "Wheel imbalance (jitter) of Basilisk's RWModel JitterSimple: none, or jitter_simple = the "
        "static imbalance force F = U_s Omega^2 w2 and the torque r_WB_B x F + U_d Omega^2 w2 on the hub (an "
        "external torque, counted by the ledger; hub translation is not modelled), w2 = cos(theta) w2Hat0_B + "
        "sin(theta) g x w2Hat0_B turning with the wheel angle theta (theta_dot = Omega, one more state per "
        "wheel; docs/momentum.md).", "B Basilisk reactionWheelStateEffector")
    U_s: np.ndarray = param(
        (0.0,) * 3, "kg m", "Static imbalance of each wheel (imbalance = jitter_simple; typical 1e-6 to 1e-4, "
        "Basilisk's Honeywell HR16: 4.8e-6).", "B Basilisk reactionWheelStateEffector", shape=("n_wheels",),
        range=_GE0, why="an imbalance magnitude", fill=0.0)
    U_d: np.ndarray = param(
        (0.0,) * 3, "kg m^2", "Dynamic imbalance of each wheel (imbalance = jitter_simple; typical 1e-7 to 1e-5, "
        "Basilisk's Honeywell HR16: 1.54e-6).", "B Basilisk reactionWheelStateEffector", shape=("n_wheels",),
        range=_GE0, why="an imbalance magnitude", fill=0.0)
    r_WB_B: np.ndarray = param(
        ((0.0,) * 3,) * 3, "m", "Position of each wheel's centre relative to the body origin B, one row (x, y, z "
        "in B) per wheel; it arms the static-imbalance force (imbalance = jitter_simple).",
        "B Basilisk reactionWheelStateEffector", shape=("n_wheels", 3), fill=0.0)
    w2Hat0_B: np.ndarray = param(
        ((0.0,) * 3,) * 3, "-", "Wheel-frame axis w2 at theta = 0 of each wheel, one row per wheel: a unit vector "
        "perpendicular to the wheel's spin axis g; an all-zero row takes Basilisk's rwFactory choice "
        "w2 = g x e_x / |g x e_x| (g x e_y if |g x e_x| < 0.01).", "B Basilisk simIncludeRW",
        shape=("n_wheels", 3), fill=0.0)

    @property
    def n_wheels(self) -> int:
        return int(self.axes.shape[1])


@dataclass(frozen=True)
class Faults(_Section):
    """Actuator faults after onset: body torque ``u = E_f u_c + u_bar`` (paper Eq. 27, docs/deviations.md §12 #16)."""

    effectiveness: np.ndarray = param(
        (1.0,) * 3, "-", "Effectiveness e_i of each wheel (fraction of the command delivered; S2: 0.6, 0.5, 0.4).",
        "P Eq. 27", shape=("n_wheels",), range=between(0.0, 1.0), why="fraction of the command delivered", fill=1.0)
    bias: np.ndarray = param(
        (0.0,) * 3, "N m", "Additive torque u_bar_i of each wheel, in body-torque sign for the wheel's own axis; "
        "|u_bar_i| < wheels.tau_max.", "C", shape=("n_wheels",), fill=0.0)
    onset: float = param(0.0, "s", "Fault onset time t_f.", "C", range=_GE0)


#: ``wheel_faults.kind`` codes (docs/fdir.md): one per wheel, a number so that a campaign can draw it (``choice``).
WHEEL_FAULT_KINDS = {0: "none", 1: "loss_of_effectiveness", 2: "dead", 3: "runaway", 4: "stuck", 5: "friction_rise",
                     6: "dropout", 7: "tachometer"}


@dataclass(frozen=True)
class WheelFaults(_Section):
    """Per-wheel faults of the truth plant, each wheel with its own kind and window ``[onset, end)``
    (docs/fdir.md §1). Beside :class:`Faults` (the paper's one-onset model, unchanged); all ``none`` by default:
    the plant then compiles nothing of it."""

    kind: np.ndarray = param(
        (0.0,) * 3, "-", "Fault kind of each wheel: 0 none, 1 loss of effectiveness (motor torque times "
        "effectiveness), 2 dead (no motor torque), 3 runaway (uncommanded motor torque runaway_torque), 4 stuck "
        "(seized bearing: friction up to seize_torque), 5 friction rising at friction_rate, 6 intermittent dropout "
        "(dead for dropout_duty of every dropout_period), 7 tachometer bias (the plant is healthy, the measured speed is off).", "C",
        shape=("n_wheels",), range=between(0.0, 7.0), fill=0.0)
    onset: np.ndarray = param((0.0,) * 3, "s", "Onset of each wheel's fault.", "C", shape=("n_wheels",),
                              range=_GE0, fill=0.0)
    end: np.ndarray = param((math.inf,) * 3, "s", "End of each wheel's fault (inf: permanent; an "
                            "intermittent fault's last window).", "C", shape=("n_wheels",), range=Range(lo=0.0, allow_inf=True),
                            fill=math.inf)
    effectiveness: np.ndarray = param((0.0,) * 3, "-", "Remaining fraction of the motor torque (kind 1).", "C",
                                      shape=("n_wheels",), range=between(0.0, 1.0), fill=0.0)
    runaway_torque: np.ndarray = param((0.0,) * 3, "N m", "Uncommanded motor torque of a runaway (kind 3), signed, "
                                       "clipped to wheels.tau_max; it stops when the wheel is commanded off.", "C",
                                       shape=("n_wheels",), fill=0.0)
    seize_torque: np.ndarray = param((10.0,) * 3, "N m", "Friction limit of a seized bearing (kind 4; above "
                                     "wheels.tau_max, the motor cannot turn it): "
                                     "-seize_torque sat(Omega / seize_omega).", "C", shape=("n_wheels",), range=_GE0,
                                     fill=10.0)
    seize_omega: float = param(1.0, "rad/s", "Speed half-width of the seized bearing's friction ramp (kind 4).", "C",
                               range=_GT0)
    friction_rate: np.ndarray = param((0.01,) * 3, "N m/s", "Growth of the bearing's Coulomb friction after onset "
                                      "(kind 5), ramped over |Omega| < 1 rad/s.", "C", shape=("n_wheels",),
                                      range=_GE0, fill=0.01)
    dropout_period: float = param(2.0, "s", "Period of an intermittent dropout (kind 6).", "C", range=_GT0)
    dropout_duty: float = param(0.5, "-", "Fraction of each dropout period the wheel is dead (kind 6), from the "
                                "period's start.", "C", range=between(0.0, 1.0, lo_open=True))
    tach_bias: np.ndarray = param((1.0,) * 3, "rad/s", "Bias of the tachometer's speed (kind 7).", "C",
                                  shape=("n_wheels",), fill=1.0)

    @property
    def any(self) -> bool:
        """Whether any wheel has a fault."""
        return bool(np.any(np.asarray(self.kind) != 0.0))


@dataclass(frozen=True)
class Fdir(_Section):
    """Wheel fault detection, isolation and recovery, flight software (docs/fdir.md §2, §3): per-wheel torque
    residuals from the commands, the tachometers and the gyro, a two-sided CUSUM per wheel, isolation of the
    wheel whose test fires, then that wheel commanded off and the command re-allocated on the others."""

    enabled: bool = param(False, "-", "Run the FDIR step in the loop (off: bit-identical to a run without it).", "C")
    false_alarms_per_hour: float = param(
        1e-3, "1/h", "Design false-alarm rate of the whole wheel set (sets the CUSUM threshold h through Siegmund's "
        "ARL approximation for Gaussian residuals of std sigma_residual).", "C", range=_GT0)
    sigma_residual: float = param(0.02, "N m", "Standard deviation of a wheel's torque residual in health "
                                  "(tachometer noise over dt_c, current-loop and friction model errors).", "C",
                                  range=_GT0)
    min_fault: float = param(0.2, "N m", "Smallest torque error the test is tuned for (CUSUM drift k = min_fault / "
                             "(2 sigma_residual)).", "C", range=_GT0)
    reconfigure: bool = param(True, "-", "After isolation: command the wheel off and re-allocate over the others "
                              "(false: detect and isolate only).", "C")
    effectiveness_window: float = param(5.0, "s", "Forgetting time of each wheel's effectiveness estimate (least "
                                        "squares of measured on expected motor torque, docs/fdir.md §2).", "C",
                                        range=_GT0)
    effectiveness_gate: float = param(0.1, "N m", "Smallest expected motor torque the effectiveness estimate "
                                      "uses (smaller commands carry too little of the wheel's gain).", "C",
                                      range=_GT0)
    min_effectiveness: float = param(0.0, "-", "Isolate a wheel whose estimated effectiveness falls below this "
                                     "(after half a window of samples; 0: never, the CUSUM alone isolates).", "C",
                                     range=between(0.0, 1.0))


@dataclass(frozen=True)
class Disturbance(_Section):
    """External body torque ``d(t)``; ``eq78`` is paper Eq. 78:
    ``d = A_d [cos(w0 t + ph) + 1; cos(w0 t + ph) + sin(w0 t + ph); sin(w0 t + ph) + 1]``."""

    kind: Literal["none", "constant", "eq78"] = param(
        "none", "-", "Disturbance model: none, constant (d = constant) or eq78 (paper Eq. 78).", "P Eq. 78")
    amplitude: float = param(0.1, "N m", "Amplitude A_d of eq78 (paper 2, see docs/deviations.md §13 #2; 0.1 is "
                             "torque-feasible).", "C", range=_GE0)
    omega0: float = param(0.0011, "rad/s", "Orbital rate w0 of eq78.", "P", range=_GE0)
    phase: float = param(0.0, "rad", "Phase ph of eq78.", "C")
    constant: np.ndarray = param((0.0,) * 3, "N m", "Body torque for kind = constant.", "C", shape=(3,))


@dataclass(frozen=True)
class Uncertainty(_Section):
    """Truth-model uncertainty: ``J_true = inertia_scale J_s + delta_J``; modes scaled by the two factors.

    The controller never sees these; :meth:`Scenario.truth_spacecraft` applies them for the plant.
    """

    inertia_scale: float = param(1.0, "-", "Scale s of the truth inertia J_true = s J_s + delta_J (S1 to S4: 1.3; "
                                 "0.7 as a check).", "C", range=_GT0)
    delta_J: np.ndarray = param(((0.0,) * 3,) * 3, "kg m^2", "Symmetric additive perturbation of the truth "
                                "inertia.", "C", shape=(3, 3))
    omega_f_scale: np.ndarray = param(
        (1.0,) * 3, "-", "Factors on the truth modal frequencies (lets campaigns disperse the plant's modes while "
        "the controller keeps the nominal ones).", "C", shape=("n_modes",), range=_GT0, fill=1.0)
    zeta_scale: np.ndarray = param((1.0,) * 3, "-", "Factors on the truth modal damping ratios.", "C",
                                   shape=("n_modes",), range=_GE0, fill=1.0)


AttitudeKind = Literal["mrp", "quaternion", "euler321_deg"]


@dataclass(frozen=True)
class InitialState(_Section):
    """Initial conditions of the plant (docs/deviations.md R5)."""

    attitude_kind: AttitudeKind = param(
        "euler321_deg", "-", "How attitude is given: mrp (3), quaternion (4, scalar first, unit norm) or "
        "euler321_deg ((phi, theta, psi) in degrees).", "C")
    attitude: np.ndarray = param(
        (30.0, -20.0, 25.0), "by attitude_kind", "Initial attitude of B relative to N (default sigma(0) = "
        "[0.148594, -0.056586, 0.130156]).", "C", shape=("n_attitude",))
    omega_BN_B: np.ndarray = param((0.0,) * 3, "rad/s", "Initial body rate.", "C", shape=(3,))
    eta: np.ndarray = param((0.0,) * 3, "kg^1/2 m", "Initial modal coordinates.", "C", shape=("n_modes",), fill=0.0)
    eta_dot: np.ndarray = param((0.0,) * 3, "kg^1/2 m/s", "Initial modal rates.", "C", shape=("n_modes",),
                                fill=0.0)
    Omega: np.ndarray = param((0.0,) * 3, "rad/s", "Initial wheel speeds relative to the hub.", "C",
                              shape=("n_wheels",), fill=0.0)
    i_a: np.ndarray = param((0.0,) * 3, "A", "Initial armature currents (dc_motor).", "C", shape=("n_wheels",),
                            fill=0.0)
    theta_w: np.ndarray = param((0.0,) * 3, "rad", "Initial wheel angles theta (wheels.imbalance = jitter_simple; "
                                "Basilisk starts them at 0).", "B", shape=("n_wheels",), fill=0.0)

    @property
    def sigma_BN(self) -> np.ndarray:
        """Initial MRP with ``|sigma| <= 1`` regardless of how it was given."""
        from flexsat import attitude as att

        a = np.asarray(self.attitude, dtype=float)
        if self.attitude_kind == "mrp":
            s, _ = att.mrp_switch(a)
            return s
        if self.attitude_kind == "quaternion":
            return att.quat_to_mrp(a)
        phi, th, psi = np.deg2rad(a)
        return att.euler321_to_mrp(phi, th, psi)


_HURWITZ = "the error dynamics e'' + K_edot e' + K_e e must be Hurwitz"


@dataclass(frozen=True)
class ControllerConfig(_Section):
    """Hybrid FBL + Lyapunov MPC + cascade ESO settings (docs/deviations.md §12 #8 to #17, I6, I7)."""

    kind: Literal["hybrid", "baseline", "none", "python", "pd", "lqr"] = param(
        "hybrid", "-", "Controller: hybrid (FBL + LMPC + ESO), python (your own: controller.entry, "
        "docs/controllers.md), baseline (the ref[17]-style reconstruction, "
        "[baseline]), pd (MRP PD/PID with reference feed-forward, Basilisk mrpFeedback's law, [standard]), "
        "lqr (LQR on the flexible linear model, damps the modes through the wheels, [standard]) or none (zero "
        "command).", "C")
    variant: Literal["robust", "paper"] = param(
        "robust", "-", "Hybrid design: robust (authority-aware: the MPC regulates a braking-distance-shaped error "
        "and plans from the realised virtual input, docs/deviations.md) or paper (the paper-literal LMPC; the "
        "shipped paper scenarios S0..S4 select it).", "C")
    authority_margin: float = param(
        0.25, "-", "robust variant: fraction of the nominal torque authority the braking profile assumes "
        "(braking from the rate sqrt(2 a_i theta_i), a_i = margin tau_i (M^-1)_ii); 0.25 covers an "
        "effectiveness down to 0.4 with +30 % inertia with a 20 % reserve.", "C",
        range=between(0.0, 1.0, lo_open=True), why="fraction of the nominal wheel torque")
    t_s: float = param(0.1, "s", "MPC sample time; an integer multiple of dt_c.", "C", range=_GT0)
    dt_c: float = param(0.01, "s", "Inner FBL/ESO period; an integer multiple of sim.dt.", "C", range=_GT0)
    N_p: int = param(10, "-", "Prediction horizon (paper N_p = N_u).", "P, C", range=ge(1))
    N_u: int = param(10, "-", "Control horizon, 1 <= N_u <= N_p.", "P, C", range=ge(1))
    Q: np.ndarray = param((1500.0,) * 6, "-", "Diagonal state weight on z = [e; e_dot].", "P", shape=(6,),
                          range=_GE0, why="state weights")
    R: np.ndarray = param((10.0,) * 3, "-", "Diagonal weight on the move dv.", "P", shape=(3,), range=_GT0,
                          why="input-rate weights; keeps the QP Hessian positive definite")
    K_e: float = param(1.0, "-", "Auxiliary-law gain on e.", "P", range=_GT0, why=_HURWITZ)
    K_edot: float = param(7.0, "-", "Auxiliary-law gain on e_dot.", "P", range=_GT0, why=_HURWITZ)
    du_max: float = param(1.0, "N m", "Torque-rate limit per t_s.", "C", range=_GT0)
    discretization: Literal["zoh", "euler"] = param(
        "zoh", "-", "Prediction model: zoh (exact) or euler (paper Eq. 67).", "P-fixed")
    lyapunov: bool = param(True, "-", "Include the Lyapunov contraction row.", "P-fixed")
    eps_L: float = param(0.0, "-", "Margin of the Lyapunov row.", "C", range=_GE0)
    rate_rows: bool = param(True, "-", "Include the torque-rate rows.", "C")
    qp_backend: Literal["active_set", "daqp", "quadprog"] = param(
        "active_set", "-", "QP solver: active_set (flexsat's own), daqp or quadprog.", "C")
    eso: bool = param(True, "-", "Run the cascade ESO.", "P")
    beta: np.ndarray = param(
        (2.0, 0.12589254117941673, 60.0, 113.30328706147506), "-", "ESO gains: per-layer bandwidths 1 and 30 "
        "rad/s (flexsat.control.eso.bandwidth_gains(1, 30)); the paper's 10, 50, 50, 50 are unstable with the S2 "
        "faults (docs/deviations.md I7).", "C", shape=(4,), range=_GT0, why="ESO gains")
    alpha_fal: np.ndarray = param((0.1, 0.1), "-", "fal exponents of the two ESO layers.", "P", shape=(2,),
                                  range=between(0.0, 1.0, lo_open=True), why="fal exponents")
    delta_fal: np.ndarray = param((0.1, 0.1), "-", "fal linear-zone widths of the two ESO layers.", "P",
                                  shape=(2,), range=_GT0, why="fal linear-zone widths")
    b0: float = param(1.0, "-", "ESO input gain (paper 0.001, docs/deviations.md §12 #17).", "C", range=_GT0,
                      why="ESO input gain")
    piezo: bool = param(True, "-", "Run the piezo loop.", "C")
    alpha_output: float = param(
        0.0, "-", "Output y = sigma + alpha h_w; only 0 is supported (docs/deviations.md §12 #9).", "P-fixed",
        range=between(0.0, 0.0),
        why="y = sigma + alpha h_w has relative degree 1 for alpha != 0 (h_w_dot = -u) with unstable zero "
        "dynamics, so the feedback linearisation does not apply; not supported")
    entry: str = param(
        "", "-", "The controller of kind python: \"package.module:Name\" (imported) or the name of an entry point of "
        "the group flexsat.controllers; Name.from_scenario(scenario, **options) builds it if Name has that "
        "method, else Name(scenario, **options) (docs/controllers.md). Empty for the other kinds.", "C")
    options: dict = param({}, "-", "Keyword arguments of the kind-python controller (a table of TOML values, "
                          "[controller.options]); empty for the other kinds.", "C")


@dataclass(frozen=True)
class BaselineConfig(_Section):
    """ref[17]-style baseline (reconstruction): kinematic MPC + fixed-time SMC (docs/deviations.md R9, I8).

    The defaults are flexsat's *competent* reconstruction; the literal design of the specification is
    :func:`flexsat.control.baseline_smc.spec_literal_baseline` (the values "literal" below).
    """

    Q_o: np.ndarray = param((1.0,) * 3, "-", "Diagonal weight of the kinematic MPC on sigma (literal: the same).",
                            "C", shape=(3,), range=_GE0)
    R_o: np.ndarray = param(
        (0.1,) * 3, "-", "Diagonal weight on the move dw of w = sigma_dot; larger only slows the final approach "
        "(literal: the same).", "C", shape=(3,), range=_GT0)
    omega_max: float = param(0.05, "rad/s", "Body-rate limit of the outer loop.", "C", range=_GT0)
    k1: float = param(0.5, "-", "SMC gain k1.", "C", range=_GT0)
    k2: float = param(0.5, "-", "SMC gain k2.", "C", range=_GT0)
    a: float = param(0.5, "-", "Fixed-time SMC exponent a.", "C", range=between(0.0, 1.0, lo_open=True, hi_open=True),
                     why="fixed-time SMC exponent")
    b_exp: float = param(1.5, "-", "Fixed-time SMC exponent b.", "C", range=gt(1.0), why="fixed-time SMC exponent")
    k3: float = param(0.5, "N m", "SMC switching gain k3.", "C", range=_GE0)
    eps: float = param(0.01, "-", "SMC parameter eps.", "C", range=_GT0)
    tau_filter: float = param(0.5, "s", "Low-pass time constant of omega_d_dot (rate_hold = zoh_filter only).", "C",
                              range=_GT0)
    t_s: float = param(0.5, "s", "Outer (kinematic MPC) sample time; an integer multiple of controller.dt_c "
                       "(literal 0.1).", "C", range=_GT0)
    N_p: int = param(50, "-", "Prediction horizon of the kinematic MPC (literal 10).", "C", range=ge(1))
    N_u: int = param(50, "-", "Control horizon of the kinematic MPC, 1 <= N_u <= N_p (literal 10).", "C",
                     range=ge(1))
    accel_margin: float = param(
        0.25, "-", "Fraction of the nominal per-wheel torque tau_max the outer loop may plan to spend on "
        "accelerating the nominal rigid inertia J_b, bounding |omega_d,k - omega_d,k-1| <= alpha_max t_s; 0.25 "
        "covers an effectiveness down to 0.4 with +30 % inertia with a 20 % reserve (literal 0 = no acceleration "
        "rows).", "C", range=between(0.0, 1.0), why="fraction of the nominal wheel torque; 0 = no acceleration rows")
    phi_bl: float = param(
        1e-3, "rad/s", "Half-width of the linear boundary layer of sig^a(s) (s phi_bl^(a-1) for |s| < phi_bl; "
        "removes the chattering of |s|^a at 0; literal 0).", "C", range=_GE0)
    rate_hold: Literal["foh", "zoh_filter"] = param(
        "foh", "-", "How omega_d is applied between outer samples: foh ramps it with the exact feedforward "
        "(omega_d,k - omega_d,k-1) / t_s; zoh_filter holds it and low-pass filters the difference quotient "
        "(literal).", "C")


@dataclass(frozen=True)
class StandardConfig(_Section):
    """The standard controllers ``controller.kind = "pd"`` and ``"lqr"`` (flexsat.control.standard, docs/analysis.md).

    Their gains are derived from the nominal spacecraft by the rules of ``[tuning]`` unless ``tuning.mode =
    "manual"``, when the values written here are used as they are.
    """

    K: np.ndarray = param((4.0,) * 3, "N m", "pd: MRP proportional gain per body axis (torque per unit MRP "
                          "error; Basilisk mrpFeedback's K, one per axis).", "C", shape=(3,), range=_GT0,
                          why="proportional gains")
    P: np.ndarray = param((40.0,) * 3, "N m s", "pd: rate gain per body axis (Basilisk mrpFeedback's [P], "
                          "diagonal).", "C", shape=(3,), range=_GT0, why="rate gains")
    K_i: float = param(0.0, "1/s", "pd: integral gain (0: PD). The integral term is -K_i z with "
                       "z = int K sigma_BR dt (per axis), each entry of K_i z clipped to +-integral_limit.", "C",
                       range=_GE0)
    integral_limit: float = param(0.1, "N m", "pd: clip of each entry of the integral torque K_i z.", "C",
                                  range=_GE0)
    q_sigma: float = param(1.0, "-", "lqr: weight on the MRP error sigma_BR (per unit MRP squared, after the "
                           "scaling of docs/analysis.md).", "C", range=_GT0)
    q_omega: float = param(1.0, "-", "lqr: weight on the rate error omega_BR_B (scaled).", "C", range=_GE0)
    q_modes: float = param(1.0, "-", "lqr: weight on the modal energy 1/2 (eta_dot^2 + omega_f^2 eta^2) "
                           "(scaled); larger damps the modes harder through the wheels.", "C", range=_GE0)
    r_torque: float = param(1.0, "-", "lqr: weight on the body torque (scaled by the torque authority).", "C",
                            range=_GT0)
    allocation: Literal["scale", "clip"] = param(
        "scale", "-", "Saturation-aware allocation: scale (the whole torque scaled down until every wheel is "
        "within tau_max: the direction is kept) or clip (each wheel clipped on its own).", "C")


@dataclass(frozen=True)
class TuningConfig(_Section):
    """Controller tuning derived from the nominal spacecraft (flexsat.control.tuning, docs/analysis.md)."""

    mode: Literal["auto", "spacecraft", "manual"] = param(
        "auto", "-", "auto: the standard controllers (pd, lqr) derive their gains from the spacecraft and the "
        "hybrid keeps its [controller] values; spacecraft: every built-in controller derives them (the hybrid's "
        "MPC weights, auxiliary gains, ESO bandwidths, torque-rate limit too); manual: every value as written. "
        "`flexsat tune SCENARIO` prints the derived section.", "C")
    bandwidth: float = param(0.0, "rad/s", "Wanted closed-loop rigid-body bandwidth; 0: the largest the "
                             "separation and authority rules allow.", "C", range=_GE0)
    mode_separation: float = param(5.0, "-", "Separation rule: bandwidth <= omega_f1 / mode_separation "
                                   "(omega_f1 the first flexible mode).", "C", range=gt(1.0),
                                   why="the bandwidth must stay below the first mode")
    slew_deg: float = param(40.0, "deg", "Slew the authority rule sizes the gains for: the cruise rate of a "
                            "saturated slew of this angle can be braked with half the torque authority.", "C",
                            range=_GT0)
    damping: float = param(0.9, "-", "Rigid-body closed-loop damping ratio.", "C", range=between(0.1, 2.0))
    modal_damping: float = param(0.05, "-", "lqr: modal damping ratio aimed at (sets q_modes).", "C",
                                 range=between(0.0, 1.0, lo_open=True))


@dataclass(frozen=True)
class AnalysisConfig(_Section):
    """Stability-margin rules of `flexsat analyze` (docs/analysis.md); each loop broken at one channel."""

    gain_margin_db: float = param(6.0, "dB", "Smallest rigid-body gain margin.", "C", range=_GE0)
    phase_margin_deg: float = param(30.0, "deg", "Smallest rigid-body phase margin.", "C", range=_GE0)
    mode_gain_margin_db: float = param(6.0, "dB", "Smallest gain margin of a gain-stabilised flexible mode "
                                       "(the loop gain at the mode below -this).", "C", range=_GE0)
    mode_policy: Literal["gain", "gain_or_phase"] = param(
        "gain_or_phase", "-", "gain: every mode must be gain-stabilised; gain_or_phase: a mode whose loop gain "
        "exceeds 1 passes when the loop stays stable there with the rigid-body phase margin (phase-stabilised).",
        "C")
    omega_max: float = param(0.0, "rad/s", "Upper end of the frequency grid; 0: the Nyquist frequency of "
                             "controller.dt_c.", "C", range=_GE0)


@dataclass(frozen=True)
class SimConfig(_Section):
    """Simulation settings (docs/deviations.md R10, I3)."""

    t_final: float = param(100.0, "s", "Duration; an integer multiple of controller.dt_c and of dt_log.", "C",
                           range=_GT0)
    dt: float = param(1e-3, "s", "Plant RK4 step (1e-3 with dc_motor, 1e-2 is enough with ideal); RK4 must be "
                      "stable on the dc_motor current pole.", "C", range=_GT0)
    integrator: Literal["rk4", "solve_ivp"] = param(
        "rk4", "-", "Plant integrator: rk4 (fixed step) or solve_ivp (LSODA with held inputs).", "C")
    dt_log: float = param(0.01, "s", "Logging period; an integer multiple of dt (and of controller.dt_c when "
                          "longer) that divides t_final.", "C", range=_GT0)


_REF_ATT = "by attitude_kind"


@dataclass(frozen=True)
class ReferenceConfig(_Section):
    """Commanded attitude ``sigma_RN(t)``, ``omega_RN``, ``omega_RN_dot`` the controller tracks (docs/guidance.md);
    ``regulate`` is ``sigma_RN = 0``, the paper's regulation to the origin."""

    kind: Literal["regulate", "inertial", "schedule", "spin", "nadir", "hill", "slew"] = param(
        "regulate", "-", "Reference: regulate (sigma_RN = 0), inertial (fixed target), schedule (targets at times), "
        "spin (constant omega_RN_N from target), nadir or hill (on the circular orbit of environment.orbit), slew (planned rest-to-rest "
        "eigen-axis slew from the initial attitude to target).", "C")
    attitude_kind: AttitudeKind = param(
        "euler321_deg", "-", "How target and targets are given: mrp (3), quaternion (4, scalar first, unit norm) or "
        "euler321_deg ((phi, theta, psi) in degrees) of R relative to N.", "C")
    target: np.ndarray = param(
        (0.0, 0.0, 0.0), _REF_ATT, "Target attitude of R relative to N (inertial, slew; the attitude at t = 0 of "
        "spin).", "C", shape=("n_ref_attitude",))
    times: np.ndarray = param(
        (0.0,), "s", "Schedule: the time each target is commanded from (strictly increasing); their number sets "
        "n_schedule.", "C", shape=("n_schedule",), range=_GE0)
    targets: np.ndarray = param(
        ((0.0, 0.0, 0.0),), _REF_ATT, "Schedule: one target attitude per row, commanded from times[i].", "C",
        shape=("n_schedule", "n_ref_attitude"))
    transition: Literal["slew", "step"] = param(
        "slew", "-", "Schedule: fly each change of target as a planned rest-to-rest slew starting at times[i] "
        "(it must end before times[i+1]), or as a step of sigma_RN.", "C")
    omega_RN_N: np.ndarray = param((0.0,) * 3, "rad/s", "Spin: constant angular velocity of R relative to N, in N.",
                                   "C", shape=(3,))
    t_start: float = param(0.0, "s", "Slew: time the planned slew starts (the initial attitude is held before).",
                           "C", range=_GE0)
    profile: Literal["versine", "jerk_limited"] = param(
        "jerk_limited", "-", "Slew acceleration pulse: versine (alpha_max sin^2, smooth jerk) or jerk_limited "
        "(trapezoidal acceleration with linear ramps of ramp_fraction of each pulse).", "C")
    ramp_fraction: float = param(0.25, "-", "jerk_limited: fraction of each acceleration pulse spent on each "
                                 "ramp (0.5 = triangle).", "C", range=between(0.0, 0.5, lo_open=True))
    shaper: Literal["none", "zv", "zvd"] = param(
        "none", "-", "Input shaper convolved with the slew acceleration for the nominal flexible modes: none, zv "
        "or zvd (robust to modal-frequency error).", "C")
    shaper_modes: int = param(0, "-", "Number of lowest nominal modes the shaper cancels (0 = all).", "C",
                              range=ge(0))
    authority_margin: float = param(
        0.25, "-", "Fraction of the nominal per-wheel torque box the planned feed-forward may use; 0.25 leaves "
        "the feedback 20 % of the delivered box with effectiveness 0.4 and +30 % inertia, unknown to the planner.",
        "C", range=between(0.0, 1.0, lo_open=True))
    rate_limit: float = param(0.05, "rad/s", "Slew: largest planned body rate about the eigen-axis.", "C",
                              range=gt(0.0, allow_inf=True))
    momentum_margin: float = param(0.7, "-", "Slew: fraction of the wheels' momentum capacity min_i I_w,i "
                                   "Omega_max (wheels section; no limit while Omega_max = inf) the planned momentum "
                                   "may use (0.7 covers +30 % inertia).", "C", range=between(0.0, 1.0, lo_open=True))


@dataclass(frozen=True)
class StarTrackerSensor(_Section):
    """Star tracker (truth side, flexsat.navigation.sensors): attitude of the sensor frame S with noise across
    and about its boresight (S z axis), sampled at ``rate`` and delivered ``latency`` later."""

    sigma_cross: float = param(5.0, "arcsec", "Noise across the boresight (1 sigma, each of the two axes).",
                               "B docs/navigation.md", range=_GT0)
    sigma_about: float = param(40.0, "arcsec", "Noise about the boresight (1 sigma).", "B docs/navigation.md",
                               range=_GT0)
    rate: float = param(4.0, "Hz", "Update rate; 1/rate an integer multiple of the gyro period.", "B", range=_GT0)
    latency: float = param(0.0, "s", "Delay from the sample to its delivery; an integer multiple of "
                           "controller.dt_c below 1/rate.", "C", range=_GE0)
    mounting_euler321_deg: np.ndarray = param(
        (0.0,) * 3, "deg", "Mounting of S in B as 3-2-1 Euler angles (phi, theta, psi) of C_SB; zero = boresight "
        "along body z.", "C", shape=(3,))
    outage_start: np.ndarray = param((), "s", "Start times of outage windows (no sample taken in [start, end)); "
                                     "their number sets n_outages.", "C", shape=("n_outages",), range=_GE0)
    outage_end: np.ndarray = param((), "s", "End times of the outage windows, each after its start.", "C",
                                   shape=("n_outages",), range=_GE0)


@dataclass(frozen=True)
class GyroSensor(_Section):
    """Rate gyro (integrating; truth side): angle and rate random walk, Gauss-Markov bias instability, constant
    bias, scale factor, misalignment, quantisation (flexsat.navigation.sensors)."""

    rate: float = param(100.0, "Hz", "Output rate; 1/rate an integer multiple of controller.dt_c.", "B",
                        range=_GT0)
    arw: float = param(0.005, "deg/sqrt(h)", "Angle random walk N (Allan deviation N / sqrt(tau)).",
                       "B docs/navigation.md", range=_GT0)
    rrw: float = param(0.0, "deg/h^(3/2)", "Rate random walk K (Allan deviation K sqrt(tau / 3)).", "C",
                       range=_GE0)
    bias_instability: float = param(0.01, "deg/h", "Bias instability: 1-sigma of a first-order Gauss-Markov "
                                    "bias.", "B docs/navigation.md", range=_GE0)
    correlation_time: float = param(300.0, "s", "Correlation time of the Gauss-Markov bias.", "C", range=_GT0)
    bias: np.ndarray = param((0.0,) * 3, "deg/h", "Constant bias per axis.", "C", shape=(3,))
    scale_factor: np.ndarray = param((0.0,) * 3, "-", "Scale-factor error per axis (fraction).", "C", shape=(3,))
    misalignment: np.ndarray = param(((0.0,) * 3,) * 3, "rad", "Misalignment matrix added to I + diag(scale_factor) "
                                     "(zero diagonal by convention).", "C", shape=(3, 3))
    quantization: float = param(0.0, "arcsec", "Angle-increment quantum (0 = none).", "C", range=_GE0)


@dataclass(frozen=True)
class TachometerSensor(_Section):
    """Wheel tachometers (truth side): wheel speed relative to the hub with noise and quantisation."""

    sigma: float = param(0.01, "rad/s", "Speed noise (1 sigma).", "B", range=_GE0)
    quantization: float = param(0.0, "rad/s", "Speed quantum (0 = none).", "C", range=_GE0)


@dataclass(frozen=True)
class StrainSensor(_Section):
    """Piezo strain sensors (truth side): y = delta_p^T eta + noise, one per piezo patch."""

    sigma: float = param(1e-3, "kg^1/2 m", "Noise on each delta_p^T eta (1 sigma; about 1 % of the S2 modal peak "
                         "0.1).", "C", range=_GT0)


@dataclass(frozen=True)
class Sensors(_Section):
    """Sensor suite: ideal (the controller's measurement is the truth state) or modelled (the sensors below are
    sampled from the truth state; noise streams from seed, docs/navigation.md)."""

    kind: Literal["ideal", "modelled"] = param("ideal", "-", "ideal = no sensor models (today's behaviour); "
                                               "modelled = sample the sensors below.", "C")
    seed: int = param(0, "-", "Seed of the sensor noise streams (one child SeedSequence per sensor).", "C",
                      range=ge(0))
    star_tracker: StarTrackerSensor = field(default_factory=StarTrackerSensor)
    gyro: GyroSensor = field(default_factory=GyroSensor)
    tachometer: TachometerSensor = field(default_factory=TachometerSensor)
    strain: StrainSensor = field(default_factory=StrainSensor)


@dataclass(frozen=True)
class Navigation(_Section):
    """Navigation (flight software): feed the controller the truth or the estimates of a multiplicative EKF
    (attitude, rate, gyro bias) and a modal Kalman filter (eta, eta_dot) (docs/navigation.md)."""

    mode: Literal["truth", "estimated"] = param("truth", "-", "truth = the controller sees the truth state "
                                                "(today's behaviour); estimated = it sees the estimates (needs "
                                                "sensors.kind = modelled).", "C")
    bias_sigma0: float = param(1.0, "deg/h", "Initial 1-sigma of the MEKF gyro-bias estimate (initial estimate "
                               "zero).", "C", range=_GT0)
    torque_sigma: float = param(0.5, "N m", "Modal observer: 1-sigma of the white body-torque uncertainty per "
                                "axis, held over a period (the fast part: gyroscopic terms the linear model omits, "
                                "torque steps).", "C", range=_GE0)
    torque_mismatch_sigma: float = param(
        1.0, "N m", "Modal observer: stationary 1-sigma per axis of the first-order Gauss-Markov body-torque "
        "mismatch d (effective minus commanded torque: faults, inertia error, disturbances) the filter estimates "
        "as 3 more states; 0 = no mismatch state (docs/navigation.md).", "C", range=_GE0)
    torque_mismatch_tau: float = param(10.0, "s", "Modal observer: correlation time of the torque mismatch d "
                                       "(its rate of change q = 2 sigma^2 / tau; defaults: docs/navigation.md).",
                                       "C", range=_GT0)
    modal_sigma: float = param(1e-3, "kg^1/2 m/s^(3/2)", "Modal observer: white acceleration noise on each "
                               "eta_dot.", "C", range=_GT0)
    eta_sigma0: float = param(0.05, "kg^1/2 m", "Modal observer: initial 1-sigma of eta and eta_dot (initial "
                              "estimate zero).", "C", range=_GT0)
    rpe_window: float = param(1.0, "s", "Window of the relative performance error (RPE).", "C", range=_GT0)


#: ``sensor_faults`` kind codes per sensor (docs/fdir.md §6): numbers, so that a campaign can draw them (``choice``).
SENSOR_FAULT_KINDS = {"gyro": {0: "none", 1: "dead", 2: "bias_jump", 3: "stuck"},
                      "star_tracker": {0: "none", 1: "frozen", 2: "blinded"},
                      "strain": {0: "none", 1: "dead"}}


@dataclass(frozen=True)
class SensorFaults(_Section):
    """Sensor faults on the truth side (flexsat.navigation.sensor_faults; docs/fdir.md §6): each gyro axis, the
    star tracker and each strain channel with its own kind and window ``[onset, end)``. All ``none`` by default:
    the sensors then compile nothing of it. Needs ``navigation.mode = "estimated"`` (the sensors are sampled only
    for the estimators)."""

    gyro_kind: np.ndarray = param((0.0,) * 3, "-", "Fault of each gyro axis: 0 none, 1 dead (the axis outputs "
                                  "0), 2 bias jump (gyro_bias_jump added), 3 stuck (the axis repeats its output at "
                                  "the onset).", "C", shape=(3,), range=between(0.0, 3.0))
    gyro_onset: np.ndarray = param((0.0,) * 3, "s", "Onset of each gyro axis's fault.", "C", shape=(3,), range=_GE0)
    gyro_end: np.ndarray = param((math.inf,) * 3, "s", "End of each gyro axis's fault (inf: permanent).", "C",
                                 shape=(3,), range=Range(lo=0.0, allow_inf=True))
    gyro_bias_jump: np.ndarray = param((0.05,) * 3, "deg/s", "Bias added to each gyro axis from its onset "
                                       "(gyro_kind 2), signed.", "C", shape=(3,))
    star_tracker_kind: float = param(0.0, "-", "Fault of the star tracker: 0 none, 1 frozen (it repeats its sample "
                                     "of the onset, flagged valid), 2 blinded (no valid output, as an outage).", "C",
                                     range=between(0.0, 2.0))
    star_tracker_onset: float = param(1.0, "s", "Onset of the star tracker's fault (after t = 0, where the MEKF "
                                      "takes its first sample).", "C", range=_GT0)
    star_tracker_end: float = param(math.inf, "s", "End of the star tracker's fault (inf: permanent).", "C",
                                    range=Range(lo=0.0, allow_inf=True))
    strain_kind: np.ndarray = param((0.0,) * 3, "-", "Fault of each strain channel: 0 none, 1 dead (the channel "
                                    "outputs 0).", "C", shape=(3,), range=between(0.0, 1.0))
    strain_onset: np.ndarray = param((0.0,) * 3, "s", "Onset of each strain channel's fault.", "C", shape=(3,),
                                     range=_GE0)
    strain_end: np.ndarray = param((math.inf,) * 3, "s", "End of each strain channel's fault (inf: permanent).",
                                   "C", shape=(3,), range=Range(lo=0.0, allow_inf=True))

    @property
    def any(self) -> bool:
        """Whether any sensor has a fault."""
        return bool(np.any(np.asarray(self.gyro_kind) != 0.0) or self.star_tracker_kind != 0.0
                    or np.any(np.asarray(self.strain_kind) != 0.0))


@dataclass(frozen=True)
class SensorFdir(_Section):
    """Sensor fault detection, isolation and recovery, flight software inside the navigation step
    (flexsat.navigation.sensor_fdir; docs/fdir.md §6): a variance (stale-output) test per gyro axis and strain
    channel, a stale test of the star tracker, a gyro-against-star-tracker increment test per axis, a timeout
    of the star tracker; the isolated unit is excluded from the estimators."""

    enabled: bool = param(False, "-", "Run the sensor FDIR in the navigation step (off: bit-identical to a run "
                          "without it; needs navigation.mode = estimated).", "C")
    false_alarms_per_hour: float = param(1e-3, "1/h", "Design false-alarm rate of all the sensor tests together "
                                         "(split equally over the ten tests; each test's threshold is the "
                                         "chi-square quantile of its per-evaluation share).", "C", range=_GT0)
    stale_window: float = param(0.1, "s", "Length of a block of the variance (stale-output) tests of the gyro "
                                "axes and the strain channels; at least 3 samples.", "C", range=_GT0)
    increment_window: int = param(32, "-", "Star-tracker samples in the moving window of the gyro-against-star-"
                                  "tracker increment test (its mean-shift statistic).", "C", range=between(1.0, 64.0))
    star_tracker_timeout: float = param(1.0, "s", "Time without a valid star-tracker sample after which the "
                                        "star tracker is declared unavailable (blinded; an outage reads the "
                                        "same).", "C", range=_GT0)
    rate_model_sigma: float = param(2e-3, "rad/s^(3/2)", "Random walk of the rate-model error of an excluded gyro "
                                    "axis (the momentum-exchange rate prediction: inertia error, flexible and "
                                    "external torques), the process noise of that axis's MEKF bias state.", "C",
                                    range=_GT0)
    recover: bool = param(True, "-", "Exclude an isolated sensor from the estimators (false: detect and isolate "
                          "only).", "C")


@dataclass(frozen=True)
class OrbitParams(_Section):
    """The run's orbit, two-body from minimal elements (flexsat.environment.orbit; docs/momentum.md): the one
    statement of the orbit that the environment torques and the nadir / hill reference frames (docs/guidance.md;
    circular, argument of latitude argp_deg + f0_deg) both read."""

    kind: Literal["circular", "keplerian"] = param(
        "circular", "-", "circular (e forced to 0; argp_deg + f0_deg is the argument of latitude) or keplerian.",
        "C")
    mu: float = param(3.986004418e14, "m^3/s^2", "Gravitational parameter of the Earth.", "B", range=_GT0)
    a: float = param(6878137.0, "m", "Semi-major axis (default: 500 km altitude, period 5677 s).", "B", range=_GT0)
    e: float = param(0.0, "-", "Eccentricity (keplerian only).", "C", range=between(0.0, 1.0, hi_open=True),
                     why="closed orbits only")
    i_deg: float = param(97.4, "deg", "Inclination (97.4: sun-synchronous at 500 km).", "B")
    raan_deg: float = param(0.0, "deg", "Right ascension of the ascending node.", "C")
    argp_deg: float = param(0.0, "deg", "Argument of periapsis.", "C")
    f0_deg: float = param(0.0, "deg", "True anomaly at t = 0.", "C")


@dataclass(frozen=True)
class Environment(_Section):
    """Orbit environment torques of the truth plant: gravity gradient, geomagnetic field, residual dipole
    (flexsat.environment; docs/momentum.md). All off by default; the disturbance section (Eq. 78) is independent."""

    gravity_gradient: bool = param(False, "-", "Apply T = 3 mu/|r|^5 (r_B x J r_B) with the truth inertia.", "B")
    magnetic_field: Literal["none", "centred_dipole", "tilted_dipole", "igrf"] = param(
        "none", "-", "Geomagnetic field: none, centred_dipole (g10 only), tilted_dipole (g10, g11, h11; Basilisk "
        "magneticFieldCenteredDipole) or igrf (ppigrf, extra flexsat[igrf]; tabulated every igrf_dt).", "B")
    g10: float = param(-30926.00e-9, "T", "Gauss coefficient g10 (Basilisk's Earth value).", "B")
    g11: float = param(-2318.00e-9, "T", "Gauss coefficient g11 (tilted_dipole).", "B")
    h11: float = param(5817.00e-9, "T", "Gauss coefficient h11 (tilted_dipole).", "B")
    R_ref: float = param(6371.2e3, "m", "Reference radius of the dipole coefficients.", "B", range=_GT0)
    theta0: float = param(0.0, "rad", "Angle of the Earth-fixed x axis from N's x axis at t = 0 (Greenwich "
                          "sidereal angle).", "C")
    omega_E: float = param(7.2921159e-5, "rad/s", "Earth rotation rate about N's z axis (uniform rotation, no "
                           "precession or nutation).", "B", range=_GE0)
    igrf_epoch: str = param("2025-01-01", "-", "Date of the IGRF coefficients (ISO format).", "C")
    igrf_dt: float = param(10.0, "s", "Time step of the IGRF table along the orbit (linear interpolation).", "C",
                           range=_GT0)
    residual_dipole: np.ndarray = param((0.0,) * 3, "A m^2", "Residual magnetic dipole of the spacecraft in B "
                                        "(typical 0.1 to 1).", "B", shape=(3,))
    orbit: OrbitParams = field(default_factory=OrbitParams)


@dataclass(frozen=True)
class Magnetorquers(_Section):
    """Magnetic torque rods of the truth plant: body dipole m = A m_rods, torque m x B_B (Basilisk MtbEffector)."""

    enabled: bool = param(False, "-", "Fit the rods (their commands come from the momentum section).", "C")
    axes: np.ndarray = param(np.eye(3).tolist(), "-", "Unit rod axes as the columns of a (3, n_rods) matrix; "
                             "their number sets n_rods.", "C", shape=(3, "n_rods"))
    m_max: np.ndarray = param((50.0,) * 3, "A m^2", "Dipole limit of each rod (typical 10 to 100 for a few "
                              "hundred kg).", "B", shape=("n_rods",), range=_GT0, why="rod dipole limits")


@dataclass(frozen=True)
class MomentumManagement(_Section):
    """Flight-software wheel momentum dumping beside the attitude controller (flexsat.control.momentum):
    cross-product law m = k (dh x B) / |B|^2, dh = G (I_w Omega) - h_target, mapped to the rods and clipped."""

    enabled: bool = param(False, "-", "Run the dumping law (needs magnetorquers.enabled and a magnetic field).",
                          "C")
    gain: float = param(5e-3, "1/s", "Gain k: the dumping torque is -k dh_perp (the part of dh across B).", "C",
                        range=_GT0)
    h_target: np.ndarray = param((0.0,) * 3, "N m s", "Wheel momentum target in B.", "C", shape=(3,))
    dt: float = param(1.0, "s", "Update period of the law; an integer multiple of controller.dt_c.", "C",
                      range=_GT0)
    field_model: Literal["tilted_dipole", "centred_dipole"] = param(
        "tilted_dipole", "-", "The flight software's field model: a dipole with the environment section's "
        "coefficients on the scenario's orbit (perfect orbit knowledge), rotated into B with the measured "
        "attitude (a model error against the igrf truth).", "C")


@dataclass(frozen=True)
class Scenario:
    """A complete, self-consistent simulation case.

    ``spacecraft`` and ``wheels`` are the *nominal* (controller) parameters;
    :meth:`truth_spacecraft` applies :class:`Uncertainty` for the plant.
    """

    name: str = param("S0", "-", "Scenario name (non-empty).", "C")
    description: str = param("Nominal slew, no faults, no disturbance", "-", "One-line description.", "C")
    spacecraft: Spacecraft = field(default_factory=Spacecraft)
    wheels: Wheels = field(default_factory=Wheels)
    piezo: Piezo = field(default_factory=Piezo)
    faults: Faults = field(default_factory=Faults)
    disturbance: Disturbance = field(default_factory=Disturbance)
    uncertainty: Uncertainty = field(default_factory=Uncertainty)
    initial: InitialState = field(default_factory=InitialState)
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    baseline: BaselineConfig = field(default_factory=BaselineConfig)
    standard: StandardConfig = field(default_factory=StandardConfig)
    tuning: TuningConfig = field(default_factory=TuningConfig)
    analysis: AnalysisConfig = field(default_factory=AnalysisConfig)
    sim: SimConfig = field(default_factory=SimConfig)
    environment: Environment = field(default_factory=Environment)
    magnetorquers: Magnetorquers = field(default_factory=Magnetorquers)
    momentum: MomentumManagement = field(default_factory=MomentumManagement)
    reference: ReferenceConfig = field(default_factory=ReferenceConfig)
    sensors: Sensors = field(default_factory=Sensors)
    navigation: Navigation = field(default_factory=Navigation)
    wheel_faults: WheelFaults = field(default_factory=WheelFaults)
    fdir: Fdir = field(default_factory=Fdir)
    sensor_faults: SensorFaults = field(default_factory=SensorFaults)
    sensor_fdir: SensorFdir = field(default_factory=SensorFdir)

    def truth_spacecraft(self) -> Spacecraft:
        """The plant's spacecraft: ``J_true = scale J_s + delta_J``, modes scaled by
        ``omega_f_scale`` and ``zeta_scale``."""
        u = self.uncertainty
        J = u.inertia_scale * self.spacecraft.J_s + u.delta_J
        modes = self.spacecraft.modes
        wf, zs = np.asarray(u.omega_f_scale), np.asarray(u.zeta_scale)
        if np.any(wf != 1.0) or np.any(zs != 1.0):
            modes = replace(modes, omega_f=modes.omega_f * wf, zeta=modes.zeta * zs)
        return replace(self.spacecraft, J_s=J, modes=modes)

    def replace(self, **changes) -> "Scenario":
        """A copy with top-level sections replaced (``dataclasses.replace``)."""
        return replace(self, **changes)

    def with_(self, overrides: Mapping | None = None, /, **dotted) -> "Scenario":
        """A validated copy with fields changed by dotted path: ``sc.with_(**{"spacecraft.modes.zeta[1]": 0.01})``,
        ``sc.with_({"sim.t_final": 20.0})`` or ``sc.with_(sim__t_final=20.0)`` (``__`` for the dots).

        The same checks as a scenario file (:func:`flexsat.config.scenario_with`): a bad value raises
        ``ScenarioErrors`` naming the field, an unknown path ``ConfigError``.
        """
        from flexsat.config import scenario_with  # lazy, sanctioned upward import (test_architecture)

        return scenario_with(self, overrides, **dotted)

    def __repr__(self) -> str:
        """One line: name, controller, reference, duration and the plant's size (the full tree: ``dumps``)."""
        w, f, m = self.wheels, self.faults, self.spacecraft.modes
        faulty = bool(np.any(np.asarray(f.effectiveness) != 1.0) or np.any(np.asarray(f.bias) != 0.0))
        parts = [f"controller={self.controller.kind!r}", f"reference={self.reference.kind!r}",
                 f"t_final={self.sim.t_final:g} s", f"{np.size(m.omega_f)} modes",
                 f"{np.shape(w.axes)[1]} wheels ({w.layout}, {w.actuator})"]
        if faulty:
            parts.append(f"faults from {f.onset:g} s")
        if self.navigation.mode != "truth":
            parts.append(f"navigation={self.navigation.mode!r}")
        return f"Scenario({self.name!r}: " + ", ".join(parts) + ")"


def wheel_momentum_capacity(wheels) -> float:
    """Per-wheel momentum capacity ``min_i I_w,i Omega_max`` (N m s; ``inf`` while ``Omega_max = inf``): the one
    statement of it, from the wheels' inertia and speed limit, that the slew planner (``reference.momentum_margin``)
    and the momentum figures read."""
    if not math.isfinite(float(wheels.Omega_max)):
        return math.inf
    return float(np.min(np.asarray(wheels.I_w, dtype=float))) * float(wheels.Omega_max)


def iter_fields(obj):
    """Yield ``(name, value)`` of a dataclass instance in declaration order."""
    for f in fields(obj):
        yield f.name, getattr(obj, f.name)
