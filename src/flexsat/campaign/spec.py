"""Campaign files: the TOML model of a Monte Carlo robustness campaign, its loader and its validation.

A campaign file::

    [campaign]
    name = "s2_robustness"
    description = "Faults, +-30 % inertia, random attitude up to 90 deg"
    scenario = "S2"                 # built-in scenario name, or a scenario .toml path (relative to this file)
    runs = 500
    seed = 20250101                 # master seed (non-negative integer)
    chunk_size = 4                  # optional: runs per work unit (default: automatic)

    [overrides.sim]                 # optional: any scenario section, merged like a scenario file
    t_final = 100.0

    [[variant]]                     # at least one; all see the same dispersed case per run
    name = "hybrid"
    [[variant]]
    name = "hybrid_no_eso"
    controller = { eso = false }    # overrides of [controller], [baseline], [piezo] or [fdir]
    [[variant]]
    name = "baseline"
    kind = "baseline"               # shorthand for controller = { kind = "baseline" }
    [[variant]]                     # your own controller (docs/controllers.md); its module must be
    name = "my_pd"                  # importable here and on every worker (installed, or on PYTHONPATH)
    kind = "python"
    controller = { entry = "my_package.control:PD", options = { omega_n = 0.1 } }

    [requirements]                  # all must be met (and the run must be ok): docs/verification.md
    settle = "settle_time <= 60"    # margin 60 - settle_time, s
    final_error = "final_error_deg <= 0.1"
    torque = { formula = "always (torque_over_limit <= 0)", falsify = false }
    pointing = "always[60, end] (att_error_deg <= 0.1)"

    [success]                       # the older form, still read: metric thresholds, all must hold;
    settle_time = { le = 60.0 }     # NaN fails every test

    [dispersion.inertia_scale]      # see flexsat.campaign.dispersions for every kind and key
    dist = "uniform"
    low = 0.7
    high = 1.3

    [dispersion.attitude]
    mode = "random_axis"
    angle_deg = { dist = "uniform", low = 0.0, high = 90.0 }

    [output]                        # optional
    worst = 5                       # trajectories of the K worst runs per variant
    rank_by = "final_error_deg"     # metric that ranks runs (failed runs rank worst)
    rank_order = "desc"             # "desc": larger is worse
    sample = 20                     # trajectories of the first S valid runs (error envelopes)
    trajectory_dt_log = 0.1         # s, log period of the saved trajectories
    percentiles_of = ["settle_time", "peak_torque", "peak_eta", "final_error_deg"]
    cdf_metric = "settle_time"

Each requirement adds the metric columns ``margin_<name>`` (its signed margin, positive = met),
``crit_t_<name>`` (its critical time, s) and ``met_<name>`` (1 or 0) to every row, and the success test
``met_<name> == 1`` (:func:`flexsat.campaign.cases.default_run_function` computes them).

Every unknown key is an error (:class:`flexsat.errors.ConfigError`, one line naming
the file and the dotted key). The base scenario, the overrides and each variant
go through :func:`flexsat.config.scenario_from_dict`, so they obey the scenario
file rules and are validated.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

from flexsat.errors import ConfigError, FlexsatError
from flexsat.params import Scenario

from .dispersions import APPLY_ORDER, Dispersion, check_effective, parse_dispersion

__all__ = [
    "CampaignError",
    "Campaign",
    "Variant",
    "Criterion",
    "OutputPlan",
    "load_campaign",
    "loads_campaign",
    "known_metric_names",
    "VARIANT_SECTIONS",
]

#: Scenario sections a variant may override: what the controller is, never what the plant is.
#: (fdir, sensor_fdir: flight software too, docs/fdir.md)
VARIANT_SECTIONS = ("controller", "baseline", "piezo", "fdir", "sensor_fdir")
_NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.+-]*$")
_OPS = {"le": "<=", "lt": "<", "ge": ">=", "gt": ">", "eq": "=="}
DEFAULT_PERCENTILES_OF = ("settle_time", "peak_torque", "peak_eta", "final_error_deg")


class CampaignError(FlexsatError):
    """A campaign cannot run or resume (output folder in use, changed campaign, ...)."""


@dataclass(frozen=True)
class Criterion:
    """One success test ``metrics[metric] <op> value``; a missing or NaN metric fails it."""

    metric: str
    op: str  # le | lt | ge | gt | eq
    value: float

    def passes(self, metrics: Mapping[str, float]) -> bool:
        x = metrics.get(self.metric)
        if x is None or math.isnan(x):
            return False
        v = self.value
        return {"le": x <= v, "lt": x < v, "ge": x >= v, "gt": x > v, "eq": x == v}[self.op]

    def __str__(self) -> str:
        return f"{self.metric} {_OPS[self.op]} {self.value:g}"


@dataclass(frozen=True)
class Variant:
    """A controller variant: a name, its overrides, and the base scenario with them applied."""

    name: str
    description: str
    overrides: dict
    scenario: Scenario

    def apply_to(self, dispersed: Scenario) -> Scenario:
        """The variant's sections on a dispersed case (dispersions never touch these sections)."""
        return dataclasses.replace(dispersed, **{s: getattr(self.scenario, s) for s in VARIANT_SECTIONS})


