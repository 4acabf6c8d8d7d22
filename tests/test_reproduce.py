"""`flexsat reproduce --quick` end to end: files, finite reproducible cells, physical bounds, momentum, HTML.

One quick reproduction is run per test session (:func:`quick_run_dir`, shared with
``test_report_browser.py``) through :func:`flexsat.cli.main`, in-process.
"""

from __future__ import annotations

import atexit
import base64
import csv
import io
import json
import math
import re
import shutil
import tempfile
from html.parser import HTMLParser
from pathlib import Path

import pytest

from flexsat.report import deviations
from flexsat.report.paper_data import COLUMNS, PAPER_TABLES

ROOT = Path(__file__).resolve().parents[1]
FIG_NUMBERS = range(4, 23)
EXTRAS = ("extra01_momentum_ledger_S3b", "extra02_momentum_decay_S0", "extra03_qp_iterations_S2",
          "extra04_delivered_vs_commanded_S2", "extra05_lyapunov_S2", "extra06_loss_of_attitude_S3a")
TABLES = ("table2", "table3", "table4")
SETTLE = ("settle_phi", "settle_theta", "settle_psi")
BOUND = ("bound_phi", "bound_theta", "bound_psi")

_CACHE: dict = {}


def quick_run_dir() -> Path:
    """Run ``flexsat reproduce --quick --jobs 1`` once per process into a temporary folder; return it."""
    if "dir" not in _CACHE:
        from flexsat.cli import main

        d = Path(tempfile.mkdtemp(prefix="flexsat-reproduce-"))
        atexit.register(shutil.rmtree, d, ignore_errors=True)
        rc = main(["reproduce", "--out", str(d / "out"), "--quick", "--jobs", "1"])
        _CACHE["dir"], _CACHE["rc"] = d / "out", rc
    assert _CACHE["rc"] == 0, "flexsat reproduce --quick failed"
    return _CACHE["dir"]


@pytest.fixture(scope="module")
def out() -> Path:
    return quick_run_dir()


def _rows(out: Path, table: str) -> list[dict]:
    return list(csv.DictReader(io.StringIO((out / "tables" / f"{table}.csv").read_text(encoding="utf-8"))))


def _f(s: str) -> float:
    return float(s) if s != "" else float("nan")


# ------------------------------------------------------------------------------------ files
def test_every_table_and_figure_file_exists(out):
    for t in TABLES:
        for ext in ("md", "csv"):
            p = out / "tables" / f"{t}.{ext}"
            assert p.is_file() and p.stat().st_size > 100, p
    assert (out / "tables" / "momentum.csv").is_file()
    pngs = sorted(p.name for p in (out / "figures").glob("*.png"))
    for n in FIG_NUMBERS:
        hits = [p for p in pngs if p.startswith(f"fig{n:02d}_")]
        assert len(hits) == 1, f"figure {n}: {hits}"
    for e in EXTRAS:
        assert f"{e}.png" in pngs
    assert len(pngs) == len(FIG_NUMBERS) + len(EXTRAS)
    for p in (out / "figures").glob("*.png"):
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (out / "report.html").is_file() and (out / "provenance.json").is_file()


def test_tables_have_the_papers_rows_and_printed_numbers(out):
    for t in TABLES:
        rows = _rows(out, t)
        paper = {r["case"]: r for r in rows if r["source"] == "paper"}
        assert list(paper) == list(PAPER_TABLES[t])
        for case, printed in PAPER_TABLES[t].items():
            for k in COLUMNS:
                assert _f(paper[case][k]) == pytest.approx(printed[k], rel=0, abs=0), (t, case, k)
        cases = {r["case"] for r in rows if r["source"] == "flexsat" and r["reproducible"] == "1"}
        assert cases == set(PAPER_TABLES[t]), (t, cases)
        # every case carries its time-optimal bound
        bounds = {r["case"] for r in rows if r["source"] == "bound"}
        assert set(PAPER_TABLES[t]) <= bounds


def test_reproducible_flexsat_cells_are_finite(out):
    n = 0
    for t in TABLES:
        for r in _rows(out, t):
            if r["source"] == "flexsat" and r["reproducible"] == "1":
                for k in COLUMNS:
                    v = _f(r[k])
                    assert math.isfinite(v), f"{t} {r['case']} {k} = {r[k]!r}"
                n += 1
    assert n == 6


def test_paper_literal_row_is_labelled_and_shows_loss_of_attitude(out):
    rows = [r for r in _rows(out, "table2") if r["run"] == "S3a" and r["source"] == "flexsat"]
    assert len(rows) == 1 and rows[0]["reproducible"] == "0"
    assert _f(rows[0]["final_error_deg"]) > 5.0  # attitude lost (docs/deviations.md §13 #2, T8)
    assert any(rows[0][k] == "inf" for k in SETTLE)
    md = (out / "tables" / "table2.md").read_text(encoding="utf-8")
    t_final = float(rows[0]["t_final"])
    assert f"not settled (> {t_final:g} s)" in md
    assert "not reproducible" in md


