"""Parameter dispersions of a Monte Carlo campaign: distributions and how they change a scenario.

A dispersion draws numbers from its own random stream (:mod:`flexsat.campaign.seeding`)
and returns a modified :class:`~flexsat.params.Scenario` together with the
values it set, one float per table column. Nothing is clipped: a draw that
makes the scenario physically impossible (an effectiveness above 1, a
non-positive-definite mass matrix, ...) is left for
:func:`flexsat.config.validate_scenario` to reject, and the campaign records
the run as *invalid* with that message.

Kinds (campaign file ``[dispersion.<kind>]``; scenario field they change):

==========================  =====================================  ==========  ===================
kind                        field                                  default op  columns
==========================  =====================================  ==========  ===================
``inertia_scale``           ``uncertainty.inertia_scale`` (s)      set         ``inertia_scale``
``inertia_perturbation``    ``uncertainty.delta_J``                --          ``E_xx .. E_yz``
``attitude``                ``initial.attitude`` (as MRP)          --          angle, axis, sigma
``body_rate``               ``initial.omega_BN_B``, rad/s          set         ``x, y, z``
``wheel_effectiveness``     ``faults.effectiveness`` (e_i)         set         one per wheel
``wheel_bias``              ``faults.bias`` (u_bar_i), N m         add         one per wheel
``fault_onset``             ``faults.onset`` (t_f), s              set         ``fault_onset``
``disturbance_amplitude``   ``disturbance.amplitude`` (A_d), N m   set         ...
``disturbance_phase``       ``disturbance.phase``, rad             set         ...
``modal_frequency``         ``uncertainty.omega_f_scale`` (truth)  percent     one per mode
``modal_damping``           ``uncertainty.zeta_scale`` (truth)     percent     one per mode
``reference_target``        ``reference.target`` (as MRP)          --          angle, axis, sigma
``star_tracker_noise``      ``sensors.star_tracker.sigma_cross``   set         ...
``gyro_arw``                ``sensors.gyro.arw``                   set         ...
``gyro_bias_instability``   ``sensors.gyro.bias_instability``      set         ...
``gyro_bias``               ``sensors.gyro.bias``, deg/h           add         ``x, y, z``
``strain_noise``            ``sensors.strain.sigma``               set         ...
``sensor_seed``             ``sensors.seed`` (integer draw)        --          ``sensor_seed``
==========================  =====================================  ==========  ===================

Any numeric scenario field, by path (:class:`FieldDispersion`; Basilisk's ``addDispersion`` on an attribute):
``[dispersion."spacecraft.modes.zeta[1]"]`` (one element), ``[dispersion."faults.onset"]`` (a scalar) or
``[dispersion."uncertainty.omega_f_scale"]`` (a whole array, i.i.d. per element), with the keys ``dist``, ``op``
and the distribution's own; columns ``disp.<path>`` (``disp.<path>[k]`` per element of a whole array). The
discrete ``dist = "choice"`` (``values``, optional ``weights``) serves every kind; on a whole array its values may
be rows, one number per element, e.g. which wheel fails::

    [dispersion."faults.effectiveness"]
    dist = "choice"
    values = [[0.1, 1.0, 1.0, 1.0], [1.0, 0.1, 1.0, 1.0], [1.0, 1.0, 0.1, 1.0], [1.0, 1.0, 1.0, 0.1]]

(columns ``disp.faults.effectiveness[0..3]`` and ``disp.faults.effectiveness.choice``, the index of the row).
Field-path dispersions apply after the named kinds, in file order; an unknown path, an index outside the field or
rows of the wrong length are one-line errors, and the dispersed scenario is validated like every case.

Sensor dispersions act only with ``sensors.kind = "modelled"``; ``sensor_seed`` gives every run its own
noise streams (one child SeedSequence per sensor, :mod:`flexsat.navigation.sensors`).

Operations for a drawn number ``x`` and the nominal (base scenario) value ``v0``:
``set``: ``v = x``; ``add``: ``v = v0 + x``; ``scale``: ``v = v0 x``;
``percent``: ``v = v0 (1 + x / 100)``. Columns hold the resulting value ``v``.

The inertia perturbation is a congruence that keeps the tensor symmetric
positive definite (docs/model.md §2.7 form ``J_true = s J_s + delta_J``)::

    J_true' = (I + E) J_true (I + E)^T,   delta_J' = J_true' - s J_s,

with ``E`` symmetric and its six independent entries drawn i.i.d.

Attitude modes: ``uniform`` (Haar measure on SO(3), unit quaternion from four
normals, Shoemake 1992), ``random_axis`` (rotation from the target, i.e.
``sigma_BN`` for a zero reference, about a uniformly random axis by a drawn
angle) and ``about_nominal`` (``C_BN = C(delta) C_BN,nominal``: within a cone of
the drawn angle about the base scenario's attitude). The angle distribution
``so3_angle`` with ``high = Phi_max`` (degrees) has density proportional to
``1 - cos(Phi)`` on ``[0, Phi_max]``: together with a uniform axis it is the
uniform (Haar) distribution over the ball of rotations of angle ``<= Phi_max``.

``reference_target`` draws the commanded target ``sigma_RN`` (``reference.target``, stored as an MRP with
``reference.attitude_kind = "mrp"``) with the attitude modes: ``random_axis`` is a target rotated from the
identity (random slews of the drawn angle for a spacecraft starting at ``sigma_BN = 0``), ``about_nominal``
composes it with the base target. It needs a base reference with a target (``inertial``, ``slew``, ``spin``).

Modal dispersions change only the truth modes (``uncertainty.omega_f_scale`` /
``uncertainty.zeta_scale``, applied by ``Scenario.truth_spacecraft()``); the
controller keeps the nominal modes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any, Callable, Mapping

import numpy as np

from flexsat.errors import ConfigError
from flexsat.params import Scenario

__all__ = [
    "Distribution",
    "Dispersion",
    "ScalarDispersion",
    "VectorDispersion",
    "BodyRateDispersion",
    "InertiaPerturbation",
    "AttitudeDispersion",
    "ReferenceTargetDispersion",
    "FieldDispersion",
    "DISPERSION_KINDS",
    "APPLY_ORDER",
    "parse_dispersion",
    "get_field",
    "set_field",
]

_OPS = ("set", "add", "scale", "percent")
_DIST_KEYS = ("dist", "low", "high", "mean", "std", "values", "weights")


# --------------------------------------------------------------------------------------------
# distributions
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Distribution:
    """A scalar distribution sampled with a :class:`numpy.random.Generator`.

    kind : ``"uniform"`` (``low``, ``high``), ``"normal"`` (``mean``, ``std``),
        ``"truncnormal"`` (``mean``, ``std``, ``low``, ``high``; normal conditioned on
        ``[low, high]``, sampled by the inverse CDF of :func:`scipy.stats.truncnorm`
        applied to ``Generator.random``) or ``"so3_angle"`` (``high`` in degrees,
        ``0 < high <= 180``; density ``∝ 1 - cos x`` on ``[0, high]``, sampled by
        inverting ``F(x) = (x - sin x) / (X - sin X)`` by bisection) or ``"choice"`` (one of ``values``, with
        the probabilities ``weights / sum(weights)``, equal by default; drawn as ``searchsorted(cumsum(p),
        Generator.random())``). The values of a choice are numbers, or (for a dispersion of a whole vector field,
        :class:`FieldDispersion`) rows of numbers, one per element: which wheel fails is
        ``values = [[0, 1, 1, 1], [1, 0, 1, 1], ...]`` on ``faults.effectiveness``.
    """

    kind: str
    low: float | None = None
    high: float | None = None
    mean: float | None = None
    std: float | None = None
    values: tuple | None = None
    weights: tuple | None = None

    _REQUIRED = {
        "uniform": ("low", "high"),
        "normal": ("mean", "std"),
        "truncnormal": ("mean", "std", "low", "high"),
        "so3_angle": ("high",),
        "choice": ("values",),
    }

    @classmethod
    def from_table(cls, table: Mapping[str, Any], where: str, *, allow_so3: bool = False,
                   allow_rows: bool = False) -> "Distribution":
        """Build from the ``dist, low, high, mean, std, values, weights`` keys of a campaign table (``where``
        names it); ``allow_rows``: a choice may hold rows of numbers (a whole vector field)."""
        kind = table.get("dist")
        if kind is None:
            raise ConfigError(f"{where}: missing key 'dist' (one of {', '.join(cls._REQUIRED)})")
        if kind not in cls._REQUIRED or (kind == "so3_angle" and not allow_so3):
            allowed = [k for k in cls._REQUIRED if allow_so3 or k != "so3_angle"]
            raise ConfigError(f"{where}.dist: unknown distribution {kind!r} (one of {', '.join(allowed)})")
        if kind == "choice":
            return cls._choice_from_table(table, where, allow_rows)
        for k in ("values", "weights"):
            if k in table:
                raise ConfigError(f"{where}: key {k!r} does not apply to dist = {kind!r} (only to dist = 'choice')")
        need = cls._REQUIRED[kind]
        vals: dict[str, float] = {}
        for k in ("low", "high", "mean", "std"):
            if k not in table:
                continue
            if k not in need:
                raise ConfigError(f"{where}: key {k!r} does not apply to dist = {kind!r} (needs {', '.join(need)})")
            v = table[k]
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ConfigError(f"{where}.{k}: expected a number, got {v!r}")
            vals[k] = float(v)
        for k in need:
            if k not in vals:
                raise ConfigError(f"{where}: dist = {kind!r} needs key {k!r}")
        d = cls(kind=kind, **vals)
        d._check(where)
        return d

    @classmethod
    def _choice_from_table(cls, table, where, allow_rows) -> "Distribution":
        for k in ("low", "high", "mean", "std"):
            if k in table:
                raise ConfigError(f"{where}: key {k!r} does not apply to dist = 'choice' (needs values, optional "
                                  "weights)")
        values = table.get("values")
        if not isinstance(values, list) or not values:
            raise ConfigError(f"{where}.values: dist = 'choice' needs a non-empty list of values, got {values!r}")

        def num(v):
            return not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(v)

        if all(num(v) for v in values):
            vals = tuple(float(v) for v in values)
        elif allow_rows and all(isinstance(v, list) and v and all(num(x) for x in v) for v in values):
            if len({len(v) for v in values}) != 1:
                raise ConfigError(f"{where}.values: the rows have different lengths {[len(v) for v in values]}")
            vals = tuple(tuple(float(x) for x in v) for v in values)
        else:
            what = "finite numbers, or rows of them for a whole vector field" if allow_rows else "finite numbers"
            raise ConfigError(f"{where}.values: dist = 'choice' takes {what}, got {values!r}")
        weights = table.get("weights")
        if weights is not None:
            if not isinstance(weights, list) or len(weights) != len(vals) or not all(num(w) for w in weights):
                raise ConfigError(f"{where}.weights: need {len(vals)} finite numbers (one per value), got {weights!r}")
            if any(w < 0 for w in weights) or not sum(weights) > 0:
                raise ConfigError(f"{where}.weights: need weights >= 0 with a positive sum, got {weights!r}")
            weights = tuple(float(w) for w in weights)
        return cls(kind="choice", values=vals, weights=weights)

    @property
    def is_rows(self) -> bool:
        """A choice between rows of numbers (a whole vector field)."""
        return self.kind == "choice" and isinstance(self.values[0], tuple)

    def choose(self, rng: np.random.Generator) -> int:
        """The index of the drawn value of a choice (one uniform draw)."""
        w = np.ones(len(self.values)) if self.weights is None else np.asarray(self.weights, dtype=float)
        c = np.cumsum(w / w.sum())
        return int(min(np.searchsorted(c, rng.random(), side="right"), len(self.values) - 1))

    def _check(self, where: str) -> None:
        for k in ("low", "high", "mean", "std"):
            v = getattr(self, k)
            if v is not None and np.isnan(v):
                raise ConfigError(f"{where}.{k}: NaN")
        if self.std is not None and not (np.isfinite(self.std) and self.std > 0):
            raise ConfigError(f"{where}.std: must be finite and > 0, got {self.std}")
        if self.mean is not None and not np.isfinite(self.mean):
            raise ConfigError(f"{where}.mean: must be finite")
        if self.kind == "uniform":
            if not (np.isfinite(self.low) and np.isfinite(self.high) and self.low < self.high):
                raise ConfigError(f"{where}: need finite low < high, got low = {self.low}, high = {self.high}")
        if self.kind == "truncnormal" and not self.low < self.high:
            raise ConfigError(f"{where}: need low < high, got low = {self.low}, high = {self.high}")
        if self.kind == "so3_angle" and not (0.0 < self.high <= 180.0):
            raise ConfigError(f"{where}.high: so3_angle needs 0 < high <= 180 degrees, got {self.high}")

    def sample(self, rng: np.random.Generator, size: int | None = None) -> np.ndarray | float:
        """Draw ``size`` values (a float when ``size`` is None)."""
        n = 1 if size is None else int(size)
        if self.kind == "uniform":
            x = rng.uniform(self.low, self.high, n)
        elif self.kind == "normal":
            x = rng.normal(self.mean, self.std, n)
        elif self.kind == "truncnormal":
            from scipy.stats import truncnorm

            a = (self.low - self.mean) / self.std
            b = (self.high - self.mean) / self.std
            x = truncnorm.ppf(rng.random(n), a, b, loc=self.mean, scale=self.std)
        elif self.kind == "so3_angle":
            x = np.rad2deg(_so3_angle_ppf(rng.random(n), np.deg2rad(self.high)))
        elif self.kind == "choice":
            if self.is_rows:
                raise ValueError("a choice between rows is drawn by its dispersion (Distribution.choose)")
            x = np.array([self.values[self.choose(rng)] for _ in range(n)], dtype=float)
        else:  # pragma: no cover - guarded by from_table
            raise ValueError(self.kind)
        x = np.asarray(x, dtype=float)
        return float(x[0]) if size is None else x

    def describe(self) -> dict[str, Any]:
        """Plain-dict form (for provenance JSON)."""
        out = {k: v for k, v in (("dist", self.kind), ("low", self.low), ("high", self.high),
                                 ("mean", self.mean), ("std", self.std)) if v is not None}
        if self.values is not None:
            out["values"] = [list(v) if isinstance(v, tuple) else v for v in self.values]
        if self.weights is not None:
            out["weights"] = list(self.weights)
        return out


def _so3_angle_ppf(u: np.ndarray, phi_max: float) -> np.ndarray:
    """Inverse CDF of the Haar angle law restricted to ``[0, phi_max]``: ``F(x) = (x - sin x)/(X - sin X)``."""
    target = u * (phi_max - np.sin(phi_max))
    lo = np.zeros_like(target)
    hi = np.full_like(target, phi_max)
    for _ in range(64):  # F is monotone; 64 halvings reach double precision on [0, pi]
        mid = 0.5 * (lo + hi)
        below = (mid - np.sin(mid)) < target
        lo = np.where(below, mid, lo)
        hi = np.where(below, hi, mid)
    return 0.5 * (lo + hi)


# --------------------------------------------------------------------------------------------
# scenario field access
# --------------------------------------------------------------------------------------------


def get_field(scn: Any, path: tuple[str, ...]) -> Any:
    """Value at a dotted attribute path, e.g. ``("spacecraft", "modes", "zeta")``."""
    obj = scn
    for p in path:
        obj = getattr(obj, p)
    return obj


def set_field(scn: Any, path: tuple[str, ...], value: Any) -> Any:
    """Copy of the frozen dataclass tree ``scn`` with the field at ``path`` replaced."""
    if len(path) == 1:
        return replace(scn, **{path[0]: value})
    child = getattr(scn, path[0])
    return replace(scn, **{path[0]: set_field(child, path[1:], value)})


def _apply_op(op: str, nominal: np.ndarray | float, x: np.ndarray | float):
    if op == "set":
        return x
    if op == "add":
        return nominal + x
    if op == "scale":
        return nominal * x
    if op == "percent":
        return nominal * (1.0 + x / 100.0)
    raise ValueError(op)  # pragma: no cover


def _check_keys(table: Mapping[str, Any], allowed: tuple[str, ...], where: str) -> None:
    for k in table:
        if k not in allowed:
            raise ConfigError(f"{where}: unknown key {k!r} (allowed: {', '.join(allowed)})")


def _parse_op(table, where, default, allowed=_OPS) -> str:
    op = table.get("op", default)
    if op not in allowed:
        raise ConfigError(f"{where}.op: unknown operation {op!r} (one of {', '.join(allowed)})")
    return op


# --------------------------------------------------------------------------------------------
# dispersions
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Dispersion:
    """Base class. Subclasses implement :meth:`apply` and :meth:`check`.

    Contract: ``apply(scn, rng)`` returns ``(scenario', values)`` where ``scenario'`` differs
    from ``scn`` only in the documented field(s) and ``values`` maps column suffixes to the
    floats that were set; ``check(base)`` raises :class:`ConfigError` when the dispersion
    cannot change ``base`` (so a dispersion never silently does nothing).
    """

    name: str

    def apply(self, scn: Scenario, rng: np.random.Generator) -> tuple[Scenario, dict[str, float]]:
        raise NotImplementedError

    def check(self, base: Scenario, where: str) -> None:
        pass

    def describe(self) -> dict[str, Any]:
        raise NotImplementedError

    def column_unit(self, suffix: str) -> str:
        """The unit of the column ``disp.<name>[.<suffix>]`` (the declared unit of the field it sets)."""
        path = getattr(self, "path", None)
        return _field_unit(".".join(path)) if path else "-"


def _field_unit(dotted: str) -> str:
    from flexsat.config import field_unit

    return field_unit(dotted)


@dataclass(frozen=True)
class ScalarDispersion(Dispersion):
    """One scalar field: ``v = op(v0, x)``, ``x ~ dist``."""

    path: tuple[str, ...] = ()
    dist: Distribution | None = None
    op: str = "set"

    def apply(self, scn, rng):
        x = self.dist.sample(rng)
        v = float(_apply_op(self.op, float(get_field(scn, self.path)), x))
        return set_field(scn, self.path, v), {"": v}

    def check(self, base, where):
        if self.op in ("scale", "percent") and float(get_field(base, self.path)) == 0.0:
            raise ConfigError(f"{where}: op {self.op!r} of a zero nominal value does nothing")

    def describe(self):
        return {"field": ".".join(self.path), "op": self.op, **self.dist.describe()}


@dataclass(frozen=True)
class VectorDispersion(Dispersion):
    """Elements ``index`` (default all) of a vector field, drawn i.i.d.: ``v_k = op(v0_k, x_k)``."""

    path: tuple[str, ...] = ()
    dist: Distribution | None = None
    op: str = "set"
    index: tuple[int, ...] | None = None

    def _indices(self, n: int) -> tuple[int, ...]:
        return tuple(range(n)) if self.index is None else self.index

    def apply(self, scn, rng):
        v0 = np.array(get_field(scn, self.path), dtype=float)
        idx = self._indices(v0.shape[0])
        x = self.dist.sample(rng, len(idx))
        v = v0.copy()
        v[list(idx)] = _apply_op(self.op, v0[list(idx)], x)
        return set_field(scn, self.path, v), {str(k): float(v[k]) for k in idx}

    def check(self, base, where):
        n = np.asarray(get_field(base, self.path)).shape[0]
        if n == 0:
            raise ConfigError(f"{where}: the base scenario has no elements in {'.'.join(self.path)}")
        if self.index is not None:
            bad = [k for k in self.index if not 0 <= k < n]
            if bad or len(set(self.index)) != len(self.index) or not self.index:
                raise ConfigError(f"{where}.index: need distinct indices in 0..{n - 1}, got {list(self.index)}")
        if self.op in ("scale", "percent"):
            v0 = np.asarray(get_field(base, self.path))
            zero = [k for k in self._indices(n) if v0[k] == 0.0]
            if zero:
                raise ConfigError(f"{where}: op {self.op!r} of zero nominal element(s) {zero} does nothing")

    def describe(self):
        d = {"field": ".".join(self.path), "op": self.op, **self.dist.describe()}
        if self.index is not None:
            d["index"] = list(self.index)
        return d


@dataclass(frozen=True)
class BodyRateDispersion(Dispersion):
    """Initial body rate ``omega_BN_B`` (rad/s).

    mode ``componentwise``: each component ``op(omega0_k, x_k)``, ``x_k ~ dist`` i.i.d.
    mode ``random_direction``: ``omega = |x| n`` with ``n`` uniform on the unit sphere
    (normalised Gaussian 3-vector) and ``x ~ dist`` (the magnitude).
    """

    dist: Distribution | None = None
    mode: str = "componentwise"
    op: str = "set"

    def apply(self, scn, rng):
        w0 = np.array(scn.initial.omega_BN_B, dtype=float)
        if self.mode == "componentwise":
            w = np.asarray(_apply_op(self.op, w0, self.dist.sample(rng, 3)), dtype=float)
        else:
            n = rng.standard_normal(3)
            n /= np.linalg.norm(n)
            w = abs(self.dist.sample(rng)) * n
        vals = {"x": float(w[0]), "y": float(w[1]), "z": float(w[2])}
        if self.mode == "random_direction":
            vals["magnitude"] = float(np.linalg.norm(w))
        return set_field(scn, ("initial", "omega_BN_B"), w), vals

    def describe(self):
        return {"field": "initial.omega_BN_B", "mode": self.mode, "op": self.op, **self.dist.describe()}

    def column_unit(self, suffix):
        return "rad/s"


_E_NAMES = (("E_xx", 0, 0), ("E_yy", 1, 1), ("E_zz", 2, 2), ("E_xy", 0, 1), ("E_xz", 0, 2), ("E_yz", 1, 2))


@dataclass(frozen=True)
class InertiaPerturbation(Dispersion):
    """Random SPD-preserving perturbation of the truth inertia (docs/model.md §2.7).

    ``J' = (I + E) J_true (I + E)^T`` with ``J_true = s J_s + delta_J`` of the (already
    dispersed) scenario and ``E`` symmetric, its entries ``E_xx .. E_yz ~ dist`` i.i.d.;
    the result is stored as ``delta_J' = J' - s J_s``. ``J'`` is SPD whenever ``I + E`` is
    non-singular; whether ``M = J' - delta^T delta`` stays positive definite is left to
    :func:`flexsat.config.validate_scenario`.
    """

    dist: Distribution | None = None

    def apply(self, scn, rng):
        x = self.dist.sample(rng, 6)
        E = np.zeros((3, 3))
        for (_, i, j), v in zip(_E_NAMES, x):
            E[i, j] = E[j, i] = v
        s = scn.uncertainty.inertia_scale
        J_nom = s * np.asarray(scn.spacecraft.J_s)
        J_true = J_nom + np.asarray(scn.uncertainty.delta_J)
        T = np.eye(3) + E
        J_new = T @ J_true @ T.T
        J_new = 0.5 * (J_new + J_new.T)
        dJ = J_new - J_nom
        dJ = 0.5 * (dJ + dJ.T)
        return set_field(scn, ("uncertainty", "delta_J"), dJ), {n: float(v) for (n, _, _), v in zip(_E_NAMES, x)}

    def describe(self):
        return {"field": "uncertainty.delta_J", "form": "(I+E) J_true (I+E)^T", **self.dist.describe()}

    def column_unit(self, suffix):
        return "-"


@dataclass(frozen=True)
class AttitudeDispersion(Dispersion):
    """Initial attitude ``sigma_BN``, stored as an MRP (``initial.attitude_kind = "mrp"``).

    mode ``uniform``: Haar-uniform over SO(3). ``random_axis``: axis uniform on the sphere,
    angle ``~ angle_deg``, rotation from the target. ``about_nominal``: the same rotation
    composed with the base attitude, ``C_BN = C(delta) C_BN,0`` (:func:`flexsat.attitude.mrp_add`).
    Columns: ``angle_deg`` and ``axis_x/y/z`` of the drawn rotation, ``sigma_1..3`` of the
    resulting MRP (short set) and ``error_angle_deg``, its principal angle (the initial
    attitude error for a zero reference).
    """

    mode: str = "uniform"
    angle: Distribution | None = None

    def apply(self, scn, rng):
        sigma, vals = self._draw(scn.initial.sigma_BN, rng)
        return replace(scn, initial=replace(scn.initial, attitude_kind="mrp", attitude=sigma)), vals

    def _draw(self, nominal, rng):
        """The drawn MRP (short set; composed with ``nominal`` for ``about_nominal``) and its columns."""
        from flexsat import attitude as att

        if self.mode == "uniform":
            q = rng.standard_normal(4)
            q /= np.linalg.norm(q)
            if q[0] < 0:
                q = -q
            ang = 2.0 * np.arccos(min(1.0, q[0]))
            s = np.sin(0.5 * ang)
            axis = q[1:] / s if s > 0 else np.array([1.0, 0.0, 0.0])
        else:
            axis = rng.standard_normal(3)
            axis /= np.linalg.norm(axis)
            ang = np.deg2rad(abs(self.angle.sample(rng)))
        # MRP of the drawn rotation: sigma = e tan(Phi/4); |sigma| <= 1 for Phi <= 180 deg
        delta = axis * np.tan(ang / 4.0)
        delta, _ = att.mrp_switch(np.ascontiguousarray(delta))
        if self.mode == "about_nominal":
            sigma = att.mrp_add(np.ascontiguousarray(nominal, dtype=float), delta)
        else:
            sigma = delta
        sigma = np.asarray(sigma, dtype=float)
        vals = {
            "angle_deg": float(np.rad2deg(ang)),
            "axis_x": float(axis[0]),
            "axis_y": float(axis[1]),
            "axis_z": float(axis[2]),
            "sigma_1": float(sigma[0]),
            "sigma_2": float(sigma[1]),
            "sigma_3": float(sigma[2]),
            "error_angle_deg": float(np.rad2deg(att.mrp_principal_angle(np.ascontiguousarray(sigma)))),
        }
        return sigma, vals

    def column_unit(self, suffix):
        return "deg" if suffix.endswith("_deg") else "-"

    def describe(self):
        d = {"field": "initial.attitude", "mode": self.mode}
        if self.angle is not None:
            d["angle_deg"] = self.angle.describe()
        return d


@dataclass(frozen=True)
class ReferenceTargetDispersion(AttitudeDispersion):
    """Commanded target ``reference.target``, stored as an MRP (``reference.attitude_kind = "mrp"``); the modes
    of :class:`AttitudeDispersion` (``random_axis``: rotation from the identity; ``about_nominal``: composed
    with the base target). Columns as :class:`AttitudeDispersion` (``error_angle_deg``: the target's angle)."""

    def apply(self, scn, rng):
        from flexsat.guidance import reference_attitude

        r = scn.reference
        sigma, vals = self._draw(reference_attitude(r.attitude_kind, r.target), rng)
        ref = replace(r, attitude_kind="mrp", target=sigma)
        if r.attitude_kind != "mrp":  # the schedule targets follow the kind: keep them as MRPs of the same rows
            ref = replace(ref, targets=np.array([reference_attitude(r.attitude_kind, row)
                                                 for row in np.atleast_2d(r.targets)]))
        return replace(scn, reference=ref), vals

    def check(self, base, where):
        if base.reference.kind not in ("inertial", "slew", "spin"):
            raise ConfigError(f"{where}: the base scenario's reference.kind is {base.reference.kind!r}; a dispersed "
                              "target acts only with kind = 'inertial', 'slew' or 'spin'")

    def describe(self):
        return {**super().describe(), "field": "reference.target"}


@dataclass(frozen=True)
class FieldDispersion(Dispersion):
    """Any numeric scenario field by its path (``[dispersion."spacecraft.modes.zeta[1]"]``; Basilisk's
    ``addDispersion`` on an attribute): a scalar, one element (``[i]``, ``[i][j]``) or a whole vector / matrix.

    ``name`` is the path as written (the column is ``disp.<path>``); ``field`` the dotted field, ``index`` the
    element (empty: the whole field). A scalar or an element gets one draw ``v = op(v0, x)``; a whole array gets
    i.i.d. draws per element, or, for a choice between rows (``dist = "choice"``, ``values = [[...], ...]``), the
    drawn row (``v = op(v0, row)``; columns ``disp.<path>[k]`` per element and ``disp.<path>.choice``, the index
    of the row). An integer field (``sensors.seed``) takes a choice of integers only. The dispersed scenario is
    validated like every case (:func:`flexsat.config.validate_scenario`): a value out of range makes the run
    invalid with that message.
    """

    field: str = ""
    index: tuple[int, ...] = ()
    dist: Distribution | None = None
    op: str = "set"
    kind: str = "float"  # the leaf's kind: float, int or array

    @property
    def path(self) -> tuple[str, ...]:
        return tuple(self.field.split("."))

    def apply(self, scn, rng):
        v0 = get_field(scn, self.path)
        if self.kind in ("float", "int"):
            x = self.dist.sample(rng)
            v = _apply_op(self.op, float(v0), x)
            return set_field(scn, self.path, int(v) if self.kind == "int" else float(v)), {"": float(v)}
        a0 = np.array(v0, dtype=float)
        a = a0.copy()
        if self.index:
            a[self.index] = _apply_op(self.op, a0[self.index], self.dist.sample(rng))
            return set_field(scn, self.path, a), {"": float(a[self.index])}
        vals: dict[str, float] = {}
        if self.dist.is_rows:
            k = self.dist.choose(rng)
            a = np.asarray(_apply_op(self.op, a0, np.asarray(self.dist.values[k], dtype=float).reshape(a0.shape)),
                           dtype=float)
            vals["choice"] = float(k)
        else:
            a = np.asarray(_apply_op(self.op, a0, self.dist.sample(rng, a0.size).reshape(a0.shape)), dtype=float)
        for idx in np.ndindex(a.shape):
            vals["[" + "][".join(str(i) for i in idx) + "]"] = float(a[idx])
        return set_field(scn, self.path, a), vals

    def check(self, base, where):
        v0 = get_field(base, self.path)
        if self.kind == "int" and (self.dist.kind != "choice" or any(float(v) != int(v) for v in self.dist.values)
                                   or self.op not in ("set", "add")):
            raise ConfigError(f"{where}: {self.field} is an integer: it takes dist = 'choice' of integers with "
                              "op = 'set' or 'add'")
        a0 = np.asarray(v0, dtype=float)
        if self.index:
            if len(self.index) != a0.ndim or any(not -n <= i < n for i, n in zip(self.index, a0.shape)):
                raise ConfigError(f"{where}: index {list(self.index)} is outside {self.field}, of shape "
                                  f"{list(a0.shape)} in the base scenario")
            a0 = np.asarray(a0[self.index])
        if self.dist.is_rows:
            if self.index or self.kind != "array":
                raise ConfigError(f"{where}.values: rows of values apply to a whole vector field, not to "
                                  f"{self.name} (give numbers)")
            n = len(self.dist.values[0])
            if n != a0.size:
                raise ConfigError(f"{where}.values: each row needs {a0.size} numbers ({self.field} has shape "
                                  f"{list(a0.shape)} in the base scenario), got {n}")
        if a0.size == 0:
            raise ConfigError(f"{where}: the base scenario has no elements in {self.field}")
        if self.op in ("scale", "percent") and np.any(a0 == 0.0):
            raise ConfigError(f"{where}: op {self.op!r} of a zero nominal value does nothing")

    def column_unit(self, suffix):
        return "-" if suffix == "choice" else _field_unit(self.field)

    def describe(self):
        d = {"field": self.field, "op": self.op, **self.dist.describe()}
        if self.index:
            d["index"] = list(self.index)
        return d


def _parse_field(kind, table, where):
    from flexsat.config import _LEAVES, parse_field_path

    try:
        dotted, index = parse_field_path(kind)
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None
    leaf = _LEAVES[dotted]
    if leaf.kind not in ("float", "int", "array"):
        raise ConfigError(f"{where}: {dotted} is a {leaf.kind} field; a dispersion sets numbers (float, integer or "
                          "array fields)")
    _check_keys(table, _DIST_KEYS + ("op",), where)
    dist = Distribution.from_table(table, where, allow_rows=leaf.kind == "array" and not index)
    return FieldDispersion(name=kind, field=dotted, index=index, dist=dist, op=_parse_op(table, where, "set"),
                           kind=leaf.kind)


# --------------------------------------------------------------------------------------------
# registry and parsing
# --------------------------------------------------------------------------------------------

_SCALAR_TARGETS = {
    "inertia_scale": (("uncertainty", "inertia_scale"), "set"),
    "fault_onset": (("faults", "onset"), "set"),
    "disturbance_amplitude": (("disturbance", "amplitude"), "set"),
    "disturbance_phase": (("disturbance", "phase"), "set"),
    "star_tracker_noise": (("sensors", "star_tracker", "sigma_cross"), "set"),
    "gyro_arw": (("sensors", "gyro", "arw"), "set"),
    "gyro_bias_instability": (("sensors", "gyro", "bias_instability"), "set"),
    "strain_noise": (("sensors", "strain", "sigma"), "set"),
}
_VECTOR_TARGETS = {
    "wheel_effectiveness": (("faults", "effectiveness"), "set"),
    "wheel_bias": (("faults", "bias"), "add"),
    "modal_frequency": (("uncertainty", "omega_f_scale"), "percent"),
    "modal_damping": (("uncertainty", "zeta_scale"), "percent"),
    "gyro_bias": (("sensors", "gyro", "bias"), "add"),
}

#: Order in which dispersions are applied (independent of the order in the file):
#: the inertia perturbation acts on the dispersed scale, the fault onset check sees the faults.
APPLY_ORDER = (
    "inertia_scale",
    "inertia_perturbation",
    "modal_frequency",
    "modal_damping",
    "attitude",
    "body_rate",
    "wheel_effectiveness",
    "wheel_bias",
    "fault_onset",
    "disturbance_amplitude",
    "disturbance_phase",
    "reference_target",
    "star_tracker_noise",
    "gyro_arw",
    "gyro_bias_instability",
    "gyro_bias",
    "strain_noise",
    "sensor_seed",
)

DISPERSION_KINDS = APPLY_ORDER

#: Dispersions of the sensor suite: they act only with ``sensors.kind = "modelled"``.
SENSOR_DISPERSIONS = frozenset({"star_tracker_noise", "gyro_arw", "gyro_bias_instability", "gyro_bias",
                                "strain_noise", "sensor_seed"})


@dataclass(frozen=True)
class SensorSeedDispersion(Dispersion):
    """``sensors.seed``: an integer drawn uniformly from ``[0, 2^53)`` (exact as a float column), so that every
    run gets its own sensor noise streams (:func:`flexsat.navigation.sensors.sensor_rng`)."""

    def apply(self, scn, rng):
        seed = int(rng.integers(0, 2**53))
        return set_field(scn, ("sensors", "seed"), seed), {"": float(seed)}

    def describe(self):
        return {"field": "sensors.seed", "dist": "integers", "low": 0, "high": 2**53}

    def column_unit(self, suffix):
        return "-"


def _parse_scalar(kind, table, where):
    path, default_op = _SCALAR_TARGETS[kind]
    _check_keys(table, _DIST_KEYS + ("op",), where)
    return ScalarDispersion(name=kind, path=path, dist=Distribution.from_table(table, where),
                            op=_parse_op(table, where, default_op))


def _parse_vector(kind, table, where):
    path, default_op = _VECTOR_TARGETS[kind]
    _check_keys(table, _DIST_KEYS + ("op", "index"), where)
    index = table.get("index")
    if index is not None:
        if not isinstance(index, list) or not all(isinstance(k, int) and not isinstance(k, bool) for k in index):
            raise ConfigError(f"{where}.index: expected a list of integers, got {index!r}")
        index = tuple(index)
    return VectorDispersion(name=kind, path=path, dist=Distribution.from_table(table, where),
                            op=_parse_op(table, where, default_op), index=index)


def _parse_body_rate(kind, table, where):
    _check_keys(table, _DIST_KEYS + ("op", "mode"), where)
    mode = table.get("mode", "componentwise")
    if mode not in ("componentwise", "random_direction"):
        raise ConfigError(f"{where}.mode: unknown mode {mode!r} (one of componentwise, random_direction)")
    op = _parse_op(table, where, "set", ("set", "add") if mode == "componentwise" else ("set",))
    return BodyRateDispersion(name=kind, dist=Distribution.from_table(table, where), mode=mode, op=op)


def _parse_inertia_perturbation(kind, table, where):
    _check_keys(table, _DIST_KEYS, where)
    return InertiaPerturbation(name=kind, dist=Distribution.from_table(table, where))


def _parse_reference_target(kind, table, where):
    d = _parse_attitude(kind, table, where)
    return ReferenceTargetDispersion(name=kind, mode=d.mode, angle=d.angle)


def _parse_attitude(kind, table, where):
    _check_keys(table, ("mode", "angle_deg"), where)
    mode = table.get("mode")
    modes = ("uniform", "random_axis", "about_nominal")
    if mode not in modes:
        raise ConfigError(f"{where}.mode: {'missing' if mode is None else f'unknown mode {mode!r}'} "
                          f"(one of {', '.join(modes)})")
    angle = None
    if mode == "uniform":
        if "angle_deg" in table:
            raise ConfigError(f"{where}.angle_deg: does not apply to mode = 'uniform'")
    else:
        at = table.get("angle_deg")
        if not isinstance(at, dict):
            raise ConfigError(f"{where}: mode = {mode!r} needs a table angle_deg = {{ dist = ..., ... }}")
        _check_keys(at, _DIST_KEYS, f"{where}.angle_deg")
        angle = Distribution.from_table(at, f"{where}.angle_deg", allow_so3=True)
    return AttitudeDispersion(name=kind, mode=mode, angle=angle)


def _parse_sensor_seed(kind, table, where):
    _check_keys(table, (), where)
    return SensorSeedDispersion(name=kind)


_PARSERS: dict[str, Callable[[str, Mapping[str, Any], str], Dispersion]] = {
    **{k: _parse_scalar for k in _SCALAR_TARGETS},
    **{k: _parse_vector for k in _VECTOR_TARGETS},
    "body_rate": _parse_body_rate,
    "inertia_perturbation": _parse_inertia_perturbation,
    "attitude": _parse_attitude,
    "reference_target": _parse_reference_target,
    "sensor_seed": _parse_sensor_seed,
}


def parse_dispersion(kind: str, table: Mapping[str, Any], where: str) -> Dispersion:
    """Build the dispersion ``[dispersion.<kind>]`` from its table; ``where`` prefixes error messages."""
    if kind not in _PARSERS and "." not in kind:
        import difflib

        m = difflib.get_close_matches(kind, APPLY_ORDER, n=1, cutoff=0.6)
        hint = f"did you mean {m[0]!r}? " if m else ""
        raise ConfigError(f"{where}: unknown dispersion {kind!r} ({hint}one of {', '.join(APPLY_ORDER)}, or a "
                          "scenario field path such as \"spacecraft.modes.zeta[1]\")")
    if not isinstance(table, dict):
        raise ConfigError(f"{where}: expected a table")
    if kind not in _PARSERS:
        return _parse_field(kind, table, where)
    return _PARSERS[kind](kind, table, where)


def check_effective(disp: Dispersion, base: Scenario, others: set[str], where: str) -> None:
    """Raise :class:`ConfigError` when ``disp`` could not change what the simulation does.

    Beyond :meth:`Dispersion.check`: a disturbance amplitude or phase needs the ``eq78``
    disturbance; a fault onset needs a fault (non-unit effectiveness, non-zero bias, or one
    of them dispersed).
    """
    disp.check(base, where)
    if disp.name in SENSOR_DISPERSIONS and base.sensors.kind != "modelled":
        raise ConfigError(f"{where}: the base scenario's sensors.kind is {base.sensors.kind!r}; {disp.name} only "
                          "acts with sensors.kind = 'modelled'")
    if disp.name in ("disturbance_amplitude", "disturbance_phase") and base.disturbance.kind != "eq78":
        raise ConfigError(f"{where}: the base scenario's disturbance.kind is {base.disturbance.kind!r}; "
                          f"{disp.name} only acts with kind = 'eq78'")
    if disp.name == "fault_onset":
        f = base.faults
        faulty = np.any(np.asarray(f.effectiveness) != 1.0) or np.any(np.asarray(f.bias) != 0.0)
        if not (faulty or others & {"wheel_effectiveness", "wheel_bias"}):
            raise ConfigError(f"{where}: the base scenario has no fault (effectiveness 1, bias 0) and none is "
                              "dispersed, so the fault onset does nothing")