@dataclass(frozen=True)
class OutputPlan:
    """What to keep beyond the summary table (``[output]``)."""

    worst: int = 5
    rank_by: str = "final_error_deg"
    rank_order: str = "desc"
    sample: int = 0
    trajectory_dt_log: float | None = None
    percentiles_of: tuple[str, ...] = DEFAULT_PERCENTILES_OF
    cdf_metric: str = "settle_time"


@dataclass(frozen=True, eq=False)
class Campaign:
    """A parsed, validated campaign file.

    ``base`` is the base scenario with ``[overrides]`` applied; ``dispersions`` are in
    :data:`~flexsat.campaign.dispersions.APPLY_ORDER`.
    """

    name: str
    description: str
    scenario_ref: str
    base: Scenario
    runs: int
    seed: int
    variants: tuple[Variant, ...]
    dispersions: tuple[Dispersion, ...]
    success: tuple[Criterion, ...]
    output: OutputPlan = field(default_factory=OutputPlan)
    requirements: tuple = ()
    chunk_size: int | None = None
    overrides: dict = field(default_factory=dict)
    source: str = "<string>"
    text: str = ""

    @property
    def variant_names(self) -> tuple[str, ...]:
        return tuple(v.name for v in self.variants)

    def variant(self, name: str) -> Variant:
        for v in self.variants:
            if v.name == name:
                return v
        raise ConfigError(f"{self.source}: no variant {name!r} (have: {', '.join(self.variant_names)})")

    def with_runs(self, runs: int) -> "Campaign":
        """The same campaign with another number of runs (``--runs``)."""
        if isinstance(runs, bool) or not isinstance(runs, int) or runs < 1:
            raise ConfigError(f"runs must be a positive integer, got {runs!r}")
        return dataclasses.replace(self, runs=runs)

    def identity(self) -> dict[str, Any]:
        """Everything that determines the rows of the summary table, as plain JSON data.

        Excludes ``runs`` (a campaign may be extended), ``chunk_size``, ``output`` and the
        descriptions. Used to refuse resuming a folder with a different campaign.
        """
        from flexsat.config import scenario_to_dict

        return {
            "format": 1,
            "name": self.name,
            "seed": self.seed,
            "base": scenario_to_dict(self.base),
            "variants": [
                {"name": v.name, **{s: scenario_to_dict(v.scenario)[s] for s in VARIANT_SECTIONS}}
                for v in self.variants
            ],
            "dispersions": [{"kind": d.name, **d.describe()} for d in self.dispersions],
            "success": [dataclasses.asdict(c) for c in self.success],
            **({"requirements": [r.describe() for r in self.requirements]} if self.requirements else {}),
        }

    def fingerprint(self) -> str:
        """SHA-256 of the canonical JSON of :meth:`identity`."""
        blob = json.dumps(self.identity(), sort_keys=True, separators=(",", ":"), allow_nan=True)
        return hashlib.sha256(blob.encode("utf-8")).hexdigest()

    def describe(self) -> dict[str, Any]:
        """Plain-JSON summary for provenance and the report."""
        return {
            "name": self.name,
            "description": self.description,
            "scenario": self.scenario_ref,
            "runs": self.runs,
            "seed": self.seed,
            "variants": [{"name": v.name, "description": v.description, "overrides": v.overrides}
                         for v in self.variants],
            "dispersions": {d.name: d.describe() for d in self.dispersions},
            "success": [str(c) for c in self.success if not c.metric.startswith("met_")]
                       + [f"{r.name}: {r.formula}" for r in self.requirements],
            "requirements": [r.describe() for r in self.requirements],
            "output": dataclasses.asdict(self.output),
            "overrides": self.overrides,
        }


