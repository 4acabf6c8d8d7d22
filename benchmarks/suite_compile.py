"""What compilation adds to the test suite: ``python -m benchmarks.suite_compile [--out FILE] [-- PYTEST ARGS]``.

Runs the test suite twice in subprocesses with ``NUMBA_CACHE_DIR`` pointing at one new, empty temporary
folder: the first run compiles every numba kernel it reaches (what a clean clone in CI pays), the second
loads them all from that cache. The difference of the two wall times is the compilation cost (target of
the issue "Speed": at most one minute). Not part of ``make bench`` (it takes two suite runs, about 2.5
minutes on the 2-core machine); the numbers go to stdout and, with ``--out``, to a JSON file.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _suite(env: dict, pytest_args: list[str]) -> tuple[float, int]:
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", *pytest_args], env=env,
                          stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=False)
    return time.perf_counter() - t0, proc.returncode


def run(pytest_args: list[str] | None = None) -> dict:
    """Cold-cache and warm-cache suite wall times (seconds) and their difference."""
    args = list(pytest_args or [])
    with tempfile.TemporaryDirectory(prefix="flexsat-numba-") as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        cold, rc_cold = _suite(env, args)
        warm, rc_warm = _suite(env, args)
    return {"cold_s": cold, "warm_s": warm, "compilation_s": cold - warm, "pytest_exit_codes": [rc_cold, rc_warm],
            "pytest_args": args}


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    extra: list[str] = []
    if "--" in argv:
        i = argv.index("--")
        argv, extra = argv[:i], argv[i + 1:]
    p = argparse.ArgumentParser(prog="python -m benchmarks.suite_compile", description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, help="also write the numbers to this JSON file (parent folders are created)")
    ns = p.parse_args(argv)
    if ns.out is not None:
        ns.out.parent.mkdir(parents=True, exist_ok=True)  # before the two suite runs: a bad path fails at once
    r = run(extra)
    print(f"test suite, empty numba cache: {r['cold_s']:.1f} s; same cache, second run: {r['warm_s']:.1f} s; "
          f"compilation adds {r['compilation_s']:.1f} s (target <= 60 s); pytest exit codes {r['pytest_exit_codes']}")
    if ns.out is not None:
        ns.out.write_text(json.dumps(r, indent=2))
    return 0 if r["pytest_exit_codes"] == [0, 0] else 1


if __name__ == "__main__":
    sys.exit(main())
