"""What each numba kernel costs to compile: ``python -m benchmarks.compile_profile [--out FILE] [--scenarios S2,S4]``.

In a fresh interpreter with ``NUMBA_CACHE_DIR`` pointing at an empty temporary folder, runs a short
``simulate`` of each scenario (1 s simulated) and records numba's ``numba:compile`` events
(:mod:`numba.core.event`): one event per (dispatcher, signature) compiled, nested when a kernel
compiles the kernels it calls. Reported per kernel and signature: the inclusive time (the event's
duration, in CPU time of the compiling thread, so that other work on the machine does not inflate it)
and the exclusive time (minus the nested compiles), and per kernel the number of
signatures compiled, which flags specialisations that do not pay (the same kernel compiled for
int and float arguments, C and A layouts, read-only arrays). The sum of the exclusive times is the
compile share of the cold first run; the shares per module and the process CPU time follow (CPU
time is the compile work whatever else shares the cores; wall times grow with the machine's load), and per
scenario the plant's feature slots it compiled (each combination is a plant type of its own, docs/model.md §2.11:
a second scenario with other features compiles the plant's kernels again).
Not part of ``make bench`` (a cold compile of every kernel, about a minute on the 2-core machine).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

_SCRIPT = r"""
import json, sys, time
from collections import defaultdict
from numba.core import event

records = []
stack = []

class _Rec(event.Listener):
    def on_start(self, ev):
        stack.append([time.thread_time(), 0.0])

    def on_end(self, ev):
        t0, nested = stack.pop()
        dt = time.thread_time() - t0
        if stack:
            stack[-1][1] += dt
        d = ev.data["dispatcher"]
        py = getattr(d, "py_func", None)
        name = f"{py.__module__}.{py.__qualname__}" if py is not None else repr(d)
        records.append({"kernel": name, "signature": str(ev.data["args"]), "inclusive_s": dt,
                        "exclusive_s": dt - nested, "depth": len(stack)})

event.register("numba:compile", _Rec())
t0 = time.perf_counter()
from dataclasses import replace
from flexsat.config import load_builtin, validate_scenario
from flexsat.sim import simulate
t_import = time.perf_counter() - t0
n_import = len(records)
phases = {"import": {"wall_s": t_import, "compiles": n_import}}
for name in sys.argv[1].split(","):
    scn = load_builtin(name)
    scn = replace(scn, sim=replace(scn.sim, t_final=1.0, dt_log=min(scn.sim.dt_log, 1.0)))
    validate_scenario(scn)
    n0 = len(records)
    t0 = time.perf_counter()
    simulate(scn)
    phases[name] = {"wall_s": time.perf_counter() - t0, "compiles": len(records) - n0}
    try:  # the plant type this scenario compiled: its feature slots (docs/model.md §2.11)
        from flexsat.dynamics.plant import Plant
        phases[name]["plant_features"] = sorted(Plant.from_scenario(scn).model.features())
    except AttributeError:  # a flexsat before the plant's feature slots
        pass
import resource
ru = resource.getrusage(resource.RUSAGE_SELF)
print(json.dumps({"phases": phases, "records": records, "process_cpu_s": ru.ru_utime + ru.ru_stime}))
"""


def run(scenarios: str = "S2,S4", timeout: float = 1800.0) -> dict:
    """Per-kernel compile record of a cold first run (module docstring); JSON-ready."""
    env = dict(os.environ)
    root = Path(__file__).resolve().parents[1]
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(root / "src"), env.get("PYTHONPATH", "")) if p)
    with tempfile.TemporaryDirectory(prefix="flexsat-numba-profile-") as tmp:
        env["NUMBA_CACHE_DIR"] = tmp
        proc = subprocess.run([sys.executable, "-c", _SCRIPT, scenarios], env=env, capture_output=True, text=True,
                              timeout=timeout, check=False)
    if proc.returncode != 0:
        raise RuntimeError(proc.stderr.strip().splitlines()[-1] if proc.stderr.strip() else f"rc {proc.returncode}")
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    kernels: dict[str, dict] = {}
    for r in out["records"]:
        k = kernels.setdefault(r["kernel"], {"signatures": [], "exclusive_s": 0.0, "max_inclusive_s": 0.0})
        k["signatures"].append(r["signature"])
        k["exclusive_s"] += r["exclusive_s"]
        k["max_inclusive_s"] = max(k["max_inclusive_s"], r["inclusive_s"])
    out["kernels"] = dict(sorted(kernels.items(), key=lambda kv: -kv[1]["exclusive_s"]))
    out["total_exclusive_s"] = sum(r["exclusive_s"] for r in out["records"])
    modules: dict[str, float] = {}
    for name, k in out["kernels"].items():
        mod = ".".join(name.split(".")[:2]) if name.startswith("flexsat.") else "numba (library overloads)"
        modules[mod] = modules.get(mod, 0.0) + k["exclusive_s"]
    out["modules"] = dict(sorted(modules.items(), key=lambda kv: -kv[1]))
    return out


def format_table(out: dict) -> str:
    """The per-kernel table: exclusive compile time, signature count, the signatures when more than one."""
    lines = ["compile CPU time per kernel (s; exclusive of nested compiles, and the largest inclusive)",
             f"{'kernel':<58s} {'excl. s':>8s} {'incl. s':>8s} {'sigs':>4s}"]
    for name, k in out["kernels"].items():
        lines.append(f"{name:<58s} {k['exclusive_s']:8.2f} {k['max_inclusive_s']:8.2f} {len(k['signatures']):4d}")
        if len(k["signatures"]) > 1:
            for s in k["signatures"]:
                lines.append(f"    {s}")
    lines.append(f"{'total (sum of exclusive times)':<58s} {out['total_exclusive_s']:8.2f}")
    for mod, t in out["modules"].items():
        lines.append(f"  {mod:<56s} {t:8.2f}  ({100 * t / out['total_exclusive_s']:.0f} %)")
    lines.append(f"process CPU time {out['process_cpu_s']:.1f} s")
    for ph, v in out["phases"].items():
        feats = f"; plant features {', '.join(v['plant_features']) or 'none'}" if "plant_features" in v else ""
        lines.append(f"phase {ph}: {v['wall_s']:.2f} s wall, {v['compiles']} compiles{feats}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.compile_profile", description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, help="also write the record to this JSON file")
    p.add_argument("--scenarios", default="S2,S4", help="built-in scenarios to run, comma-separated (default S2,S4)")
    ns = p.parse_args(argv)
    out = run(ns.scenarios)
    print(format_table(out))
    if ns.out is not None:
        ns.out.parent.mkdir(parents=True, exist_ok=True)
        ns.out.write_text(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
