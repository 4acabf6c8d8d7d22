"""No user-visible text cites the internal specification; every reference into the project's docs resolves.

User-visible: the help of every CLI command and subcommand, the shipped scenario and campaign files, docs/*.md,
README.md, the text of the reproduction report (the string literals of ``flexsat.report``), and the docstrings of
everything importable under ``flexsat`` (``help()`` shows them). The internal specification and its anchors file
are not part of the project, so none of these may cite them (a section sign after "spec" or "anchors"); they cite
docs/model.md, docs/deviations.md, docs/parameters.md and the other pages instead.
"""

from __future__ import annotations

import argparse
import ast
import importlib
import inspect
import pkgutil
import re
from importlib import resources
from pathlib import Path

import pytest

import flexsat
from flexsat.cli import build_parser

REPO = Path(__file__).resolve().parents[1]

#: A citation of the internal specification or of its anchors file, by section.
FORBIDDEN = re.compile(
    r"\bspec(?:ification)?(?:'s)?\s*(?:§|sections?\s+\d|sec\.\s*\d)"
    r"|\banchors(?:\.md)?(?:'s)?\s*§",
    re.IGNORECASE,
)


def _flat(text: str) -> str:
    """One line, comment markers and line breaks folded (a citation may be wrapped over two lines)."""
    return " ".join(text.replace("#", " ").split())


def _hits(text: str) -> list[str]:
    flat = _flat(text)
    return [flat[max(0, m.start() - 40): m.end() + 20] for m in FORBIDDEN.finditer(flat)]


def test_the_pattern_finds_what_it_must_and_nothing_else():
    s, a = "spec", "anchors"  # split, so that a rewrite of the tree's citations leaves these examples alone
    for bad in (f"({s} §2.1)", f"the {s}'s §4.4 writes", f"S{s[1:]} §7 reconstruction", f"{s}\n# §8",
                f"{a} §2.1", f"{s}ification section 4", f"{s} sec. 3"):
        assert _hits(bad), bad
    for good in ("docs/model.md §2.1", "docs/deviations.md §12 #14", "the spec-literal design",
                 "a campaign spec file", "inspect the specs"):
        assert not _hits(good), good


# ---------------------------------------------------------------------------- CLI help


def _subparsers(parser: argparse.ArgumentParser, prog=()):
    yield prog, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _subparsers(sub, prog + (name,))


def _cli_helps():
    return [(" ".join(("flexsat",) + prog), p.format_help()) for prog, p in _subparsers(build_parser())]


def test_every_subcommand_is_visited():
    names = {name for name, _ in _cli_helps()}
    assert {"flexsat", "flexsat simulate", "flexsat config dump", "flexsat reproduce"} <= names
    assert len(names) >= 8


@pytest.mark.parametrize("name, text", _cli_helps(), ids=[n for n, _ in _cli_helps()])
def test_cli_help_cites_no_spec(name, text):
    assert "usage:" in text
    assert _hits(text) == []


# ---------------------------------------------------------------------------- files the user reads


def _shipped_files():
    for sub in ("scenarios", "campaigns"):
        for entry in sorted((resources.files("flexsat") / sub).iterdir(), key=lambda e: e.name):
            if entry.name.endswith(".toml"):
                yield f"{sub}/{entry.name}", entry.read_text(encoding="utf-8")
    for p in sorted((REPO / "docs").glob("*.md")) + [REPO / "README.md"]:
        yield str(p.relative_to(REPO)), p.read_text(encoding="utf-8")
    for p in sorted((REPO / "examples").rglob("*")) if (REPO / "examples").is_dir() else ():
        if p.suffix in (".py", ".md", ".toml", ".ipynb"):
            yield str(p.relative_to(REPO)), p.read_text(encoding="utf-8")


@pytest.mark.parametrize("where, text", list(_shipped_files()), ids=[w for w, _ in _shipped_files()])
def test_shipped_files_and_docs_cite_no_spec(where, text):
    assert _hits(text) == []


def _report_strings():
    """Every string literal (docstrings included) of the modules that write the reproduction report."""
    pkg = Path(flexsat.__file__).parent / "report"
    for p in sorted(pkg.glob("*.py")):
        tree = ast.parse(p.read_text(encoding="utf-8"))
        texts = [n.value for n in ast.walk(tree) if isinstance(n, ast.Constant) and isinstance(n.value, str)]
        yield f"report/{p.name}", "\n".join(texts)


@pytest.mark.parametrize("where, text", list(_report_strings()), ids=[w for w, _ in _report_strings()])
def test_report_text_cites_no_spec(where, text):
    assert _hits(text) == []


# ---------------------------------------------------------------------------- help() of the public API


