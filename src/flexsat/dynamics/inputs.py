"""Open-loop input schedules: piecewise-constant (zero-order-hold) plant inputs.

An :class:`InputSchedule` is a table of rows ``(t_k, u_s,k, L_k, u_p,k, m_k)``; row
``k`` is held on ``[t_k, t_{k+1})`` and the last row is held to the end of the
run (the run's end is the propagator's business, see
:func:`flexsat.dynamics.integrate.propagate`). The first row must be at
``t = 0``.

Signals (docs/model.md §2.2, §2.4, §16):

* ``us`` (n per row): wheel **motor** torque commands, N m, Basilisk sign: ``+u``
  spins wheel ``i`` up and pushes the hub by ``-u g_i``. They pass through the
  actuator model of the scenario (``ideal`` or ``dc_motor`` with its current loop,
  command limit and faults).
* ``L`` (3 per row): external body torque, N m, in B, added to the scenario's
  disturbance ``d(t)``.
* ``up`` (3 per row): external piezo inputs, added to the piezo loop's own
  feedback (if the loop is on) before saturation.
* ``mtb`` (3 per row): magnetorquer dipole in B, A m^2: the body dipole the rods
  deliver, the input the plant of ``simulate`` gets from the momentum law after
  its rod limits (its ``mmtb1..3`` log columns). Its torque is ``mtb x B_B`` in
  the scenario's field (``environment.magnetic_field``, which must not be
  ``none`` for a non-zero dipole), added to the residual dipole's.

CSV form (:func:`parse_inputs_csv`): a header line, then one row per change::

    t, us1, ..., us<n>, L1, L2, L3, up1, up2, up3, mtb1, mtb2, mtb3

``t`` and ``us1..us<n>`` are required; ``L1..L3``, ``up1..up3`` and ``mtb1..mtb3``
are optional, each group all-or-none (absent means zero). Column order is free; blank
lines and lines starting with ``#`` are ignored. Any problem raises
:class:`flexsat.errors.InputFileError` with a one-line message naming the
line and column.
"""

from __future__ import annotations

import csv
import io
import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flexsat.errors import InputFileError
from flexsat.params import ParameterError

__all__ = ["InputSchedule", "parse_inputs_csv", "read_inputs_csv", "inputs_to_csv"]


