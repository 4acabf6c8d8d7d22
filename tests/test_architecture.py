"""The layered house: lower floors never import upper ones (docs/model.md, the package layout in the README).

Checked statically with ``ast`` on every module of the package, so that a new
import that breaks the layering fails here rather than in review.
"""

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "flexsat"

# floor -> modules (dotted, relative to flexsat) it must never import
FORBIDDEN = {
    # the StructRef wrapper of the compiled boundary: the bottom floor, imports nothing of flexsat
    # the kernel cache key (numba locators keyed on import closures): imports nothing of flexsat
    "jit": ["handles", "workers", "signals", "blas", "attitude", "params", "config", "dynamics", "environment", "qp",
            "guidance", "control", "navigation", "loop", "sim", "fused", "kernels", "metrics", "campaign", "report",
            "cli"],
    "handles": ["workers", "signals", "blas", "attitude", "params", "config", "dynamics", "environment", "qp",
                "guidance", "control", "navigation", "loop", "sim", "fused", "kernels", "metrics", "campaign", "verification", "report",
                "cli"],
    "workers": ["blas", "signals", "attitude", "params", "config", "dynamics", "control", "qp", "sim", "metrics",
                "campaign", "verification", "report", "cli"],
    "signals": ["blas", "attitude", "params", "config", "dynamics", "control", "qp", "sim", "metrics", "campaign", "verification",
                "report", "cli"],
    "blas": ["attitude", "params", "config", "dynamics", "control", "qp", "sim", "metrics", "campaign", "verification", "report", "cli"],
    "attitude": ["params", "config", "dynamics", "control", "qp", "sim", "metrics", "campaign", "verification", "report", "cli"],
    "params": ["config", "dynamics", "control", "qp", "sim", "metrics", "campaign", "verification", "report", "cli"],
    "dynamics": ["control", "qp", "loop", "fused", "sim", "metrics", "campaign", "verification", "report", "cli", "config"],
    "environment": ["dynamics", "guidance", "control", "qp", "sim", "metrics", "campaign", "verification", "report", "cli", "config"],
    "qp": ["dynamics", "control", "loop", "fused", "sim", "metrics", "campaign", "verification", "report", "cli", "config"],
    "guidance": ["config", "dynamics", "qp", "control", "loop", "fused", "sim", "metrics", "campaign", "verification", "report", "cli"],
    "control": ["loop", "fused", "sim", "metrics", "campaign", "verification", "report", "cli", "config"],
    # sensor models (truth side, fed the truth state by sim) and estimators (flight software, nominal
    # parameters only): above dynamics, beside control, below sim
    "navigation": ["control", "loop", "fused", "sim", "metrics", "campaign", "verification", "report", "cli", "config"],
    # the frequency-domain tools (docs/analysis.md): linear models of the plant and the controllers, margins
    "analysis": ["campaign", "verification", "report", "cli"],
    # the loop kernels (one period, the log layout, the reference grid): below both drivers of the loop
    "loop": ["control", "navigation", "sim", "fused", "kernels", "metrics", "campaign", "verification", "report", "cli",
             "config"],
    # the compiled periods: above the loop kernels and the controllers, below the Python driver
    "fused": ["sim", "kernels", "metrics", "campaign", "verification", "report", "cli", "config"],
    "sim": ["campaign", "verification", "report", "cli"],
    "kernels": ["campaign", "verification", "report", "cli"],
    "metrics": ["campaign", "verification", "report", "cli", "control"],
    # campaign files' [requirements] use the requirement language (verification.stl, .requirements), which
    # sits below campaign; the search and the estimators (verification.space, .falsify, .rare, ...) sit above it
    "campaign": ["report", "cli", "verification.space", "verification.falsify", "verification.rare",
                 "verification.plots", "verification.summary"],
    "report": ["cli", "campaign", "verification"],
    "verification": ["report", "cli"],
    "verification/stl": ["campaign", "report", "cli", "handles", "workers", "signals", "blas", "attitude", "params",
                         "config", "dynamics", "environment", "qp", "guidance", "control", "navigation", "loop", "sim",
                         "fused", "kernels", "metrics", "errors"],
    "verification/requirements": ["campaign", "report", "cli", "control", "verification.space",
                                  "verification.falsify", "verification.rare", "verification.plots",
                                  "verification.summary"],
}

# upward imports allowed only inside a function body (never at import time): file -> modules.
# SimResult.plot() and SimResult._repr_html_ are conveniences that draw with the floor above.
LAZY_UPWARD = {"sim.py": {"flexsat.report.quicklook"}, "params.py": {"flexsat.config"}}


def _modules(floor):
    p = SRC / floor
    if p.is_dir():
        return sorted(p.rglob("*.py"))
    f = SRC / f"{floor}.py"
    return [f] if f.exists() else []


def _imports(path):
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield a.name
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            yield node.module


@pytest.mark.parametrize("floor", sorted(FORBIDDEN))
def test_no_upward_imports(floor):
    bad = []
    for path in _modules(floor):
        for mod in _imports(path):
            if not mod.startswith("flexsat."):
                continue
            top = mod.split(".")[1]
            sub = ".".join(mod.split(".")[1:3])  # a module of a package floor, e.g. verification.falsify
            if mod in LAZY_UPWARD.get(str(path.relative_to(SRC)), ()):
                continue  # checked by test_sanctioned_upward_imports_are_lazy
            if top in FORBIDDEN[floor] or sub in FORBIDDEN[floor]:
                bad.append(f"{path.relative_to(SRC)} imports {mod}")
    assert not bad, "layering violated:\n" + "\n".join(bad)


def test_sanctioned_upward_imports_are_lazy():
    """The LAZY_UPWARD imports sit inside functions: importing the lower floor never loads the upper one."""
    for rel, mods in LAZY_UPWARD.items():
        tree = ast.parse((SRC / rel).read_text())
        funcs = (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)
        top_level, in_funcs, stack = set(), set(), [(n, False) for n in tree.body]
        while stack:  # every import statement, with whether it sits inside a function body
            node, inside = stack.pop()
            if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                (in_funcs if inside else top_level).add(node.module)
            elif isinstance(node, ast.Import):
                (in_funcs if inside else top_level).update(a.name for a in node.names)
            stack += [(c, inside or isinstance(node, funcs)) for c in ast.iter_child_nodes(node)]
        assert not (mods & top_level), f"{rel} imports {sorted(mods & top_level)} at module level"
        assert mods <= in_funcs, f"{rel} no longer needs {sorted(mods - in_funcs)}: drop it from LAZY_UPWARD"


def test_only_cli_prints():
    offenders = []
    for path in SRC.rglob("*.py"):
        if "cli" in path.relative_to(SRC).parts:
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "print":
                offenders.append(f"{path.relative_to(SRC)}:{node.lineno}")
    assert not offenders, "print() outside flexsat.cli: " + ", ".join(offenders)
