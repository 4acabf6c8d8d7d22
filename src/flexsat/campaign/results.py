"""The campaign output folder: an incremental Parquet store that survives crashes.

Layout of ``DIR``::

    provenance.json            package version, campaign file (text + SHA-256), fingerprint, seed,
                               command, platform, one entry per session (start, end, executor)
    parts/part-*.parquet       one small table per finished chunk (the source of truth)
    parts/damaged/             parts found unreadable on --resume, set aside (their runs are redone)
    summary.parquet            all parts consolidated: one row per (index, variant), sorted
    trajectories/*.parquet     time histories of the worst / sampled runs, manifest.json

Every file is written to a temporary name in the same folder, flushed, fsync'ed
and renamed with :func:`os.replace` (atomic on POSIX and Windows), so a crash
or Ctrl-C leaves either the whole part or none of it: nothing that finished is
lost. Resuming reads the parts, skips their ``(index, variant)`` pairs and
drops duplicates (keeping the first part in name order) on consolidation.
Nothing is pickled.

Damage from outside (a disk filling up, a copy cut short) is repaired on resume,
with a warning naming the file: an unreadable part is moved into ``parts/damaged/``
and its runs are run again; an unreadable ``provenance.json`` is rebuilt from the
campaign file once the intact parts are checked to belong to it (the dispersed
values of their runs are recomputed and compared; the earlier session records are
lost).

Host information: by default ``provenance.json`` records the host name
(``platform.node``) and the command line and campaign file as given, absolute
paths included (where and how a folder was made). ``host_info=False`` (the CLI's
``--no-host-info``, or ``FLEXSAT_NO_HOST_INFO=1``) leaves the host name out and
reduces every absolute path to its file name, for folders that are shared; the
CPU, OS and package versions are always recorded.

This module is the campaign's storage layer; it writes only inside ``DIR``.
"""

from __future__ import annotations

import datetime as _dt
import json
import logging
import os
import platform
import sys
import uuid
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from flexsat.signals import with_units

from .cases import DISP_PREFIX, META_COLUMNS, METRIC_PREFIX, column_units
from .spec import Campaign, CampaignError

__all__ = ["ResultStore", "rows_to_table", "read_summary", "read_provenance", "read_trajectories",
           "platform_info", "host_info_default", "DamagedProvenanceError"]

log = logging.getLogger(__name__)

_PROVENANCE = "provenance.json"
_SUMMARY = "summary.parquet"
_PARTS = "parts"
_TRAJ = "trajectories"
_MANIFEST = "manifest.json"
_DAMAGED = "damaged"
_KIND = "flexsat-campaign"


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def _atomic_write_bytes(path: Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex[:8]}.tmp")
    with open(tmp, "wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def _atomic_write_json(path: Path, obj: Any) -> None:
    _atomic_write_bytes(path, (json.dumps(obj, indent=2, sort_keys=False, allow_nan=True) + "\n").encode("utf-8"))


def _atomic_write_table(path: Path, table) -> None:
    import pyarrow.parquet as pq

    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex[:8]}.tmp")
    pq.write_table(table, tmp, compression="zstd")
    with open(tmp, "rb+") as fh:
        os.fsync(fh.fileno())
    os.replace(tmp, path)


class DamagedProvenanceError(CampaignError):
    """``provenance.json`` exists but cannot be read as a campaign record."""


def host_info_default() -> bool:
    """Whether provenance records the host name and absolute paths: yes unless ``FLEXSAT_NO_HOST_INFO`` is set
    to something other than ``""`` or ``"0"``."""
    return os.environ.get("FLEXSAT_NO_HOST_INFO", "") in ("", "0")


def _without_paths(args: Sequence[str]) -> list[str]:
    """``args`` with every absolute path (also in ``--opt=/a/b``) reduced to its file name."""
    out = []
    for a in args:
        key, eq, val = a.partition("=") if a.startswith("-") else ("", "", a)
        if os.path.isabs(val):
            val = os.path.basename(val.rstrip("/\\")) or val
        out.append(f"{key}{eq}{val}")
    return out