def test_physical_bounds_hold_in_every_reproduced_row(out):
    for t in TABLES:
        for r in _rows(out, t):
            if r["source"] != "flexsat" or r["reproducible"] != "1":
                continue
            settle = [_f(r[k]) for k in SETTLE]
            bound = [_f(r[k]) for k in BOUND]
            assert all(b > 0 for b in bound)
            # the manoeuvre is not over before the slowest axis' bang-bang time (docs/deviations.md R4)
            assert max(settle) >= max(bound), (t, r["case"], settle, bound)
            assert _f(r["torque_limit_breach"]) == 0.0, (t, r["case"])
            assert _f(r["max_torque"]) <= 5.0 * (1 + 1e-9)
            assert _f(r["max_torque_delivered"]) <= 5.0 + 0.05  # + friction of the motor model at most
            # the delivered torque follows the fault model u = E_f u_c (docs/model.md §2.5): not a logging artefact
            e_min = {"S1": 1.0}.get(r["run"], 0.4)
            assert _f(r["max_torque_delivered"]) >= 0.9 * e_min * _f(r["max_torque"]), (t, r["case"])


def test_momentum_claims(out):
    rows = {r["run"]: r for r in csv.DictReader(io.StringIO((out / "tables" / "momentum.csv").read_text()))}
    s0, s3b = rows["S0"], rows["S3b"]
    # S0: d = 0 and H_N(0) = 0, so the wheels stop by themselves (spec T3)
    assert float(s0["hw_norm"]) < 1e-5
    assert float(s0["omega_norm"]) < 1e-6
    # S3b: the wheels hold the disturbance ledger C_BN (H_N(0) + int C_BN^T d); T9 asks for 1 %
    hw = [float(s3b[f"hw_{i}"]) for i in (1, 2, 3)]
    exp = [float(s3b[f"expected_{i}"]) for i in (1, 2, 3)]
    assert math.hypot(*exp) > 100.0  # large: the test is not vacuous
    assert float(s3b["rel_residual"]) < 1e-4
    for a, b in zip(hw, exp):
        assert a == pytest.approx(b, rel=1e-3)


def test_provenance(out):
    from flexsat.report.reproduce import plan_runs, scenario_hash

    p = json.loads((out / "provenance.json").read_text())
    for key in ("version", "command", "platform", "versions", "scenarios", "wall_time_s"):
        assert key in p
    assert p["quick"] is True and p["command"][:2] == ["flexsat", "reproduce"] and "--quick" in p["command"]
    assert set(p["versions"]) >= {"numpy", "scipy"}
    runs = plan_runs(quick=True)
    assert set(p["scenarios"]) == set(runs)
    for k, sp in runs.items():
        assert re.fullmatch(r"[0-9a-f]{64}", p["scenarios"][k]["sha256"])
        assert p["scenarios"][k]["sha256"] == scenario_hash(sp.scenario)
    assert p["wall_time_s"]["total"] > 0


# ------------------------------------------------------------------------------------- HTML
_VOID = {"area", "base", "br", "col", "embed", "hr", "img", "input", "link", "meta", "source", "track", "wbr"}


class _Checker(HTMLParser):
    def __init__(self):
        super().__init__(convert_charrefs=True)
        self.stack: list[str] = []
        self.errors: list[str] = []
        self.imgs: list[dict] = []
        self.ids: list[str] = []
        self.external: list[str] = []
        self.doctype = False

    def handle_decl(self, decl):
        self.doctype = self.doctype or decl.lower() == "doctype html"

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if "id" in a:
            self.ids.append(a["id"])
        for k in ("src", "href"):
            v = a.get(k)
            if v and not (v.startswith("#") or v.startswith("data:")):
                self.external.append(v)
        if tag == "img":
            self.imgs.append(a)
        if tag not in _VOID:
            self.stack.append(tag)

    def handle_startendtag(self, tag, attrs):
        self.handle_starttag(tag, attrs)
        if tag not in _VOID:
            self.stack.pop()

    def handle_endtag(self, tag):
        if tag in _VOID:
            self.errors.append(f"end tag for void element {tag}")
        elif not self.stack or self.stack[-1] != tag:
            self.errors.append(f"</{tag}> closes <{self.stack[-1] if self.stack else None}> at {self.getpos()}")
        else:
            self.stack.pop()


def check_html(text: str) -> _Checker:
    c = _Checker()
    c.feed(text)
    c.close()
    return c


