"""``flexsat config``: dump, check or document scenario files (:mod:`flexsat.config`, docs/parameters.md).

* ``flexsat config dump [SCENARIO]`` prints the full TOML of a built-in scenario
  (``S0`` ... ``S4``), of a scenario file, or of the default scenario when no
  argument is given; every field is written, each with a comment giving its
  unit, shape, allowed values, description and provenance, plus the comment the
  scenario's own file (or its ``base`` chain) wrote on the key, so the output is a
  complete, editable starting point (``--no-comments`` for the bare TOML).
* ``flexsat config check FILE`` loads and validates a file (or a built-in name)
  and prints ``ok: NAME``; for ``controller.kind = "python"`` it also checks that the entry
  imports and builds with the options (docs/controllers.md): it imports and runs the user's module, which
  ``flexsat --untrusted`` refuses instead (docs/security.md).
* ``flexsat config docs`` prints docs/parameters.md (the parameter tables,
  generated from :mod:`flexsat.params`).

A file with errors (unknown keys, wrong types, invalid values) has every error
printed on stderr, one ``flexsat: error: ...`` line each, and exits with code 2.
"""

from __future__ import annotations

import argparse
import os
import sys


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "config",
        help="dump, check or document scenario TOML files",
        description="Dump the full TOML of a scenario, validate a scenario file, or print the parameter reference "
        "(docs/parameters.md).",
    )
    sub = p.add_subparsers(dest="config_action", metavar="ACTION")
    sub.required = True

    d = sub.add_parser(
        "dump",
        help="print the full TOML of a scenario (default scenario if none given)",
        description="Print every field of a scenario as TOML, each with its unit, allowed values, description and "
        "provenance as a comment (docs/parameters.md).",
    )
    d.add_argument(
        "scenario",
        nargs="?",
        default=None,
        metavar="SCENARIO",
        help="built-in name (see 'flexsat scenarios') or path to a TOML file; default: the dataclass defaults",
    )
    d.add_argument("--no-comments", action="store_true", help="write the bare TOML, without the comments")
    d.set_defaults(func=_dump)

    c = sub.add_parser(
        "check",
        help="validate a scenario file and print 'ok: NAME'",
        description="Load and validate a scenario file (or built-in name); every error is reported, one per line.",
    )
    c.add_argument("file", metavar="FILE", help="path to a TOML scenario file, or a built-in name")
    c.set_defaults(func=_check)

    m = sub.add_parser(
        "docs",
        help="print the parameter reference (docs/parameters.md) as Markdown",
        description="Print the tables of every scenario parameter (name, shape, unit, allowed values, default, "
        "description), generated from the declarations in flexsat.params.",
    )
    m.set_defaults(func=_docs)


def _report_all(fn):
    """Run ``fn``; an error that lists several problems prints one ``flexsat: error:`` line each (exit 2)."""
    from flexsat.config import ConfigErrors
    from flexsat.params import ScenarioErrors

    try:
        return fn()
    except (ScenarioErrors, ConfigErrors) as exc:
        if os.environ.get("FLEXSAT_DEBUG"):
            raise
        for line in str(exc).splitlines():
            print(f"flexsat: error: {line}", file=sys.stderr)
        return 2


def _dump(args: argparse.Namespace) -> int:
    from flexsat.config import dumps_scenario, resolve_scenario, scenario_notes
    from flexsat.params import Scenario

    def run():
        scn = Scenario() if args.scenario is None else resolve_scenario(args.scenario)
        notes = scenario_notes(args.scenario) if args.scenario is not None else None
        print(dumps_scenario(scn, comments=not args.no_comments, notes=notes), end="")
        return 0

    return _report_all(run)


def _check(args: argparse.Namespace) -> int:
    from flexsat.config import resolve_scenario

    def run():
        scn = resolve_scenario(args.file)
        if scn.controller.kind == "python":  # the user's controller: its entry builds with its options
            from flexsat.control.plugin import check_python_controller
            from flexsat.sim import controller_timeout

            controller_timeout()  # its time limit ($FLEXSAT_CONTROLLER_TIMEOUT_S), as simulate reads it
            check_python_controller(scn)
        from flexsat.cli.simulate_cmd import scenario_requirements

        reqs = scenario_requirements(args.file, scn)  # the file's [requirements] (docs/verification.md)
        print(f"ok: {scn.name}" + (f" ({len(reqs)} requirement{'s' if len(reqs) != 1 else ''})" if reqs else ""))
        return 0

    return _report_all(run)


def _docs(args: argparse.Namespace) -> int:
    from flexsat.config import parameters_markdown

    print(parameters_markdown(), end="")
    return 0