def _ro(a) -> np.ndarray:
    a = np.array(a, dtype=float, copy=True)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class InputSchedule:
    """Piecewise-constant open-loop inputs (module docstring).

    Attributes
    ----------
    t : (K,) row start times, s; strictly increasing, ``t[0] == 0``.
    us : (K, n) wheel motor torque commands, N m (Basilisk sign).
    L : (K, 3) external body torque in B, N m.
    up : (K, 3) external piezo inputs.
    mtb : (K, 3) magnetorquer dipole in B, A m^2 (``None``: zero).

    Raises
    ------
    ParameterError
        Wrong shapes, non-finite values, ``t`` not strictly increasing or not starting at 0.
    """

    t: np.ndarray
    us: np.ndarray
    L: np.ndarray
    up: np.ndarray
    mtb: np.ndarray | None = None

    def __post_init__(self):
        t = np.asarray(self.t, dtype=float)
        if t.ndim != 1 or t.shape[0] < 1:
            raise ParameterError("inputs.t", f"must be a non-empty 1-D array, got shape {t.shape}")
        K = t.shape[0]
        us = np.asarray(self.us, dtype=float)
        if us.ndim == 1 and K == 1:
            us = us.reshape(1, -1)
        if us.ndim != 2 or us.shape[0] != K:
            raise ParameterError("inputs.us", f"must have shape ({K}, n), got {us.shape}")
        if self.mtb is None:
            object.__setattr__(self, "mtb", np.zeros((K, 3)))
        for name in ("L", "up", "mtb"):
            a = np.asarray(getattr(self, name), dtype=float)
            if a.ndim == 1 and K == 1:
                a = a.reshape(1, -1)
            if a.shape != (K, 3):
                raise ParameterError(f"inputs.{name}", f"must have shape ({K}, 3), got {a.shape}")
            if not np.all(np.isfinite(a)):
                raise ParameterError(f"inputs.{name}", "must be finite")
            object.__setattr__(self, name, _ro(a))
        for name, a in (("t", t), ("us", us)):
            if not np.all(np.isfinite(a)):
                raise ParameterError(f"inputs.{name}", "must be finite")
        if t[0] != 0.0:
            raise ParameterError("inputs.t", f"must start at 0, got {t[0]!r}")
        if K > 1 and np.any(np.diff(t) <= 0):
            k = int(np.argmax(np.diff(t) <= 0)) + 1
            raise ParameterError("inputs.t", f"must be strictly increasing (t[{k}] = {t[k]!r} after {t[k - 1]!r})")
        object.__setattr__(self, "t", _ro(t))
        object.__setattr__(self, "us", _ro(us))

    # ---------------------------------------------------------------- construction
    @classmethod
    def from_arrays(cls, t, us, L=None, up=None, mtb=None) -> "InputSchedule":
        """Build from arrays; ``L``, ``up`` and ``mtb`` default to zero."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        K = t.shape[0]
        us = np.asarray(us, dtype=float).reshape(K, -1)
        L = np.zeros((K, 3)) if L is None else np.asarray(L, dtype=float).reshape(K, 3)
        up = np.zeros((K, 3)) if up is None else np.asarray(up, dtype=float).reshape(K, 3)
        mtb = np.zeros((K, 3)) if mtb is None else np.asarray(mtb, dtype=float).reshape(K, 3)
        return cls(t, us, L, up, mtb)

    @classmethod
    def constant(cls, n_wheels: int, us=None, L=None, up=None, mtb=None) -> "InputSchedule":
        """One row at ``t = 0`` held forever (zeros where not given)."""
        us = np.zeros(n_wheels) if us is None else np.asarray(us, dtype=float).reshape(n_wheels)
        return cls.from_arrays([0.0], us.reshape(1, n_wheels), L, up, mtb)

    @classmethod
    def zeros(cls, n_wheels: int) -> "InputSchedule":
        """No input at all (free motion, still subject to the scenario's disturbance)."""
        return cls.constant(n_wheels)

    # ---------------------------------------------------------------- queries
    @property
    def n_wheels(self) -> int:
        return int(self.us.shape[1])

    @property
    def n_rows(self) -> int:
        return int(self.t.shape[0])

    def index_at(self, t: float) -> int:
        """Row held at time ``t`` (``t_k <= t < t_{k+1}``; the last row after ``t_{K-1}``)."""
        return max(0, int(np.searchsorted(self.t, t, side="right")) - 1)

    def at(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(us, L, up, mtb)`` held at time ``t`` (contiguous copies)."""
        k = self.index_at(t)
        return (np.ascontiguousarray(self.us[k]), np.ascontiguousarray(self.L[k]), np.ascontiguousarray(self.up[k]),
                np.ascontiguousarray(self.mtb[k]))

    def change_times(self, t_final: float) -> np.ndarray:
        """Row times strictly inside ``(0, t_final)`` (the ZOH segment boundaries)."""
        return self.t[(self.t > 0.0) & (self.t < t_final)].copy()


# ------------------------------------------------------------------------ CSV

_COL = re.compile(r"^(us|L|up|mtb)(\d+)$")

#: The optional three-column groups of an inputs table (each all-or-none).
_GROUPS = ("L", "up", "mtb")


def _num(text: str, where: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise InputFileError(f"{where}: {text.strip()!r} is not a number") from None
    if not math.isfinite(v):
        raise InputFileError(f"{where}: value {text.strip()!r} is not finite")
    return v


def parse_inputs_csv(text: str, n_wheels: int, *, source: str = "<inputs>") -> InputSchedule:
    """Parse an inputs table (module docstring) for a plant with ``n_wheels`` wheels.

    Parameters
    ----------
    text : the CSV text.
    n_wheels : number of wheels of the scenario (``us1..us<n>`` must match exactly).
    source : name used in error messages (the file name).

    Raises
    ------
    InputFileError
        Empty table, missing / unknown / duplicate columns, wrong wheel count,
        wrong number of fields in a row, a non-numeric or non-finite value,
        ``t`` not starting at 0 or not strictly increasing. The message names the
        file, the line number (1-based, header included) and the column.
    """
    rows = []
    for lineno, raw in enumerate(io.StringIO(text), start=1):
        s = raw.strip()
        if not s or s.startswith("#"):
            continue
        fields = next(csv.reader([s]))
        rows.append((lineno, [f.strip() for f in fields]))
    if not rows:
        raise InputFileError(f"{source}: empty inputs table (expected a header line t, us1..us{n_wheels}, ...)")
    hline, header = rows[0]
    where_h = f"{source}: line {hline} (header)"
    seen: dict[str, int] = {}
    for i, name in enumerate(header):
        if name == "":
            raise InputFileError(f"{where_h}: column {i + 1} has an empty name")
        if name in seen:
            raise InputFileError(f"{where_h}: duplicate column {name!r}")
        seen[name] = i
        if name == "t":
            continue
        m = _COL.match(name)
        if m is None:
            raise InputFileError(
                f"{where_h}: unknown column {name!r} (allowed: t, us1..us{n_wheels}, L1..L3, up1..up3, mtb1..mtb3)"
            )
        kind, idx = m.group(1), int(m.group(2))
        lim = n_wheels if kind == "us" else 3
        if not 1 <= idx <= lim:
            if kind == "us":
                raise InputFileError(
                    f"{where_h}: column {name!r} but the scenario has {n_wheels} wheels (us1..us{n_wheels})"
                )
            raise InputFileError(f"{where_h}: unknown column {name!r} ({kind}1..{kind}3 only)")
    if "t" not in seen:
        raise InputFileError(f"{where_h}: missing column 't'")
    for j in range(1, n_wheels + 1):
        if f"us{j}" not in seen:
            raise InputFileError(f"{where_h}: missing column 'us{j}' (the scenario has {n_wheels} wheels)")
    groups = {}
    for kind in _GROUPS:
        have = [f"{kind}{i}" in seen for i in (1, 2, 3)]
        if any(have) and not all(have):
            miss = [f"{kind}{i}" for i in (1, 2, 3) if f"{kind}{i}" not in seen][0]
            raise InputFileError(f"{where_h}: missing column {miss!r} ({kind}1, {kind}2, {kind}3 go together)")
        groups[kind] = all(have)
    if len(rows) < 2:
        raise InputFileError(f"{source}: no data rows after the header")

    K = len(rows) - 1
    t = np.empty(K)
    us = np.zeros((K, n_wheels))
    L = np.zeros((K, 3))
    up = np.zeros((K, 3))
    mtb = np.zeros((K, 3))
    for r, (lineno, fields) in enumerate(rows[1:]):
        if len(fields) != len(header):
            raise InputFileError(f"{source}: line {lineno}: {len(fields)} fields, the header has {len(header)}")

        def val(name):
            return _num(fields[seen[name]], f"{source}: line {lineno}, column {name}")

        t[r] = val("t")
        for j in range(n_wheels):
            us[r, j] = val(f"us{j + 1}")
        for kind, arr in (("L", L), ("up", up), ("mtb", mtb)):
            if groups[kind]:
                for i in range(3):
                    arr[r, i] = val(f"{kind}{i + 1}")
        if r == 0 and t[0] != 0.0:
            raise InputFileError(f"{source}: line {lineno}, column t: the first row must be at t = 0, got {float(t[0])!r}")
        if r > 0 and not t[r] > t[r - 1]:
            raise InputFileError(
                f"{source}: line {lineno}, column t: times must increase strictly ({float(t[r])!r} after {float(t[r - 1])!r})"
            )
    return InputSchedule(t, us, L, up, mtb)


def read_inputs_csv(path, n_wheels: int) -> InputSchedule:
    """Read an inputs CSV file (:func:`parse_inputs_csv`); ``OSError`` if unreadable, :class:`InputFileError`
    naming the file if it is not UTF-8 text."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise InputFileError(f"{p}: not UTF-8 text (byte {exc.start}); an inputs table must be CSV text") from None
    return parse_inputs_csv(text, n_wheels, source=str(p))


def inputs_to_csv(schedule: InputSchedule) -> str:
    """The CSV text of a schedule (all columns, round-trip exact with ``%.17g``)."""
    n = schedule.n_wheels
    cols = ["t"] + [f"us{j + 1}" for j in range(n)] + ["L1", "L2", "L3", "up1", "up2", "up3", "mtb1", "mtb2", "mtb3"]
    data = np.column_stack([schedule.t, schedule.us, schedule.L, schedule.up, schedule.mtb])
    lines = [",".join(cols)]
    lines += [",".join(f"{v:.17g}" for v in row) for row in data]
    return "\n".join(lines) + "\n"
