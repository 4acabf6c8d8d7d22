"""Mutated-scenario bank: a seeded set of broken scenario dicts and TOML texts, each either valid or refused cleanly.

Every mutation (wrong types, NaN, inf, huge and negative numbers, integers beyond the float range, wrong shapes,
deep nesting, missing and extra keys, whole sections replaced) of the built-in scenarios must either build a
:class:`~flexsat.params.Scenario` or raise :class:`~flexsat.params.ParameterError` /
:class:`~flexsat.errors.ConfigError` whose message has one non-empty line per error; any other exception (an
``OverflowError``, ``LinAlgError``, ``RecursionError`` from the validator) fails the bank. The seeds are fixed, so a
failure names a reproducible case (``_mutated(seed)``).
"""

from __future__ import annotations

import copy
import math
import random

import numpy as np
import pytest

from flexsat import config as cfg
from flexsat.errors import ConfigError
from flexsat.params import ParameterError

N_DICT = 800
N_TEXT = 300
BASES = ("S0", "S1", "S2", "S3a", "S3b", "S4")

_LEAF_PATHS = list(cfg._LEAVES)
_SECTIONS = [p for p in cfg._SECTION_CLASSES]


def _deep_list(depth: int):
    v: object = 1.0
    for _ in range(depth):
        v = [v]
    return v


def _scalar_values(rng: random.Random):
    return rng.choice([
        None, "x", "", True, False, math.nan, math.inf, -math.inf, 1e308, -1e308, 5e-324, 0, 0.0, -0.0, -1, -1e9,
        2**70, 10**400, 2**63, 1.5, 3, np.float64("nan"), np.float32(1e38), np.int64(2**62), {}, {"a": 1}, [],
        b"bytes", 1j, "inf", "\ud800",
    ])


def _mutate_value(rng: random.Random, v):
    """One mutation of a leaf value ``v`` (a scalar or a nested list)."""
    kind = rng.randrange(10)
    if kind <= 2 or not isinstance(v, list):
        return _scalar_values(rng)
    a = np.asarray(v, dtype=float)
    if kind == 3:  # one entry broken
        flat = a.ravel().tolist()
        if flat:
            flat[rng.randrange(len(flat))] = _scalar_values(rng)
        return flat if a.ndim == 1 else [flat[i:i + 3] for i in range(0, len(flat), 3)]
    if kind == 4:  # wrong length / shape
        n = rng.choice([0, 1, 2, 4, 7, 50])
        return [1.0] * n if rng.random() < 0.5 else [[1.0] * n] * rng.choice([1, 3])
    if kind == 5:  # ragged
        return [[1.0, 2.0], [3.0]] if rng.random() < 0.5 else [1.0, [2.0]]
    if kind == 6:  # nested deeper than any field
        return _deep_list(rng.choice([3, 17, 200, 3000]))
    if kind == 7:  # every entry scaled to the extremes
        return (a * rng.choice([1e300, -1e300, 1e-300, -1.0, 0.0, math.nan, math.inf])).tolist()
    if kind == 8:  # a matrix transposed or flattened
        return a.T.tolist() if a.ndim == 2 else [a.tolist()]
    return a.astype(int).tolist() if np.all(np.isfinite(a)) and np.all(np.abs(a) < 1e15) else a.tolist()


def _set(d: dict, path: str, value) -> None:
    *secs, key = path.split(".")
    for s in secs:
        nxt = d.get(s)
        if not isinstance(nxt, dict):
            nxt = d[s] = {}
        d = nxt
    d[key] = value


def _get(d: dict, path: str):
    for k in path.split("."):
        if not isinstance(d, dict) or k not in d:
            return None
        d = d[k]
    return d