def _modules():
    yield flexsat
    for info in pkgutil.walk_packages(flexsat.__path__, "flexsat."):
        if info.name.endswith("__main__"):
            continue
        try:
            yield importlib.import_module(info.name)
        except ModuleNotFoundError as exc:  # a module of an optional extra whose package is not installed
            if (exc.name or "").startswith("flexsat"):
                raise


def _docstrings():
    """``(qualified name, docstring)`` of every module and of the classes, functions, methods and properties
    defined in it."""
    for mod in _modules():
        yield mod.__name__, inspect.getdoc(mod) or ""
        for name, obj in vars(mod).items():
            if getattr(obj, "__module__", None) != mod.__name__:
                continue
            if inspect.isclass(obj):
                yield f"{mod.__name__}.{name}", inspect.getdoc(obj) or ""
                for attr, member in vars(obj).items():
                    target = member.fget if isinstance(member, property) else getattr(member, "__func__", member)
                    if callable(target) or isinstance(member, property):
                        yield f"{mod.__name__}.{name}.{attr}", getattr(target, "__doc__", None) or ""
            elif callable(obj):
                yield f"{mod.__name__}.{name}", getattr(obj, "__doc__", None) or ""


def test_public_docstrings_cite_no_spec():
    docs = list(_docstrings())
    assert len(docs) > 300  # the walk reaches the whole package
    bad = [f"{name}: ...{hit}..." for name, doc in docs for hit in _hits(doc)]
    assert bad == [], f"{len(bad)} docstrings cite the internal spec:\n" + "\n".join(bad[:40])


# ---------------------------------------------------------------------------- references into the docs


def _heading_numbers(page: Path) -> set[str]:
    """``{"2", "2.1", ...}``: the section numbers of a page's headings (``## 2. Plant``, ``### 2.1 MRP``)."""
    out = set()
    for ln in page.read_text(encoding="utf-8").splitlines():
        m = re.match(r"#{1,6}\s+§?(\d+(?:\.\d+)*)\.?\s", ln)
        if m:
            out.add(m.group(1))
    return out


def _deviation_items(page: Path) -> set[str]:
    """``{"§12 #14", "§13 #1", "R9", "I7", ...}``: the item labels of docs/deviations.md's headings."""
    out = set()
    for ln in page.read_text(encoding="utf-8").splitlines():
        m = re.match(r"###\s+(§\d+ #\d+|[RI]\d+):", ln)
        if m:
            out.add(m.group(1))
    return out


def _tree_texts():
    roots = [REPO / "src", REPO / "tests", REPO / "docs", REPO / "examples", REPO / "benchmarks"]
    files = [REPO / "README.md"] + [p for r in roots if r.is_dir() for p in sorted(r.rglob("*"))
                                    if p.suffix in (".py", ".md", ".toml") and p.is_file()]
    for p in files:
        if p.resolve() != Path(__file__).resolve():  # this file's own examples are not references
            yield p, p.read_text(encoding="utf-8")


def test_every_model_reference_points_to_an_existing_section():
    sections = _heading_numbers(REPO / "docs" / "model.md")
    assert {"0", "1", "2.1", "2.8", "3.4", "4.6", "5", "6", "7", "8", "16"} <= sections
    refs, bad = 0, []
    for p, text in _tree_texts():
        for m in re.finditer(r"model\.md\)?\s*§\s*(\d+(?:\.\d+)*)", _flat(text)):  # also [model.md](model.md) §2
            refs += 1
            if m.group(1) not in sections:
                bad.append(f"{p.relative_to(REPO)}: docs/model.md §{m.group(1)}")
    assert bad == [], "\n".join(bad)
    assert refs > 0


def test_every_deviation_reference_points_to_an_existing_item():
    items = _deviation_items(REPO / "docs" / "deviations.md")
    assert {"§12 #1", "§12 #28", "§13 #5", "R1", "I1"} <= items
    bad = []
    for p, text in _tree_texts():
        for m in re.finditer(r"deviations\.md\)?,?\s*(§\d+ #\d+|[RI]\d+\b)", _flat(text)):
            if m.group(1) not in items:
                bad.append(f"{p.relative_to(REPO)}: docs/deviations.md {m.group(1)}")
    assert bad == [], "\n".join(bad)


def test_every_relative_link_of_the_docs_resolves():
    pages = sorted((REPO / "docs").glob("*.md")) + [REPO / "README.md"]
    bad = []
    for page in pages:
        for target in re.findall(r"\]\(([^)\s]+)\)", page.read_text(encoding="utf-8")):
            if re.match(r"[a-z]+:", target) or target.startswith("#"):
                continue
            if not (page.parent / target.split("#", 1)[0]).exists():
                bad.append(f"{page.relative_to(REPO)}: {target}")
    assert bad == [], "\n".join(bad)