# --------------------------------------------------------------------------------------------
# loading
# --------------------------------------------------------------------------------------------


def known_metric_names() -> set[str] | None:
    """Metric names the default run function returns (:class:`flexsat.metrics.Metrics`, and for a scenario
    with a reference other than ``regulate`` the :class:`flexsat.metrics.TrackingMetrics` as ``track_<name>``).

    Tuple-valued fields appear as ``name_1``, ``name_2``, ...: any ``name_<k>`` is accepted.
    """
    try:
        from flexsat.metrics import METRIC_UNITS, Metrics, TrackingMetrics
    except ImportError:  # pragma: no cover - metrics is part of the package
        return None
    track = {f"track_{f.name}" for f in dataclasses.fields(TrackingMetrics)}
    hold = {k for k in METRIC_UNITS if k.startswith(("hold_", "ape_", "rpe_", "knowledge_")) or k == "T_jit_max"}
    return {f.name for f in dataclasses.fields(Metrics)} | track | hold


def _metric_known(name: str, known: set[str] | None) -> bool:
    if known is None or name in known:
        return True
    m = re.match(r"^(.*)_(\d+)$", name)
    return bool(m and m.group(1) in known)


def _keys(table: Mapping, allowed: tuple[str, ...], where: str, source: str) -> None:
    for k in table:
        if k not in allowed:
            import difflib

            m = difflib.get_close_matches(k, allowed, n=1, cutoff=0.6)
            hint = f" (did you mean '{m[0]}'?)" if m else f" (allowed: {', '.join(allowed)})"
            raise ConfigError(f"{source}: unknown key '{where}{k}'{hint}")


def _typed(table: Mapping, key: str, typ, where: str, source: str, *, required: bool = False, default=None):
    if key not in table:
        if required:
            raise ConfigError(f"{source}: missing key '{where}{key}'")
        return default
    v = table[key]
    ok = isinstance(v, typ) and not (typ in (int, float, (int, float)) and isinstance(v, bool))
    if not ok:
        tn = {int: "an integer", str: "a string", float: "a number", (int, float): "a number",
              dict: "a table", list: "an array", bool: "a boolean"}.get(typ, str(typ))
        raise ConfigError(f"{source}: '{where}{key}' must be {tn}, got {v!r}")
    return v


def _deep_merge(a: Mapping, b: Mapping) -> dict:
    out = {k: (dict(v) if isinstance(v, Mapping) else v) for k, v in a.items()}
    for k, v in b.items():
        if isinstance(v, Mapping) and isinstance(out.get(k), Mapping):
            out[k] = _deep_merge(out[k], v)
        else:
            out[k] = v
    return out


def _resolve_ref(ref: str, base_dir: Path, source: str) -> str:
    from flexsat.config import builtin_names

    if ref in builtin_names():
        return ref
    if ref.endswith(".toml"):
        p = (base_dir / ref).resolve()
        if not p.is_file():
            raise ConfigError(f"{source}: campaign.scenario: no such file {str(p)!r}")
        return str(p)
    raise ConfigError(f"{source}: campaign.scenario: {ref!r} is neither a built-in scenario "
                      f"({', '.join(builtin_names())}) nor a .toml path")


def _check_user_controller(scn: Scenario, where: str) -> None:
    """A ``controller.kind = "python"`` variant: its entry imports and builds with its options, once
    (:func:`flexsat.control.plugin.check_python_controller`); the workers import it again by name."""
    from flexsat.control.plugin import check_python_controller
    from flexsat.params import ParameterError

    try:
        check_python_controller(scn)
    except ParameterError as exc:
        raise ParameterError(exc.field, f"{exc.reason} (in {where})") from None


