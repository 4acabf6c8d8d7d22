"""Every script of examples/ runs, as a user runs it (a subprocess, ``--quick``), and prints what it promises.

To add an example: put ``examples/NAME.py`` (a ``main()`` behind ``if __name__ == "__main__"``, a ``--quick``
that runs in seconds, output only from the example itself) and one entry in :data:`EXAMPLES`: the arguments
and the regular expressions its standard output must match.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
EXAMPLES_DIR = REPO / "examples"

#: (script, arguments, patterns its stdout must match, one re.search each)
EXAMPLES = [
    ("quick_start.py", ["--quick"],
     [r"^S2: 20 s simulated in [\d.]+ s wall \(ok\)$", r"final_error_deg\s+[\d.e+-]+", r"peak_torque\s+[\d.e+-]+"]),
    ("own_controller.py", ["--quick"],
     [r"PD from Python: +final attitude error [\d.]+ deg after 10 s",
      r"PD from scenario file: final attitude error [\d.]+ deg \(same trajectory: True\)"]),
    ("own_compiled_controller.py", ["--quick"],
     [r"compiled PD in the compiled periods: [\d.]+ s wall for 10 s \(ok\), final attitude error [\d.]+ deg",
      r"compiled PD through its Python update: [\d.]+ s wall \(same trajectory: True\)",
      r"Python PD \(examples/own_controller.py\): [\d.]+ s wall"]),
    ("campaign_user_controller.py", ["--quick"],
     [r"^4 rows in [\d.]+ s$", r"hybrid +ok 2/2", r"own_pd +ok 2/2"]),
    ("sensor_fdir_comparison.py", ["--quick"],
     [r"^S2_gyro_fail \(deg\) \| error at 4\.9 s", r"^sensor FDIR on \| .*\| gyro x at 5\.\d+ s",
      r"^sensor FDIR off \| .*\| none$", r"^no fault \| .*\| none$"]),
    ("design_any_spacecraft.py", ["--quick"],
     [r"linearisation vs central differences: A [\d.e+-]+, B [\d.e+-]+", r"margins lqr +: PASS",
      r"^lqr +\| +[\d.]+ \| 0 \|"]),
]


def _env() -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(REPO / "src"), env.get("PYTHONPATH", "")) if p)
    return env


#: examples with a test file of their own (it checks the files they write, too)
OWN_TEST = {"compare_controllers.py": "test_examples_compare.py"}


def test_every_example_is_tested():
    assert sorted(p.name for p in EXAMPLES_DIR.glob("*.py")) == sorted([e[0] for e in EXAMPLES] + list(OWN_TEST))
    for test in OWN_TEST.values():
        assert (REPO / "tests" / test).is_file()


@pytest.mark.parametrize("script, args, patterns", EXAMPLES, ids=[e[0] for e in EXAMPLES])
def test_example_runs_and_prints_its_results(script, args, patterns, tmp_path):
    proc = subprocess.run([sys.executable, str(EXAMPLES_DIR / script), *args], cwd=tmp_path, env=_env(),
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    for pat in patterns:
        assert re.search(pat, proc.stdout, re.MULTILINE), f"{pat!r} not in:\n{proc.stdout}"
    assert "Traceback" not in proc.stderr
    assert not list(tmp_path.iterdir()), "an example wrote into the current folder"


def _docs_controller() -> str:
    text = (REPO / "docs" / "controllers.md").read_text(encoding="utf-8")
    blocks = re.findall(r"```python\n(.*?)```", text, re.DOTALL)
    (block,) = [b for b in blocks if "class MrpPD" in b]
    return block


def test_the_controller_of_the_docs_is_the_example_and_it_runs():
    block = _docs_controller()
    example = (EXAMPLES_DIR / "own_controller.py").read_text(encoding="utf-8")
    cls = block[block.index("class MrpPD"):].strip()
    assert cls in example, "docs/controllers.md and examples/own_controller.py disagree on MrpPD"
    ns: dict = {}
    exec(compile(block, "docs/controllers.md", "exec"), ns)  # the page's code as a reader copies it

    from dataclasses import replace

    from flexsat.config import load_builtin
    from flexsat.sim import simulate

    scn = load_builtin("S0")
    scn = replace(scn, sim=replace(scn.sim, t_final=20.0, dt_log=0.1))
    res = simulate(scn, controller=ns["MrpPD"].from_scenario(scn, omega_n=0.1))
    assert res.success and res.att_error_deg[-1] < 0.5 * res.att_error_deg[0]
    assert np.all(np.abs(res.tau_cmd) <= scn.wheels.tau_max)


def test_the_compiled_controller_of_the_docs_is_the_example():
    text = (REPO / "docs" / "controllers.md").read_text(encoding="utf-8")
    blocks = re.findall(r"```python\n(.*?)```", text, re.DOTALL)
    (block,) = [b for b in blocks if "def pd_update" in b]
    example = (EXAMPLES_DIR / "own_compiled_controller.py").read_text(encoding="utf-8")
    code = block[block.index("class PDState"):].strip()
    assert code in example, "docs/controllers.md and examples/own_compiled_controller.py disagree on pd_update"