def test_report_html_is_well_formed_and_self_contained(out):
    import matplotlib.image as mpimg

    text = (out / "report.html").read_text(encoding="utf-8")
    c = check_html(text)
    assert c.doctype
    assert not c.errors, c.errors[:5]
    assert c.stack == [], c.stack
    assert len(c.ids) == len(set(c.ids)), "duplicate ids"
    assert not c.external, c.external[:5]
    n_png = len(list((out / "figures").glob("*.png")))
    assert len(c.imgs) == n_png
    for img in c.imgs:
        src = img["src"]
        assert src.startswith("data:image/png;base64,")
        raw = base64.b64decode(src.split(",", 1)[1], validate=True)
        arr = mpimg.imread(io.BytesIO(raw), format="png")
        assert arr.ndim == 3 and arr.shape[0] > 100 and arr.shape[1] > 100
        assert img.get("alt")
    # every table, and the deviations section with every docs/deviations.md §12 / §13 item
    for t in TABLES:
        assert f'id="{t}"' in text
    assert "Deviations from the paper" in text
    for d in deviations.INCONSISTENCIES + deviations.IMPOSSIBLE_CLAIMS:
        assert f"{d.ref}: " in text
    assert "ref[17]-style baseline (reconstructed)" in text


def test_html_checker_can_fail():
    assert check_html("<div><p>x</div></p>").errors
    assert check_html("<div><span>x</span>").stack == ["div"]


def test_md_settling_never_happens_prints_not_settled():
    from flexsat.report import tables as T

    assert T.format_value("settle_phi", float("inf"), 100.0) == "not settled (> 100 s)"
    assert T.format_value("eta2_settle", float("inf"), 60.0) == "not settled (> 60 s)"
    assert T.format_value("eta2_max", float("nan")) == "—"
    assert T._csv_cell(float("inf")) == "inf" and T._csv_cell(float("nan")) == ""


# ------------------------------------------------------------------------------- deviations
def test_deviations_cover_every_spec_item():
    refs = [d.ref for d in deviations.INCONSISTENCIES]
    assert refs == [f"§12 #{i}" for i in range(1, 29)]
    assert [d.ref for d in deviations.IMPOSSIBLE_CLAIMS] == [f"§13 #{i}" for i in range(1, 6)]
    for d in deviations.INCONSISTENCIES + deviations.IMPOSSIBLE_CLAIMS + deviations.REPRODUCTION_CHOICES:
        for f in ("where", "paper", "choice", "reason"):
            assert getattr(d, f).strip(), (d.ref, f)


def test_docs_deviations_md_is_generated_from_the_source():
    md = (ROOT / "docs" / "deviations.md").read_text(encoding="utf-8")
    assert md == deviations.to_markdown(), (
        "docs/deviations.md is out of date: run `flexsat reproduce --write-deviations docs/deviations.md`")
    frag = deviations.to_html()
    assert not check_html(frag).errors and check_html(frag).stack == []


def test_report_library_writes_no_files():
    """Only flexsat.cli writes: no write_text/write_bytes/mkdir/open(..., 'w') in flexsat.report,
    and savefig only into the in-memory buffer of figure_to_png."""
    import ast

    offenders = []
    for path in sorted((ROOT / "src" / "flexsat" / "report").glob("*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            if not isinstance(node, ast.Call):
                continue
            f = node.func
            name = f.attr if isinstance(f, ast.Attribute) else f.id if isinstance(f, ast.Name) else ""
            if name in ("write_text", "write_bytes", "mkdir", "makedirs", "show"):
                offenders.append(f"{path.name}:{node.lineno} {name}")
            if name == "open" and any(isinstance(a, ast.Constant) and isinstance(a.value, str) and set(a.value) & set("wax")
                                      for a in node.args[1:] + [k.value for k in node.keywords]):
                offenders.append(f"{path.name}:{node.lineno} open for writing")
            if name == "savefig" and not (path.name == "figures.py" and isinstance(node.args[0], ast.Name)
                                          and node.args[0].id == "buf"):
                offenders.append(f"{path.name}:{node.lineno} savefig")
    assert not offenders, offenders


@pytest.mark.slow
def test_process_pool_gives_identical_results():
    """jobs = 2 (process pool) and jobs = 1 give bit-identical runs (determinism)."""
    import numpy as np

    from flexsat.report.reproduce import plan_runs, run_scenarios

    runs = {k: v for k, v in plan_runs(quick=True, t_final=2.0).items() if k in ("S2", "S4_baseline")}
    a = run_scenarios(runs, jobs=1)
    b = run_scenarios(runs, jobs=2)
    assert list(a) == list(b) == list(runs)
    for k in runs:
        for f in ("sigma_BN", "omega_BN_B", "eta", "h_w", "u_c", "u_delivered"):
            assert np.array_equal(getattr(a[k], f), getattr(b[k], f)), (k, f)