def loads_campaign(text: str, source: str = "<string>", *, base_dir: str | Path = ".",
                   metric_names: set[str] | None | bool = True) -> Campaign:
    """Parse campaign TOML ``text``; scenario paths are relative to ``base_dir``.

    Parameters
    ----------
    metric_names : names that success criteria and ``[output]`` may reference. ``True``
        (default): :func:`known_metric_names`; ``None`` or ``False``: not checked (a custom run
        function); a set: those names.

    Raises
    ------
    ConfigError : syntax errors, unknown keys, wrong types, a dispersion that cannot act.
    ParameterError : the base scenario with overrides, or a variant, fails validation.
    """
    from flexsat.config import scenario_from_dict

    known = known_metric_names() if metric_names is True else (metric_names or None)
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{source}: TOML syntax error: {exc}") from None
    _keys(doc, ("campaign", "overrides", "variant", "success", "requirements", "dispersion", "output"), "",
          source)

    c = _typed(doc, "campaign", dict, "", source, required=True)
    _keys(c, ("name", "description", "scenario", "runs", "seed", "chunk_size"), "campaign.", source)
    name = _typed(c, "name", str, "campaign.", source, required=True)
    if not _NAME_RE.match(name):
        raise ConfigError(f"{source}: campaign.name {name!r} must be letters, digits and _ . + - only")
    description = _typed(c, "description", str, "campaign.", source, default="")
    ref = _typed(c, "scenario", str, "campaign.", source, required=True)
    runs = _typed(c, "runs", int, "campaign.", source, required=True)
    if runs < 1:
        raise ConfigError(f"{source}: campaign.runs must be >= 1, got {runs}")
    seed = _typed(c, "seed", int, "campaign.", source, required=True)
    if seed < 0:
        raise ConfigError(f"{source}: campaign.seed must be >= 0, got {seed}")
    chunk = _typed(c, "chunk_size", int, "campaign.", source)
    if chunk is not None and chunk < 1:
        raise ConfigError(f"{source}: campaign.chunk_size must be >= 1, got {chunk}")

    resolved = _resolve_ref(ref, Path(base_dir), source)
    overrides = _typed(doc, "overrides", dict, "", source, default={})
    for k in ("name", "description", "base"):
        if k in overrides:
            raise ConfigError(f"{source}: unknown key 'overrides.{k}' (overrides take scenario sections only)")
    base = scenario_from_dict({"base": resolved, **overrides}, f"{source} [overrides]")

    # variants
    vs = _typed(doc, "variant", list, "", source, required=True)
    if not vs:
        raise ConfigError(f"{source}: at least one [[variant]] is needed")
    variants = []
    seen = set()
    for i, v in enumerate(vs):
        where = f"variant[{i}]."
        if not isinstance(v, dict):
            raise ConfigError(f"{source}: 'variant[{i}]' must be a table")
        _keys(v, ("name", "description", "kind") + VARIANT_SECTIONS, where, source)
        vname = _typed(v, "name", str, where, source, required=True)
        if not _NAME_RE.match(vname):
            raise ConfigError(f"{source}: {where}name {vname!r} must be letters, digits and _ . + - only")
        if vname in seen:
            raise ConfigError(f"{source}: duplicate variant name {vname!r}")
        seen.add(vname)
        ov = {s: _typed(v, s, dict, where, source) for s in VARIANT_SECTIONS if s in v}
        if "kind" in v:
            kind = _typed(v, "kind", str, where, source)
            if "kind" in ov.get("controller", {}):
                raise ConfigError(f"{source}: {where}kind and {where}controller.kind both given")
            ov["controller"] = {**ov.get("controller", {}), "kind": kind}
        vscn = scenario_from_dict({"base": resolved, **_deep_merge(overrides, ov)},
                                  f"{source} [variant {vname}]")
        if vscn.controller.kind == "python":  # a user controller: its entry must resolve before any run
            _check_user_controller(vscn, f"{source} [variant {vname}]")
        variants.append(Variant(name=vname, description=_typed(v, "description", str, where, source, default=""),
                                overrides=ov, scenario=vscn))

    # success criteria
    success = []
    for metric, crit in _typed(doc, "success", dict, "", source, default={}).items():
        where = f"success.{metric}."
        if not isinstance(crit, dict) or not crit:
            raise ConfigError(f"{source}: 'success.{metric}' must be a table like {{ le = 1.0 }}")
        if not _metric_known(metric, known):
            raise ConfigError(f"{source}: 'success.{metric}': unknown metric (known: {', '.join(sorted(known))})")
        _keys(crit, tuple(_OPS), where, source)
        for op, val in crit.items():
            if isinstance(val, bool) or not isinstance(val, (int, float)) or math.isnan(val):
                raise ConfigError(f"{source}: '{where}{op}' must be a number, got {val!r}")
            success.append(Criterion(metric=metric, op=op, value=float(val)))

    # requirements (docs/verification.md): each one's met_<name> == 1 is a success test
    requirements = ()
    if "requirements" in doc:
        from flexsat.verification.requirements import check_events, parse_requirements

        requirements = parse_requirements(doc["requirements"], source)
        if not requirements:
            raise ConfigError(f"{source}: [requirements] is empty (give at least one name = \"formula\")")
        for r in requirements:
            if any(c.metric == f"met_{r.name}" for c in success):
                raise ConfigError(f"{source}: requirements.{r.name}: the name is taken")
            success.append(Criterion(metric=f"met_{r.name}", op="eq", value=1.0))
        check_events(requirements, base, source)
        if known is not None:
            from flexsat.verification.requirements import CRIT_PREFIX, MARGIN_PREFIX, MET_PREFIX

            known = set(known) | {p + r.name for r in requirements for p in (MARGIN_PREFIX, CRIT_PREFIX, MET_PREFIX)}

    # dispersions
    dtab = _typed(doc, "dispersion", dict, "", source, default={})
    disps = {}
    for kind, table in dtab.items():
        disps[kind] = parse_dispersion(kind, table, f"{source}: dispersion.{kind}")
    for kind, d in disps.items():
        check_effective(d, base, set(disps), f"{source}: dispersion.{kind}")
    ordered = tuple(disps[k] for k in APPLY_ORDER if k in disps)
    ordered += tuple(d for k, d in disps.items() if k not in APPLY_ORDER)  # field paths: after, in file order

    # output plan
    o = _typed(doc, "output", dict, "", source, default={})
    _keys(o, tuple(f.name for f in dataclasses.fields(OutputPlan)), "output.", source)
    plan = OutputPlan()
    kw: dict[str, Any] = {}
    for k in ("worst", "sample"):
        if k in o:
            kw[k] = _typed(o, k, int, "output.", source)
            if kw[k] < 0:
                raise ConfigError(f"{source}: output.{k} must be >= 0")
    for k in ("rank_by", "cdf_metric"):
        if k in o:
            kw[k] = _typed(o, k, str, "output.", source)
            if not _metric_known(kw[k], known):
                raise ConfigError(f"{source}: 'output.{k}': unknown metric {kw[k]!r}")
    if "rank_order" in o:
        kw["rank_order"] = _typed(o, "rank_order", str, "output.", source)
        if kw["rank_order"] not in ("asc", "desc"):
            raise ConfigError(f"{source}: output.rank_order must be 'asc' or 'desc'")
    if "trajectory_dt_log" in o:
        kw["trajectory_dt_log"] = float(_typed(o, "trajectory_dt_log", (int, float), "output.", source))
        if not kw["trajectory_dt_log"] > 0:
            raise ConfigError(f"{source}: output.trajectory_dt_log must be > 0")
        from flexsat.config import validate_scenario
        from flexsat.params import ParameterError

        try:
            validate_scenario(dataclasses.replace(base, sim=dataclasses.replace(base.sim,
                                                                                dt_log=kw["trajectory_dt_log"])))
        except ParameterError as exc:
            head = f"{source}: output.trajectory_dt_log = {kw['trajectory_dt_log']:g}"
            errors = getattr(exc, "errors", None) or [exc]
            if len(errors) == 1:
                raise ConfigError(f"{head}: {errors[0]}") from None
            from flexsat.config import ConfigErrors

            raise ConfigErrors([f"{head}: {e}" for e in errors]) from None
    if "percentiles_of" in o:
        lst = _typed(o, "percentiles_of", list, "output.", source)
        for m in lst:
            if not isinstance(m, str) or not _metric_known(m, known):
                raise ConfigError(f"{source}: output.percentiles_of: unknown metric {m!r}")
        kw["percentiles_of"] = tuple(lst)
    plan = dataclasses.replace(plan, **kw)

    return Campaign(name=name, description=description, scenario_ref=ref, base=base, runs=runs, seed=seed,
                    variants=tuple(variants), dispersions=ordered, success=tuple(success), output=plan,
                    requirements=requirements, chunk_size=chunk, overrides=overrides, source=source, text=text)


def load_campaign(path: str | Path, *, metric_names: set[str] | None | bool = True) -> Campaign:
    """Read a campaign file (scenario paths relative to the file); see :func:`loads_campaign`."""
    p = Path(path)
    data = p.read_bytes()
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        raise CampaignError(f"{p}: not UTF-8 text (byte 0x{data[exc.start]:02x} on line {line}); "
                            "save the campaign file as UTF-8") from None
    return loads_campaign(text, str(p), base_dir=p.parent, metric_names=metric_names)
