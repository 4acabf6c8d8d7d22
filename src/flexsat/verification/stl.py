"""A small signal temporal logic (STL): the requirement language, its parser and its robustness monitor.

The language (docs/verification.md)::

    formula  := implies
    implies  := or ('implies' or)?
    or       := and ('or' and)*
    and      := unary ('and' unary)*
    unary    := 'not' unary | temporal | '(' formula ')' | atom
    temporal := ('always' | 'eventually') interval? '(' formula ')'      # G, F are synonyms
    interval := '[' time ',' time ']'
    time     := number | event | event ('+' | '-') number                 # s
    atom     := term cmp number                                           # cmp: <= < >= > ==
    term     := name | name '(' number ')'                                # a signal, a metric, rpe(1.0)

Times are in seconds; an interval ``[a, b]`` at time ``t`` covers the logged samples ``t + a <= s <= t + b``
(a sample within :data:`TIME_TOL` s of a bound counts as inside). An *event* (``start``, ``end``,
``slew_start``, ``slew_end``, ``fault``: whatever the evaluation supplies) stands for its time measured from the
start of the run, so ``always[slew_end + 20, end] (...)`` at the top level (evaluated at the run's start) means
"from 20 s after the slew to the end".

Quantitative semantics (the robustness ``rho``, a signed margin in the signal's unit, positive = met), the
standard discrete-time STL semantics of Donzé and Maler (2010), evaluated at every logged sample ``t_k``:

* ``x <= c``, ``x < c``: ``c - x(t_k)``; ``x >= c``, ``x > c``: ``x(t_k) - c``; ``x == c``: ``-|x(t_k) - c|``;
* ``not p``: ``-rho_p``; ``p and q``: ``min``; ``p or q``: ``max``; ``p implies q``: ``max(-rho_p, rho_q)``;
* ``always[a, b] p``: the minimum of ``rho_p`` over the window, ``eventually[a, b] p``: the maximum (a window
  that runs past the end of the log is cut at the last sample; an empty window gives ``+inf`` for always and
  ``-inf`` for eventually, the identities of min and max).

Alongside ``rho``, the monitor carries the Boolean semantics exactly (``x <= c`` is ``x(t_k) <= c``, a NaN
sample satisfies no comparison) and the *critical time*: the sample time whose value decides ``rho`` (the
argument of the minimum or maximum, the first one on a tie). ``rho > 0`` implies the Boolean truth and
``rho < 0`` its negation; at ``rho = 0`` (a value exactly on a threshold) the Boolean semantics decides, so a
requirement ``settle_time <= 60`` met with ``settle_time = 60`` exactly is met with margin 0.

A metric (a scalar of the run, e.g. ``settle_time``) in an atom has the same value at every sample: such an
atom may stand outside temporal operators, and its critical time is the one the caller gives for the metric
(its own value for a time metric, the end of the run for a final value).

This module is pure: it imports nothing of flexsat, and works on plain arrays.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Callable, Mapping

import numpy as np

__all__ = ["STLSyntaxError", "Formula", "Atom", "Not", "And", "Or", "Implies", "Always", "Eventually",
           "TimeExpr", "Trace", "Verdict", "parse", "evaluate", "atoms_of", "events_of", "TIME_TOL"]

#: A sample within this many seconds of an interval's bound counts as inside it (grid times are sums of steps).
TIME_TOL = 1e-9

_CMP = ("<=", ">=", "==", "<", ">")
_TOKEN = re.compile(r"\s*(?:(?P<num>(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?)|(?P<name>[A-Za-z_][A-Za-z0-9_]*)"
                    r"|(?P<op><=|>=|==|<|>|\(|\)|\[|\]|,|\+|-))")
_KEYWORDS = {"always": "always", "G": "always", "eventually": "eventually", "F": "eventually", "and": "and",
             "or": "or", "not": "not", "implies": "implies"}


class STLSyntaxError(ValueError):
    """A requirement formula that does not parse; the message names the position and what was expected."""


@dataclass(frozen=True)
class TimeExpr:
    """``event + offset`` (s); ``event`` is None for a plain number."""

    event: str | None
    offset: float

    def value(self, events: Mapping[str, float]) -> float:
        return (0.0 if self.event is None else float(events[self.event])) + self.offset

    def __str__(self) -> str:
        if self.event is None:
            return f"{self.offset:g}"
        if self.offset == 0.0:
            return self.event
        return f"{self.event} {'+' if self.offset > 0 else '-'} {abs(self.offset):g}"


class Formula:
    """Base of the syntax tree; ``str(f)`` is its canonical text (it parses back to an equal tree)."""


@dataclass(frozen=True)
class Atom(Formula):
    """``term op value``: ``term`` is a signal or a metric name, ``arg`` its parameter (``rpe(1.0)``) or None."""

    term: str
    op: str
    value: float
    arg: float | None = None

    @property
    def key(self) -> str:
        return self.term if self.arg is None else f"{self.term}({self.arg:g})"

    def __str__(self) -> str:
        return f"{self.key} {self.op} {self.value:g}"


@dataclass(frozen=True)
class Not(Formula):
    child: Formula

    def __str__(self) -> str:
        return f"not ({self.child})"


@dataclass(frozen=True)
class And(Formula):
    children: tuple

    def __str__(self) -> str:
        return " and ".join(f"({c})" for c in self.children)


@dataclass(frozen=True)
class Or(Formula):
    children: tuple

    def __str__(self) -> str:
        return " or ".join(f"({c})" for c in self.children)


@dataclass(frozen=True)
class Implies(Formula):
    left: Formula
    right: Formula

    def __str__(self) -> str:
        return f"({self.left}) implies ({self.right})"


@dataclass(frozen=True)
class Always(Formula):
    lo: TimeExpr | None
    hi: TimeExpr | None
    child: Formula

    def __str__(self) -> str:
        iv = "" if self.lo is None else f"[{self.lo}, {self.hi}]"
        return f"always{iv} ({self.child})"


@dataclass(frozen=True)
class Eventually(Formula):
    lo: TimeExpr | None
    hi: TimeExpr | None
    child: Formula

    def __str__(self) -> str:
        iv = "" if self.lo is None else f"[{self.lo}, {self.hi}]"
        return f"eventually{iv} ({self.child})"


# ------------------------------------------------------------------------------------------------ parser


class _Parser:
    def __init__(self, text: str):
        self.text = text
        self.toks: list[tuple[str, str, int]] = []
        pos = 0
        while pos < len(text):
            if text[pos:].strip() == "":
                break
            m = _TOKEN.match(text, pos)
            if not m or m.end() == pos:
                j = pos + len(text[pos:]) - len(text[pos:].lstrip())
                raise STLSyntaxError(f"unexpected character {text[j]!r} at column {j + 1}")
            kind = m.lastgroup
            val = m.group(kind)
            start = m.start(kind)
            if kind == "name" and val in _KEYWORDS:
                kind, val = "kw", _KEYWORDS[val]
            self.toks.append((kind, val, start))
            pos = m.end()
        self.i = 0

    def peek(self):
        return self.toks[self.i] if self.i < len(self.toks) else ("eof", "", len(self.text))

    def next(self):
        t = self.peek()
        self.i += 1
        return t

    def expect(self, kind: str, val: str | None = None, what: str | None = None):
        t = self.next()
        if t[0] != kind or (val is not None and t[1] != val):
            want = what or (repr(val) if val else kind)
            got = "the end of the formula" if t[0] == "eof" else repr(t[1])
            raise STLSyntaxError(f"expected {want} at column {t[2] + 1}, got {got}")
        return t

    def formula(self) -> Formula:
        left = self.or_()
        if self.peek()[:2] == ("kw", "implies"):
            self.next()
            return Implies(left, self.or_())
        return left

    def or_(self) -> Formula:
        parts = [self.and_()]
        while self.peek()[:2] == ("kw", "or"):
            self.next()
            parts.append(self.and_())
        return parts[0] if len(parts) == 1 else Or(tuple(parts))

    def and_(self) -> Formula:
        parts = [self.unary()]
        while self.peek()[:2] == ("kw", "and"):
            self.next()
            parts.append(self.unary())
        return parts[0] if len(parts) == 1 else And(tuple(parts))

    def unary(self) -> Formula:
        kind, val, pos = self.peek()
        if (kind, val) == ("kw", "not"):
            self.next()
            return Not(self.unary())
        if kind == "kw" and val in ("always", "eventually"):
            self.next()
            lo = hi = None
            if self.peek()[:2] == ("op", "["):
                self.next()
                lo = self.time()
                self.expect("op", ",", "',' between the interval's bounds")
                hi = self.time()
                self.expect("op", "]", "']' closing the interval")
            self.expect("op", "(", f"'(' after {val}")
            child = self.formula()
            self.expect("op", ")", "')'")
            return (Always if val == "always" else Eventually)(lo, hi, child)
        if (kind, val) == ("op", "("):
            self.next()
            f = self.formula()
            self.expect("op", ")", "')'")
            return f
        if kind == "name":
            return self.atom()
        got = "the end of the formula" if kind == "eof" else repr(val)
        raise STLSyntaxError(f"expected a comparison, 'not', 'always', 'eventually' or '(' at column {pos + 1}, "
                             f"got {got}")

    def number(self, what: str) -> float:
        sign = 1.0
        if self.peek()[:2] == ("op", "-"):
            self.next()
            sign = -1.0
        elif self.peek()[:2] == ("op", "+"):
            self.next()
        return sign * float(self.expect("num", None, what)[1])

    def time(self) -> TimeExpr:
        kind, val, _ = self.peek()
        if kind == "name":
            self.next()
            off = 0.0
            if self.peek()[:2] in (("op", "+"), ("op", "-")):
                s = 1.0 if self.next()[1] == "+" else -1.0
                off = s * float(self.expect("num", None, "a number of seconds")[1])
            return TimeExpr(val, off)
        return TimeExpr(None, self.number("a time (a number of seconds or an event such as end)"))

    def atom(self) -> Atom:
        _, name, _ = self.next()
        arg = None
        if self.peek()[:2] == ("op", "("):
            self.next()
            arg = self.number(f"the parameter of {name}(...)")
            self.expect("op", ")", "')'")
        kind, op, pos = self.next()
        if kind != "op" or op not in _CMP:
            got = "the end of the formula" if kind == "eof" else repr(op)
            raise STLSyntaxError(f"expected a comparison (<=, <, >=, >, ==) after {name} at column {pos + 1}, got {got}")
        return Atom(name, op, self.number(f"a number after {op}"), arg)


def parse(text: str) -> Formula:
    """The syntax tree of ``text``; raises :class:`STLSyntaxError` (one line) on a malformed formula."""
    if not isinstance(text, str) or not text.strip():
        raise STLSyntaxError("empty formula")
    p = _Parser(text)
    f = p.formula()
    kind, val, pos = p.peek()
    if kind != "eof":
        raise STLSyntaxError(f"unexpected {val!r} at column {pos + 1} (a formula ends there)")
    return f


def _children(f: Formula):
    if isinstance(f, (And, Or)):
        return f.children
    if isinstance(f, (Not, Always, Eventually)):
        return (f.child,)
    if isinstance(f, Implies):
        return (f.left, f.right)
    return ()


def atoms_of(f: Formula) -> list[Atom]:
    """The atoms of ``f`` in reading order."""
    if isinstance(f, Atom):
        return [f]
    return [a for c in _children(f) for a in atoms_of(c)]


def events_of(f: Formula) -> set[str]:
    """The event names the intervals of ``f`` use."""
    out = set()
    if isinstance(f, (Always, Eventually)) and f.lo is not None:
        out |= {e for e in (f.lo.event, f.hi.event) if e is not None}
    for c in _children(f):
        out |= events_of(c)
    return out


# ------------------------------------------------------------------------------------------------ monitor


@dataclass(frozen=True)
class Trace:
    """What a formula is evaluated on: the sample times ``t`` (s, increasing), a function giving the samples of
    a signal (``signal(name, arg) -> array`` on ``t``), the metrics (scalars) with their critical times, and the
    event times (s from the start)."""

    t: np.ndarray
    signal: Callable[[str, float | None], np.ndarray]
    metrics: Mapping[str, float]
    metric_times: Mapping[str, float]
    events: Mapping[str, float]


@dataclass(frozen=True)
class Verdict:
    """A formula at every sample: robustness, Boolean truth and critical time (arrays on ``t``)."""

    rho: np.ndarray
    sat: np.ndarray
    crit: np.ndarray


def _atom(a: Atom, tr: Trace, cache: dict) -> Verdict:
    n = tr.t.size
    if a.term in tr.metrics:
        x = np.full(n, float(tr.metrics[a.term]))
        crit = np.full(n, float(tr.metric_times.get(a.term, math.nan)))
    else:
        if a.key not in cache:
            cache[a.key] = np.asarray(tr.signal(a.term, a.arg), dtype=float)
        x = cache[a.key]
        crit = tr.t.astype(float)
    c = a.value
    with np.errstate(invalid="ignore"):
        if a.op in ("<=", "<"):
            rho = c - x
            sat = x <= c if a.op == "<=" else x < c
        elif a.op in (">=", ">"):
            rho = x - c
            sat = x >= c if a.op == ">=" else x > c
        else:
            rho = -np.abs(x - c)
            sat = x == c
    return Verdict(rho, np.asarray(sat, dtype=bool), crit)


def _pick(vs: list[Verdict], use_min: bool) -> Verdict:
    R = np.vstack([v.rho for v in vs])
    C = np.vstack([v.crit for v in vs])
    Rk = np.where(np.isnan(R), -np.inf, R)  # a NaN margin counts as the worst
    k = np.argmin(Rk, axis=0) if use_min else np.argmax(Rk, axis=0)
    cols = np.arange(R.shape[1])
    S = np.vstack([v.sat for v in vs])
    sat = np.all(S, axis=0) if use_min else np.any(S, axis=0)
    return Verdict(R[k, cols], sat, C[k, cols])


def _windows(t: np.ndarray, lo: float, hi: float) -> tuple[np.ndarray, np.ndarray]:
    """Index ranges ``[i0_k, i1_k)`` of the samples in ``[t_k + lo, t_k + hi]`` (tolerance TIME_TOL)."""
    i0 = np.searchsorted(t, t + lo - TIME_TOL, side="left")
    i1 = np.searchsorted(t, t + hi + TIME_TOL, side="right")
    return i0, np.maximum(i1, i0)


def _range_arg(x: np.ndarray, i0: np.ndarray, i1: np.ndarray, use_min: bool) -> np.ndarray:
    """Index of the minimum (maximum) of ``x`` over each ``[i0, i1)`` (non-empty), the first on a tie
    (a sparse table of arguments: O(n log n), vectorised)."""
    n = x.size
    key = np.where(np.isnan(x), -np.inf, x)
    if not use_min:
        key = -key
    levels = [np.arange(n)]
    span = 1
    while 2 * span <= n:
        prev = levels[-1]
        a, b = prev[: n - 2 * span + 1], prev[span: n - span + 1]
        levels.append(np.where(key[b] < key[a], b, a))
        span *= 2
    length = i1 - i0
    lev = np.floor(np.log2(np.maximum(length, 1))).astype(int)
    out = np.empty(i0.size, dtype=int)
    for L in np.unique(lev):
        m = lev == L
        tab = levels[L]
        a = tab[i0[m]]
        b = tab[i1[m] - (1 << L)]
        out[m] = np.where(key[b] < key[a], b, a)
    return out


def _temporal(f, tr: Trace, cache: dict) -> Verdict:
    child = _eval(f.child, tr, cache)
    t = tr.t
    lo = 0.0 if f.lo is None else f.lo.value(tr.events)
    hi = math.inf if f.hi is None else f.hi.value(tr.events)
    i0, i1 = _windows(t, lo, hi)
    use_min = isinstance(f, Always)
    nonempty = i1 > i0
    rho = np.full(t.size, math.inf if use_min else -math.inf)
    crit = np.full(t.size, math.nan)
    # Boolean: count of samples that fail (always) or hold (eventually) in the window
    flag = ~child.sat if use_min else child.sat
    cum = np.concatenate([[0], np.cumsum(flag)])
    hits = cum[i1] - cum[i0]
    sat = hits == 0 if use_min else hits > 0
    if np.any(nonempty):
        idx = _range_arg(child.rho, i0[nonempty], i1[nonempty], use_min)
        rho[nonempty] = child.rho[idx]
        crit[nonempty] = child.crit[idx]
    return Verdict(rho, sat, crit)


def _eval(f: Formula, tr: Trace, cache: dict) -> Verdict:
    if isinstance(f, Atom):
        return _atom(f, tr, cache)
    if isinstance(f, Not):
        v = _eval(f.child, tr, cache)
        return Verdict(-v.rho, ~v.sat, v.crit)
    if isinstance(f, And):
        return _pick([_eval(c, tr, cache) for c in f.children], True)
    if isinstance(f, Or):
        return _pick([_eval(c, tr, cache) for c in f.children], False)
    if isinstance(f, Implies):
        a = _eval(f.left, tr, cache)
        return _pick([Verdict(-a.rho, ~a.sat, a.crit), _eval(f.right, tr, cache)], False)
    if isinstance(f, (Always, Eventually)):
        return _temporal(f, tr, cache)
    raise TypeError(f"not a formula: {f!r}")  # pragma: no cover


def evaluate(f: Formula, tr: Trace) -> tuple[float, bool, float]:
    """``(robustness, met, critical time)`` of ``f`` at the first sample of ``tr`` (the start of the run)."""
    v = _eval(f, tr, {})
    return float(v.rho[0]), bool(v.sat[0]), float(v.crit[0])


def evaluate_all(f: Formula, tr: Trace) -> Verdict:
    """The :class:`Verdict` of ``f`` at every sample (for tests and plots)."""
    return _eval(f, tr, {})
