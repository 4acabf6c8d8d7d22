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
    "Faults",
    "Disturbance",
    "Uncertainty",
    "InitialState",
    "ControllerConfig",
    "BaselineConfig",
    "SimConfig",
    "Scenario",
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
}


def param(default, unit: str, description: str, source: str, *, shape: tuple = (), range: Range | None = None,
          why: str = "", fill: float | None = None):
    """A dataclass field whose metadata holds its :class:`ParamSpec`; arrays get a fresh copy of ``default``."""
    spec = ParamSpec(unit=unit, description=description, source=source, shape=tuple(shape), range=range, why=why,
                     fill=fill)
    md = {"flexsat": spec}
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


@dataclass(frozen=True)
class Wheels(_Section):
    """Reaction wheels and their DC motors; columns of ``axes`` are the spin axes ``g_i`` (matrix ``G``)."""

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

    kind: Literal["hybrid", "baseline", "none"] = param(
        "hybrid", "-", "Controller: hybrid (FBL + LMPC + ESO), baseline (the ref[17]-style reconstruction, "
        "[baseline]) or none (zero command).", "C")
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
    sim: SimConfig = field(default_factory=SimConfig)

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


def iter_fields(obj):
    """Yield ``(name, value)`` of a dataclass instance in declaration order."""
    for f in fields(obj):
        yield f.name, getattr(obj, f.name)