def platform_info(host: bool = True) -> dict[str, str]:
    """Python, OS, CPU and the versions of the numerical stack (provenance); ``host``: with the host name."""
    import importlib.metadata as md

    vers = {}
    for pkg in ("numpy", "scipy", "numba", "pyarrow", "pandas", "matplotlib"):
        try:
            vers[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            vers[pkg] = "absent"
    info = {"python": sys.version.split()[0], "implementation": platform.python_implementation(),
            "platform": platform.platform(), "machine": platform.machine(), "processor": platform.processor(),
            "cpu_count": str(os.cpu_count()), **vers}
    if host:
        info["node"] = platform.node()
    return info


def _column_order(names: Iterable[str]) -> list[str]:
    names = list(names)
    meta = [c for c in META_COLUMNS if c in names]
    disp = sorted(c for c in names if c.startswith(DISP_PREFIX))
    metric = sorted(c for c in names if c.startswith(METRIC_PREFIX))
    rest = sorted(set(names) - set(meta) - set(disp) - set(metric))
    return meta + disp + metric + rest


def rows_to_table(rows: Sequence[dict], units: Mapping[str, str] | None = None):
    """A :class:`pyarrow.Table` of result rows, with fixed column types and order.

    ``index`` int64; ``variant``, ``seed_*``, ``status``, ``error`` strings; ``success`` bool;
    everything else float64 (missing values are null). ``units``: ``column -> unit``, written into each
    field's metadata (key ``unit``, as ``flexsat simulate`` writes ``trajectory.parquet``).
    """
    import pyarrow as pa

    names = _column_order({k for r in rows for k in r})
    types = {"index": pa.int64(), "variant": pa.string(), "seed_entropy": pa.string(),
             "seed_spawn_key": pa.string(), "status": pa.string(), "success": pa.bool_(), "error": pa.string()}
    arrays = []
    for n in names:
        typ = types.get(n, pa.float64())
        vals = [r.get(n) for r in rows]
        if typ == pa.float64():
            vals = [None if v is None else float(v) for v in vals]
        arrays.append(pa.array(vals, type=typ))
    table = pa.Table.from_arrays(arrays, names=names)
    return with_units(table, units) if units else table


def _concat(tables):
    import pyarrow as pa

    if not tables:
        return None
    t = pa.concat_tables(tables, promote_options="default")
    return t.select(_column_order(t.column_names))


def _dedupe_sorted(table, variant_order: Sequence[str] | None):
    """One row per (index, variant), first occurrence kept, sorted by index then variant order."""
    df = table.to_pandas()
    df = df.drop_duplicates(subset=["index", "variant"], keep="first")
    order = {v: i for i, v in enumerate(variant_order or sorted(df["variant"].unique()))}
    df = df.assign(_vr=df["variant"].map(lambda v: order.get(v, len(order))))
    df = df.sort_values(["index", "_vr", "variant"], kind="stable").drop(columns="_vr").reset_index(drop=True)
    return df


class ResultStore:
    """The output folder of one campaign (see the module docstring).

    Parameters
    ----------
    directory : the ``--out`` folder (created if missing).
    """

    def __init__(self, directory: str | Path):
        self.dir = Path(directory)
        self.parts_dir = self.dir / _PARTS
        self.summary_path = self.dir / _SUMMARY
        self.provenance_path = self.dir / _PROVENANCE
        self.trajectories_dir = self.dir / _TRAJ
        self.campaign: Campaign | None = None  # set by open(): the units of the dispersed columns

    def _units(self, names) -> dict[str, str]:
        return column_units(self.campaign, names) if self.campaign is not None else {}

    # ---------------------------------------------------------------- sessions
    def open(self, campaign: Campaign, *, resume: bool, command: Sequence[str] | None = None,
             executor: str = "", campaign_path: str | None = None, host_info: bool | None = None) -> dict:
        """Prepare the folder for a session and return the provenance record.

        A fresh folder gets a new ``provenance.json``. An existing campaign folder is
        continued only with ``resume=True`` and only if the campaign's fingerprint matches;
        otherwise :class:`CampaignError`. Stale temporary files are removed. On resume,
        unreadable parts are moved into ``parts/damaged/`` and a damaged ``provenance.json``
        is rebuilt when the intact parts belong to ``campaign`` (warnings name the files).
        ``host_info`` (default :func:`host_info_default`): record the host name and absolute
        paths.
        """
        from flexsat import __version__

        self.campaign = campaign
        host = host_info_default() if host_info is None else bool(host_info)
        cmd = list(command or [])
        session = {"started_utc": _now(), "finished_utc": None, "command": cmd if host else _without_paths(cmd),
                   "executor": executor, "runs": campaign.runs, "flexsat_version": __version__}
        prov = None
        damaged = None
        if self.provenance_path.exists():
            try:
                prov = read_provenance(self.dir)
            except DamagedProvenanceError as exc:
                if not resume:
                    raise CampaignError(f"{exc}; --resume rebuilds it from the campaign file if the parts "
                                        "belong to it, or use another --out folder") from None
                damaged = str(exc)
        elif resume and self.part_files():
            damaged = f"{self.provenance_path} is missing"
        if prov is not None:
            if not resume:
                raise CampaignError(f"{self.dir} already holds campaign {prov.get('campaign', {}).get('name')!r}; "
                                    "use --resume to continue it, or another --out folder")
            if prov.get("fingerprint") != campaign.fingerprint():
                old = prov.get("identity", {})
                new = campaign.identity()
                diff = sorted(k for k in set(old) | set(new) if old.get(k) != new.get(k))
                raise CampaignError(f"{self.dir} holds a different campaign (changed: {', '.join(diff) or '?'}); "
                                    "resume needs the same campaign file, use another --out folder")
            prov["sessions"].append(session)
            prov["campaign"]["runs"] = max(int(prov["campaign"].get("runs", 0)), campaign.runs)
        elif damaged is None and self.dir.exists() and any(p.name != ".DS_Store" for p in self.dir.iterdir()):
            raise CampaignError(f"{self.dir} is not empty and holds no campaign; use another --out folder")
        self.dir.mkdir(parents=True, exist_ok=True)
        self.parts_dir.mkdir(exist_ok=True)
        for stale in self.parts_dir.glob(".*.tmp"):
            stale.unlink()
        if resume:
            self._set_aside_damaged_parts()
        if prov is None:
            prov = self._new_provenance(campaign, session, campaign_path, host)
            if damaged is not None:
                n = self._check_parts_belong(campaign, damaged)
                prov["rebuilt"] = {"utc": session["started_utc"], "reason": damaged,
                                   "note": "rebuilt from the campaign file on resume; earlier sessions are lost"}
                checked = f"the {n} intact parts belong to this campaign" if n else "no parts to check"
                log.warning("%s; rebuilt it from the campaign file (%s; the records of earlier sessions are lost)",
                            damaged, checked)
        _atomic_write_json(self.provenance_path, prov)
        return prov

    def _new_provenance(self, campaign: Campaign, session: dict, campaign_path: str | None, host: bool) -> dict:
        import hashlib

        from flexsat import __version__

        path = campaign_path or campaign.source
        if not host and path and os.path.isabs(path):
            path = os.path.basename(path)
        return {
            "kind": _KIND,
            "format": 1,
            "flexsat_version": __version__,
            "created_utc": session["started_utc"],
            "fingerprint": campaign.fingerprint(),
            "master_seed": campaign.seed,
            "seeding": "run i: numpy.random.SeedSequence(master_seed, spawn_key=(i,)); dispersion d: "
                       "SeedSequence(master_seed, spawn_key=(i, zlib.crc32(d)))",
            "campaign": campaign.describe(),
            "campaign_file": {"path": path,
                              "sha256": hashlib.sha256(campaign.text.encode("utf-8")).hexdigest(),
                              "text": campaign.text},
            "identity": campaign.identity(),
            "variant_order": list(campaign.variant_names),
            "platform": platform_info(host),
            "host_info": host,
            "sessions": [session],
        }

    def _set_aside_damaged_parts(self) -> list[Path]:
        """Move every part that cannot be read as a result table into ``parts/damaged/``."""
        import pyarrow.parquet as pq

        moved = []
        for p in self.part_files():
            try:
                t = pq.read_table(p)
                missing = [c for c in ("index", "variant") if c not in t.column_names]
                if missing:
                    raise ValueError(f"no column {', '.join(missing)}")
                t.column("index").to_pylist()  # decodes the data pages, not only the footer
            except Exception as exc:  # any failure to read means the file is damaged
                dest_dir = self.parts_dir / _DAMAGED
                dest_dir.mkdir(exist_ok=True)
                dest = dest_dir / p.name
                if dest.exists():
                    dest = dest_dir / f"{p.stem}-{uuid.uuid4().hex[:8]}{p.suffix}"
                os.replace(p, dest)
                moved.append(dest)
                msg = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
                log.warning("unreadable part %s (%s) moved to %s; its runs are run again", p, msg, dest)
        return moved

    def _check_parts_belong(self, campaign: Campaign, damaged: str) -> int:
        """Check that the intact parts were made by ``campaign`` (variants, seeds, dispersed values).

        The dispersed values of the first run of every part are recomputed with
        :func:`flexsat.campaign.cases.build_case` (no simulation) and compared exactly: the
        same code path computed them. Returns the number of parts; raises :class:`CampaignError`.
        """
        import pyarrow.parquet as pq

        from .cases import build_case

        names = set(campaign.variant_names)
        parts = self.part_files()
        for p in parts:
            t = pq.read_table(p)
            row = {k: v[0] for k, v in t.slice(0, 1).to_pydict().items()}
            case = build_case(campaign, int(row["index"]))
            why = None
            if not set(t.column("variant").to_pylist()) <= names:
                why = "other variants"
            elif "seed_entropy" in row and row["seed_entropy"] != case.seed["seed_entropy"]:
                why = "another seed"
            else:
                got = {k: v for k, v in row.items() if k.startswith(DISP_PREFIX) and v is not None}
                if set(got) != set(case.values) or any(
                        not (got[k] == case.values[k] or (got[k] != got[k] and case.values[k] != case.values[k]))
                        for k in got):
                    why = f"dispersed values of run {row['index']} differ"
            if why:
                raise CampaignError(f"{damaged}, and the parts in {self.parts_dir} were not made by this campaign "
                                    f"({p.name}: {why}); use another --out folder")
        return len(parts)

    def close_session(self, **info) -> None:
        """Stamp the current session as finished (with ``info``: row counts, status counts...)."""
        prov = read_provenance(self.dir)
        prov["sessions"][-1].update({"finished_utc": _now(), **info})
        _atomic_write_json(self.provenance_path, prov)

    # ---------------------------------------------------------------- parts
    def part_files(self) -> list[Path]:
        return sorted(self.parts_dir.glob("part-*.parquet")) if self.parts_dir.is_dir() else []

    def _read_parts(self):
        import pyarrow.parquet as pq

        tables = []
        for p in self.part_files():
            try:
                tables.append(pq.read_table(p))
            except Exception as exc:  # an unreadable part is ignored: its runs are simply redone
                log.warning("ignoring unreadable part %s: %s", p, exc)
        return tables

    def done_pairs(self) -> set[tuple[int, str]]:
        """``(index, variant)`` pairs already stored in parts."""
        out: set[tuple[int, str]] = set()
        for t in self._read_parts():
            out.update(zip(t.column("index").to_pylist(), t.column("variant").to_pylist()))
        return out

    def write_part(self, rows: Sequence[dict]) -> Path | None:
        """Store the rows of one finished chunk atomically; returns the part's path."""
        if not rows:
            return None
        idx = [r["index"] for r in rows]
        path = self.parts_dir / f"part-{min(idx):09d}-{max(idx):09d}-{uuid.uuid4().hex[:10]}.parquet"
        names = {k for r in rows for k in r}
        _atomic_write_table(path, rows_to_table(rows, self._units(names)))
        return path

    def consolidate(self, variant_order: Sequence[str] | None = None):
        """Write ``summary.parquet`` from all parts (deduplicated, sorted); return it as a DataFrame."""
        import pyarrow as pa

        t = _concat(self._read_parts())
        if t is None:
            return None
        df = _dedupe_sorted(t, variant_order)
        table = pa.Table.from_pandas(df, schema=t.schema, preserve_index=False)
        table = with_units(table, self._units(table.column_names))
        _atomic_write_table(self.summary_path, table)
        return df

    # ---------------------------------------------------------------- trajectories
    def trajectory_path(self, index: int, variant: str) -> Path:
        return self.trajectories_dir / f"run-{index:09d}-{variant}.parquet"

    def write_trajectory(self, index: int, variant: str, df) -> Path:
        import pyarrow as pa

        self.trajectories_dir.mkdir(parents=True, exist_ok=True)
        from flexsat import signals

        path = self.trajectory_path(index, variant)
        units = dict(getattr(df, "attrs", {}).get("units") or signals.units(signals.SIM_SIGNALS, list(df.columns)))
        _atomic_write_table(path, with_units(pa.Table.from_pandas(df, preserve_index=False), units))
        return path

    def write_manifest(self, entries: list[dict]) -> None:
        self.trajectories_dir.mkdir(parents=True, exist_ok=True)
        _atomic_write_json(self.trajectories_dir / _MANIFEST, {"trajectories": entries})


def read_provenance(directory: str | Path) -> dict:
    """The ``provenance.json`` of a campaign folder."""
    p = Path(directory) / _PROVENANCE
    if not p.is_file():
        raise CampaignError(f"{directory} is not a campaign folder (no {_PROVENANCE})")
    try:
        prov = json.loads(p.read_bytes().decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise DamagedProvenanceError(f"{p} is damaged ({type(exc).__name__}: {exc})") from None
    bad = None
    if not isinstance(prov, dict) or prov.get("kind") != _KIND:
        bad = "not a flexsat campaign record"
    elif not isinstance(prov.get("sessions"), list) or not isinstance(prov.get("campaign"), dict) \
            or not isinstance(prov.get("fingerprint"), str):
        bad = "fields missing"
    if bad:
        raise DamagedProvenanceError(f"{p} is damaged ({bad})")
    return prov


def read_summary(directory: str | Path):
    """The summary table of a campaign folder as a DataFrame.

    Uses ``summary.parquet`` when it is at least as new as every part, else consolidates the
    parts in memory (an interrupted campaign can be inspected before it is resumed). The columns' units
    (the Parquet field metadata) are in ``DataFrame.attrs["units"]``.
    """
    import pyarrow.parquet as pq

    store = ResultStore(directory)
    parts = store.part_files()
    if store.summary_path.is_file() and all(
        p.stat().st_mtime_ns <= store.summary_path.stat().st_mtime_ns for p in parts
    ):
        try:
            t = pq.read_table(store.summary_path)
        except Exception as exc:  # a truncated or overwritten file: name it (any reader error means damaged)
            raise CampaignError(f"{store.summary_path} is damaged ({type(exc).__name__}: "
                                f"{' '.join(str(exc).split())[:200]}); delete it and the summary is rebuilt from "
                                "the parts") from None
        df = t.to_pandas()
        df.attrs["units"] = _units_of(t)
        return df
    t = _concat(store._read_parts())
    if t is None:
        raise CampaignError(f"{directory} holds no results yet")
    try:
        order = read_provenance(directory).get("variant_order")
    except CampaignError:
        order = None
    df = _dedupe_sorted(t, order)
    df.attrs["units"] = _units_of(t)
    return df


def _units_of(table) -> dict[str, str]:
    """``column -> unit`` from the field metadata of a table."""
    return {f.name: f.metadata[b"unit"].decode() for f in table.schema if f.metadata and b"unit" in f.metadata}


def read_trajectories(directory: str | Path) -> list[dict]:
    """Manifest entries of saved trajectories, each with its DataFrame under ``"data"`` (if saved)."""
    import pandas as pd

    tdir = Path(directory) / _TRAJ
    mf = tdir / _MANIFEST
    if not mf.is_file():
        return []
    entries = json.loads(mf.read_text(encoding="utf-8"))["trajectories"]
    for e in entries:
        f = e.get("file")
        e["data"] = pd.read_parquet(tdir / f) if f and (tdir / f).is_file() else None
    return entries


def finite_or_none(x) -> float | None:
    """JSON-friendly float (``None`` for NaN)."""
    x = float(x)
    return None if np.isnan(x) else x