def _mutated(seed: int) -> dict:
    rng = random.Random(seed)
    d = copy.deepcopy(cfg.scenario_to_dict(cfg.load_builtin(BASES[seed % len(BASES)])))
    for _ in range(rng.choice([1, 1, 1, 2, 3])):
        op = rng.random()
        if op < 0.7:
            path = rng.choice(_LEAF_PATHS)
            _set(d, path, _mutate_value(rng, _get(d, path)))
        elif op < 0.8:  # a key removed (then taken from the defaults)
            path = rng.choice(_LEAF_PATHS + _SECTIONS)
            *secs, key = path.split(".")
            parent = _get(d, ".".join(secs)) if secs else d
            if isinstance(parent, dict):
                parent.pop(key, None)
        elif op < 0.9:  # an unknown key, possibly a deep table
            path = rng.choice(_SECTIONS + [""])
            extra = {"x": 1} if rng.random() < 0.5 else {"y": _deep_list(50)}
            target = _get(d, path) if path else d
            if isinstance(target, dict):  # a section an earlier mutation replaced by a scalar takes no key
                target.update({rng.choice(["tau_mx", "zeta2", "foo", "N_P"]): extra})
        else:  # a whole section replaced
            _set(d, rng.choice(_SECTIONS), _scalar_values(rng))
    return d


def _check_clean(exc: Exception) -> None:
    text = str(exc)
    lines = text.splitlines()
    assert lines and all(ln.strip() for ln in lines), repr(text)
    n = len(getattr(exc, "errors", [exc]))
    assert len(lines) == n, f"{n} errors but {len(lines)} lines:\n{text}"
    assert all(len(ln) < 1000 for ln in lines)


@pytest.mark.parametrize("block", range(8))
def test_mutated_scenario_dicts_validate_or_raise_a_clean_error(block):
    outcomes = {"ok": 0, "refused": 0}
    for seed in range(block * N_DICT // 8, (block + 1) * N_DICT // 8):
        d = _mutated(seed)
        try:
            cfg.scenario_from_dict(d, f"mutant{seed}.toml")
        except (ParameterError, ConfigError) as exc:
            _check_clean(exc)
            outcomes["refused"] += 1
        except Exception as exc:  # pragma: no cover - the failure message is the point
            pytest.fail(f"seed {seed}: {type(exc).__name__}: {exc}")
        else:
            outcomes["ok"] += 1
    assert outcomes["refused"] > 0.5 * (N_DICT // 8)  # the mutations do break things


def _mutated_text(seed: int) -> str:
    rng = random.Random(10_000 + seed)
    text = cfg.dumps_scenario(cfg.load_builtin(BASES[seed % len(BASES)]))
    for _ in range(rng.choice([1, 2, 4])):
        i = rng.randrange(len(text))
        op = rng.randrange(6)
        if op == 0:
            text = text[:i]
        elif op == 1:
            text = text[:i] + rng.choice(["[", "]", "=", '"', "\n", ",", "{", "nan", "1e999", "-", "[[", "\x00"]) \
                + text[i + 1:]
        elif op == 2:
            text = text[:i] + text[i + rng.randrange(1, 40):]
        elif op == 3:
            text = text[:i] + "\nx = " + "[" * 3000 + "]" * 3000 + "\n" + text[i:]
        elif op == 4:
            text = text.replace("0.01", rng.choice(["1e308", "-0.01", "0", "inf", "1e-320"]), 1)
        else:
            text = text.replace("N_p = 10", f"N_p = {rng.choice([2**70, 10**30, -5, 100000])}", 1)
    return text


def test_mutated_toml_texts_parse_or_raise_a_clean_error():
    refused = 0
    for seed in range(N_TEXT):
        try:
            cfg.loads_scenario(_mutated_text(seed), source=f"mutant{seed}.toml")
        except (ParameterError, ConfigError) as exc:
            _check_clean(exc)
            refused += 1
        except Exception as exc:  # pragma: no cover
            pytest.fail(f"seed {seed}: {type(exc).__name__}: {exc}")
    assert refused > N_TEXT // 2


def test_builtin_scenarios_are_untouched_by_the_bank():
    """The bank mutates copies: the cached built-ins still validate."""
    for name in BASES:
        cfg.validate_scenario(cfg.load_builtin(name))
