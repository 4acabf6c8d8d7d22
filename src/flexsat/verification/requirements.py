"""Requirements: named STL formulas over a run's signals and metrics, each evaluated to a signed margin.

A ``[requirements]`` table (a scenario file or a campaign file, docs/verification.md)::

    [requirements]
    settle = "settle_time <= 60"                                    # a formula alone
    pointing = { formula = "always[60, end] (att_error_deg <= 0.1)", description = "hold 0.1 deg from 60 s" }
    torque = { formula = "always (torque_over_limit <= 0)", falsify = false }
    modes = "eventually[slew_end, slew_end + 20] (mode_rel(1) <= 0.1)"
    jitter = { formula = "always[slew_end, end] (rpe_arcsec(1.0) <= 5)", scale = 5.0 }

Keys of a table entry: ``formula`` (required; the language of :mod:`flexsat.verification.stl`),
``description``, ``falsify`` (default true: part of the objective :func:`objective` that
``flexsat falsify`` minimises; false for a margin that is structurally zero, such as a command that rides on
its clip, which is reported and is part of success but would flatten the search) and ``scale`` (> 0, in the
margin's unit: the margin divided by it is the dimensionless margin the search compares across requirements;
default: the largest absolute threshold of the formula's comparisons, or 1 when they are all 0).

The signals (:data:`SIGNALS`), on the run's log grid, and their units:

===========================  ========  ==================================================================
``att_error_deg``            deg       principal angle of the attitude error (``SimResult.att_error_deg``)
``euler_error_deg``          deg       largest absolute 3-2-1 Euler angle of the error (the settling band's)
``ape_arcsec``               arcsec    the principal angle in arcsec (absolute pointing error)
``rpe_arcsec(W)``            arcsec    relative pointing error over ``W`` s: the norm of the error vector
                                       ``4 sigma_BR`` minus its mean over the trailing window ``[t - W, t]``
``rate_deg_s``               deg/s     norm of the body rate ``omega_BN_B``
``wheel_torque``             N m       largest absolute delivered wheel torque ``tau_w``
``wheel_torque_cmd``         N m       largest absolute commanded wheel torque ``tau_cmd``
``torque_over_limit``        N m       how far a wheel torque is above its allowance (the metric
                                       ``torque_limit_breach``'s test: ``> 0`` at a sample is a breach)
``wheel_speed``              rad/s     largest absolute wheel speed ``Omega``
``hw_norm``                  N m s     norm of the wheel momentum ``h_w``
``mode_amp`` / ``mode_amp(j)``  --     largest ``|eta_j|`` over the modes / of mode ``j`` (1-based)
``mode_rel(j)``              --        ``|eta_j|`` over its peak over the run (dimensionless)
===========================  ========  ==================================================================

Every metric of :class:`flexsat.metrics.Metrics` (``settle_time``, ``final_error_deg``, ...) is a term too,
constant over the run; its critical time is its own value for a settling time (a name with ``settle``; after
the slew's end for ``*_after_slew``; the end of the run when it is ``inf``), the end of the run for a final
value, else undefined (NaN).

Events: ``start`` (0), ``end`` (``sim.t_final``), ``slew_start`` / ``slew_end`` (the reference's slew, or the
last leg of a schedule; a requirement that names them needs a scenario with a slew) and ``fault``
(``faults.onset``).

A run that did not succeed (non-finite, diverged, truncated) meets no requirement: its margins are ``-inf``
(the worst) and its critical time is where it stopped.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np

from flexsat.errors import ConfigError

from . import stl

__all__ = ["Requirement", "Margin", "SIGNALS", "EVENTS", "parse_requirements", "requirements_from_file",
           "evaluate_requirements", "margins_as_metrics", "objective", "requirements_toml", "check_events",
           "MARGIN_PREFIX", "CRIT_PREFIX", "MET_PREFIX"]

#: name -> (unit, takes a parameter: "no" | "yes" | "optional", description)
SIGNALS: dict[str, tuple[str, str, str]] = {
    "att_error_deg": ("deg", "no", "principal angle of the attitude error"),
    "euler_error_deg": ("deg", "no", "largest absolute 3-2-1 Euler angle of the attitude error"),
    "ape_arcsec": ("arcsec", "no", "absolute pointing error (principal angle)"),
    "rpe_arcsec": ("arcsec", "yes", "relative pointing error over a trailing window of W s"),
    "rate_deg_s": ("deg/s", "no", "norm of the body rate"),
    "wheel_torque": ("N m", "no", "largest absolute delivered wheel torque"),
    "wheel_torque_cmd": ("N m", "no", "largest absolute commanded wheel torque"),
    "torque_over_limit": ("N m", "no", "excess of a wheel torque over its allowance (> 0: a breach)"),
    "wheel_speed": ("rad/s", "no", "largest absolute wheel speed"),
    "hw_norm": ("N m s", "no", "norm of the wheel momentum"),
    "mode_amp": ("", "optional", "largest modal amplitude |eta_j| (of mode j with mode_amp(j))"),
    "mode_rel": ("", "yes", "|eta_j| over its peak over the run"),
}
EVENTS = ("start", "end", "slew_start", "slew_end", "fault")

MARGIN_PREFIX = "margin_"
CRIT_PREFIX = "crit_t_"
MET_PREFIX = "met_"
_NAME_RE = re.compile(r"^[A-Za-z][A-Za-z0-9_]*$")
_KEYS = ("formula", "description", "falsify", "scale")


def _metric_names() -> set[str]:
    from dataclasses import fields as dc_fields

    from flexsat.metrics import Metrics, TrackingMetrics

    out = set()
    for f in dc_fields(Metrics):
        out.add(f.name)
    out |= {f"track_{f.name}" for f in dc_fields(TrackingMetrics)}
    return out


def _metric_ok(name: str, known: set[str]) -> bool:
    if name in known:
        return True
    m = re.match(r"^(.*)_(\d+)$", name)
    return bool(m and m.group(1) in known)


@dataclass(frozen=True)
class Requirement:
    """One named requirement: its formula (text and tree), description and role in the search."""

    name: str
    formula: str
    tree: Any = field(compare=False, repr=False)
    description: str = ""
    falsify: bool = True
    scale: float = 1.0
    unit: str = ""

    def describe(self) -> dict[str, Any]:
        return {"name": self.name, "formula": self.formula, "description": self.description,
                "falsify": self.falsify, "scale": self.scale, "unit": self.unit}

    def __str__(self) -> str:
        return f"{self.name}: {self.formula}"


@dataclass(frozen=True)
class Margin:
    """A requirement's verdict on one run: the signed margin (unit ``unit``, positive = met), whether it is met
    (the Boolean semantics, exact at a threshold) and the critical time (s)."""

    name: str
    margin: float
    met: bool
    crit_time: float
    unit: str
    scale: float = 1.0

    @property
    def normalised(self) -> float:
        return self.margin / self.scale


def _unit_of(tree, known_metrics: set[str]) -> str:
    units = set()
    for a in stl.atoms_of(tree):
        if a.term in SIGNALS:
            units.add(SIGNALS[a.term][0])
        else:
            units.add(_metric_unit(a.term))
    return units.pop() if len(units) == 1 else "mixed"


def _metric_unit(name: str) -> str:
    if name.startswith(("t_min", "t_speed", "t_saturation")) or "settle" in name:
        return "s"
    if name.endswith("_deg"):
        return "deg"
    if name in ("peak_torque", "peak_torque_cmd", "peak_up"):
        return "N m"
    if name.endswith("hw_norm") or name.startswith("final_hw") or name == "final_Hb_norm":
        return "N m s"
    return ""


def _check_tree(tree, where: str, known: set[str]) -> None:
    for a in stl.atoms_of(tree):
        if a.term in SIGNALS:
            arity = SIGNALS[a.term][1]
            if arity == "yes" and a.arg is None:
                raise ConfigError(f"{where}: signal {a.term} needs a parameter, e.g. {a.term}(1)")
            if arity == "no" and a.arg is not None:
                raise ConfigError(f"{where}: signal {a.term} takes no parameter")
            if a.term in ("mode_amp", "mode_rel") and a.arg is not None and (a.arg < 1 or a.arg != int(a.arg)):
                raise ConfigError(f"{where}: {a.term}({a.arg:g}): the mode number is an integer >= 1")
            if a.term == "rpe_arcsec" and not a.arg > 0:
                raise ConfigError(f"{where}: rpe_arcsec({a.arg:g}): the window must be > 0 s")
        elif _metric_ok(a.term, known):
            if a.arg is not None:
                raise ConfigError(f"{where}: metric {a.term} takes no parameter")
        else:
            import difflib

            m = difflib.get_close_matches(a.term, list(SIGNALS) + sorted(known), n=1, cutoff=0.6)
            hint = f" (did you mean '{m[0]}'?)" if m else f" (signals: {', '.join(SIGNALS)}; or a metric name)"
            raise ConfigError(f"{where}: unknown signal or metric {a.term!r}{hint}")
    for e in stl.events_of(tree):
        if e not in EVENTS:
            import difflib

            m = difflib.get_close_matches(e, EVENTS, n=1, cutoff=0.5)
            hint = f" (did you mean '{m[0]}'?)" if m else f" (events: {', '.join(EVENTS)})"
            raise ConfigError(f"{where}: unknown event {e!r}{hint}")


def _make(name: str, formula: str, where: str, known: set[str], *, description: str = "", falsify: bool = True,
          scale: float | None = None) -> Requirement:
    try:
        tree = stl.parse(formula)
    except stl.STLSyntaxError as exc:
        raise ConfigError(f"{where}: {exc} in {formula!r}") from None
    _check_tree(tree, where, known)
    if scale is None:
        th = [abs(a.value) for a in stl.atoms_of(tree)]
        scale = max(th) if th and max(th) > 0 else 1.0
    return Requirement(name=name, formula=formula, tree=tree, description=description, falsify=falsify,
                       scale=float(scale), unit=_unit_of(tree, known))


def parse_requirements(table: Any, source: str, section: str = "requirements") -> tuple[Requirement, ...]:
    """The requirements of a ``[requirements]`` table; every problem is a one-line :class:`ConfigError`."""
    if not isinstance(table, Mapping):
        raise ConfigError(f"{source}: '{section}' must be a table of name = \"formula\" entries")
    known = _metric_names()
    out = []
    for name, entry in table.items():
        where = f"{source}: {section}.{name}"
        if not _NAME_RE.match(name):
            raise ConfigError(f"{where}: a requirement name is letters, digits and _ (starting with a letter)")
        if isinstance(entry, str):
            out.append(_make(name, entry, where, known))
            continue
        if not isinstance(entry, Mapping):
            raise ConfigError(f"{where}: expected a formula string or a table {{ formula = \"...\" }}")
        for k in entry:
            if k not in _KEYS:
                import difflib

                m = difflib.get_close_matches(k, _KEYS, n=1, cutoff=0.6)
                hint = f" (did you mean '{m[0]}'?)" if m else f" (allowed: {', '.join(_KEYS)})"
                raise ConfigError(f"{source}: unknown key '{section}.{name}.{k}'{hint}")
        if "formula" not in entry:
            raise ConfigError(f"{source}: missing key '{section}.{name}.formula'")
        formula = entry["formula"]
        if not isinstance(formula, str):
            raise ConfigError(f"{where}.formula: must be a string, got {formula!r}")
        desc = entry.get("description", "")
        if not isinstance(desc, str):
            raise ConfigError(f"{where}.description: must be a string, got {desc!r}")
        fals = entry.get("falsify", True)
        if not isinstance(fals, bool):
            raise ConfigError(f"{where}.falsify: must be true or false, got {fals!r}")
        scale = entry.get("scale")
        if scale is not None and (isinstance(scale, bool) or not isinstance(scale, (int, float))
                                  or not math.isfinite(scale) or scale <= 0):
            raise ConfigError(f"{where}.scale: must be a number > 0, got {scale!r}")
        out.append(_make(name, formula, where, known, description=desc, falsify=fals, scale=scale))
    return tuple(out)


def requirements_from_file(path) -> tuple[Requirement, ...]:
    """The ``[requirements]`` of a scenario TOML file (empty when it has none; the file's own table only, not
    its ``base``'s)."""
    import tomllib
    from pathlib import Path

    p = Path(path)
    if p.suffix.lower() != ".toml" or not p.is_file():
        return ()
    try:
        doc = tomllib.loads(p.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError):
        return ()  # the scenario loader reports it
    if "requirements" not in doc:
        return ()
    return parse_requirements(doc["requirements"], str(p))


def _fmt(v: float) -> str:
    return repr(float(v))


def requirements_toml(reqs) -> str:
    """``[requirements]`` text that :func:`parse_requirements` reads back to the same requirements."""
    import json

    lines = ["[requirements]"]
    for r in reqs:
        lines.append(f"{r.name} = {{ formula = {json.dumps(r.formula)}, description = {json.dumps(r.description)}, "
                     f"falsify = {'true' if r.falsify else 'false'}, scale = {_fmt(r.scale)} }}")
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------------------------------------ evaluation


def _events(scn, t_end: float) -> dict[str, float]:
    from flexsat.guidance import build_reference

    ev = {"start": 0.0, "end": float(t_end), "fault": float(scn.faults.onset)}
    try:
        ref = build_reference(scn)
    except Exception:  # noqa: BLE001 - a reference that cannot be built has no slew events
        ref = None
    plan = getattr(ref, "plan", None)
    if plan is None and getattr(ref, "legs", None) and hasattr(ref.legs[-1], "plan"):
        plan = ref.legs[-1].plan
    if plan is not None:
        ev["slew_start"], ev["slew_end"] = float(plan.t_start), float(plan.t_end)
    return ev


def _metric_times(metrics: Mapping[str, float], t_end: float, events: Mapping[str, float]) -> dict[str, float]:
    """Critical times of the metrics: a settling time is its own value (``*_after_slew``: after the slew's end;
    the end of the run when it is ``inf``), a final value is the end of the run."""
    out = {}
    for k, v in metrics.items():
        if "settle" in k:
            t = float(v) + (events.get("slew_end", 0.0) if k.endswith("_after_slew") else 0.0)
            out[k] = t if math.isfinite(t) else t_end
        elif k.startswith("final") or k.startswith("track_final"):
            out[k] = t_end
    return out


class _Signals:
    """Signals of a :class:`~flexsat.sim.SimResult`, computed on demand."""

    def __init__(self, result, scn):
        self.r = result
        self.scn = scn

    def __call__(self, name: str, arg):
        r, scn = self.r, self.scn
        if name == "att_error_deg":
            return np.asarray(r.att_error_deg, float)
        if name == "ape_arcsec":
            return np.asarray(r.att_error_deg, float) * 3600.0
        if name == "euler_error_deg":
            eul = np.asarray(r.euler_deg, float)
            if scn.reference.kind != "regulate":
                from flexsat.metrics import target_error_euler_deg

                eul = target_error_euler_deg(scn, r.t, r.sigma_BN)
            return np.max(np.abs(eul), axis=1)
        if name == "rpe_arcsec":
            sig = r.sigma_BR if r.sigma_BR is not None else r.sigma_BN
            e = 4.0 * np.asarray(sig, float) * (180.0 / math.pi) * 3600.0  # small-angle error vector, arcsec
            t = np.asarray(r.t, float)
            c = np.vstack([np.zeros((1, 3)), np.cumsum(e, axis=0)])
            i0 = np.searchsorted(t, t - float(arg) - stl.TIME_TOL, side="left")
            k = np.arange(t.size)
            mean = (c[k + 1] - c[i0]) / (k + 1 - i0)[:, None]
            return np.linalg.norm(e - mean, axis=1)
        if name == "rate_deg_s":
            return np.degrees(np.linalg.norm(np.asarray(r.omega_BN_B, float), axis=1))
        if name == "wheel_torque":
            return np.max(np.abs(np.asarray(r.tau_w, float)), axis=1)
        if name == "wheel_torque_cmd":
            return np.max(np.abs(np.asarray(r.tau_cmd, float)), axis=1)
        if name == "torque_over_limit":
            # the test of flexsat.metrics.compute_metrics (torque_limit_breach), sample by sample: the delivered
            # torque over its allowance, the command over tau_max (1 + 1e-9); a - b > 0 exactly when a > b
            w = scn.wheels
            lim = w.tau_max
            allow = lim + float(np.max(np.abs(scn.faults.bias))) + 1e-6 * lim
            if w.friction != "none":
                allow += max(w.f_coulomb, w.f_static)
            allow = allow + w.b * np.max(np.abs(r.Omega), initial=0.0)
            a = np.max(np.abs(np.asarray(r.tau_w, float)), axis=1) - allow
            b = np.max(np.abs(np.asarray(r.tau_cmd, float)), axis=1) - lim * (1 + 1e-9)
            return np.maximum(a, b)
        if name == "wheel_speed":
            return np.max(np.abs(np.asarray(r.Omega, float)), axis=1)
        if name == "hw_norm":
            return np.linalg.norm(np.asarray(r.h_w, float), axis=1)
        if name in ("mode_amp", "mode_rel"):
            eta = np.abs(np.asarray(r.eta, float))
            if arg is None:
                return np.max(eta, axis=1) if eta.shape[1] else np.zeros(eta.shape[0])
            j = int(arg) - 1
            if j >= eta.shape[1]:
                raise ConfigError(f"{name}({int(arg)}): the scenario has {eta.shape[1]} mode(s)")
            if name == "mode_amp":
                return eta[:, j]
            peak = float(np.max(eta[:, j])) if eta.shape[0] else 0.0
            return eta[:, j] / peak if peak > 0 else np.zeros(eta.shape[0])
        raise KeyError(name)  # pragma: no cover - names are checked at parse time


def check_events(reqs, scn, source: str = "") -> None:
    """Raise :class:`ConfigError` when a requirement names an event the scenario does not have (a slew)."""
    ev = _events(scn, scn.sim.t_final)
    for r in reqs:
        missing = sorted(stl.events_of(r.tree) - set(ev))
        if missing:
            raise ConfigError(f"{source + ': ' if source else ''}requirements.{r.name}: the scenario has no "
                              f"{missing[0]} (its reference has no slew)")


def evaluate_requirements(reqs, result, metrics: Mapping[str, float] | None = None) -> list[Margin]:
    """Each requirement's :class:`Margin` on one run (``metrics``: :func:`flexsat.metrics.compute_metrics` of
    it as a dict; computed when not given)."""
    scn = result.scenario
    if metrics is None:
        from flexsat.metrics import compute_metrics

        metrics = compute_metrics(result, scn).as_dict()
    t = np.asarray(result.t, dtype=float)
    failed = (not getattr(result, "success", True)) or metrics.get("has_nan", 0.0) != 0.0 or t.size == 0
    if failed:
        t_stop = float(getattr(result, "t_stop", t[-1] if t.size else 0.0))
        return [Margin(r.name, -math.inf, False, t_stop, r.unit, r.scale) for r in reqs]
    t_end = float(scn.sim.t_final)
    events = _events(scn, t_end)
    trace = stl.Trace(t=t, signal=_Signals(result, scn), metrics=dict(metrics),
                      metric_times=_metric_times(metrics, t_end, events), events=events)
    out = []
    for r in reqs:
        missing = stl.events_of(r.tree) - set(trace.events)
        if missing:
            raise ConfigError(f"requirements.{r.name}: the scenario has no {sorted(missing)[0]} "
                              "(its reference has no slew)")
        rho, met, crit = stl.evaluate(r.tree, trace)
        out.append(Margin(r.name, rho, met, crit, r.unit, r.scale))
    return out


def margins_as_metrics(margins) -> dict[str, float]:
    """``margin_<name>``, ``crit_t_<name>`` and ``met_<name>`` (1 or 0) of each margin, as metric columns."""
    out: dict[str, float] = {}
    for m in margins:
        out[f"{MARGIN_PREFIX}{m.name}"] = float(m.margin)
        out[f"{CRIT_PREFIX}{m.name}"] = float(m.crit_time)
        out[f"{MET_PREFIX}{m.name}"] = 1.0 if m.met else 0.0
    return out


def objective(reqs, metrics: Mapping[str, float]) -> float:
    """The search's objective: the smallest dimensionless margin ``margin / scale`` over the requirements with
    ``falsify = true`` (from the metric columns of a run; ``-inf`` for a run without them)."""
    vals = []
    for r in reqs:
        if not r.falsify:
            continue
        v = metrics.get(f"{MARGIN_PREFIX}{r.name}", -math.inf)
        vals.append(-math.inf if v is None or math.isnan(v) else float(v) / r.scale)
    return min(vals) if vals else math.nan
