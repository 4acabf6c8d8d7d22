"""The ``flexsat`` command line: the only layer that prints, writes files and shows progress.

Each sub-command lives in its own module of this package and exposes
``register(subparsers)``, which adds its parser and sets ``func`` to a
callable ``func(args) -> int``. :func:`main` turns every expected failure
(:class:`flexsat.params.ParameterError`, :class:`flexsat.errors.FlexsatError`,
unreadable files) into one line on stderr and exit code 2; no traceback
reaches the user unless ``FLEXSAT_DEBUG=1``.

For a command that runs compiled kernels (:data:`COMPILING`), :func:`main` prints :data:`NOTICE` once
on stderr at the moment numba starts compiling a flexsat kernel (a cold cache: the first run in a
fresh environment spends about :data:`flexsat.kernels.COLD_COMPILE_S` compiling; later runs load the
kernels and print nothing). ``flexsat warmup`` (run by ``make setup``) fills the cache ahead;
``reproduce`` and ``campaign`` with ``--jobs`` > 1 on a cold cache run it first, so that the kernels
are compiled once, not once per worker.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import os
import sys

#: Sub-command modules, in the order ``flexsat --help`` lists them.
COMMANDS = [
    "config_cmd",
    "scenarios_cmd",
    "simulate_cmd",
    "propagate_cmd",
    "reproduce_cmd",
    "campaign_cmd",
    "warmup_cmd",
]

#: The first-run notice (stderr, once per process, only when a kernel is compiled).
NOTICE = "compiling flexsat kernels, first run only"

#: Sub-commands that run numba kernels (and compile them on a cold cache).
COMPILING = frozenset({"simulate", "propagate", "reproduce", "campaign", "warmup"})


def announce_compilation(command: str) -> None:
    """For a command that runs kernels: print the one-line first-run notice on stderr when (and only if)
    this process starts compiling a flexsat kernel (:func:`flexsat.kernels.on_first_compile`)."""
    if command not in COMPILING:
        return
    from flexsat.kernels import COLD_COMPILE_S, on_first_compile

    on_first_compile(lambda: print(f"{NOTICE}, about {COLD_COMPILE_S:.0f} s", file=sys.stderr, flush=True))


def build_parser() -> argparse.ArgumentParser:
    from flexsat import __version__

    parser = argparse.ArgumentParser(
        prog="flexsat",
        description="Attitude control of flexible spacecraft: simulate, reproduce the paper, run campaigns.",
    )
    parser.add_argument("--version", action="version", version=f"flexsat {__version__}")
    parser.add_argument("-v", "--verbose", action="count", default=0, help="log more (-v info, -vv debug)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name in COMMANDS:
        importlib.import_module(f"flexsat.cli.{name}").register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    from flexsat.errors import FlexsatError
    from flexsat.params import ParameterError

    parser = build_parser()
    args = parser.parse_args(argv)
    level = logging.WARNING - 10 * min(args.verbose, 2)
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    try:
        announce_compilation(args.command)
        if args.command in ("reproduce", "campaign") and (getattr(args, "jobs", None) or 1) > 1:
            from flexsat.kernels import cache_is_cold, warm_up

            if cache_is_cold():  # compile once here rather than once in every worker process
                warm_up()
        return int(args.func(args) or 0)
    except (ParameterError, FlexsatError) as exc:
        if os.environ.get("FLEXSAT_DEBUG"):
            raise
        for line in str(exc).splitlines() or [type(exc).__name__]:  # a file with several errors: one line each
            print(f"flexsat: error: {line}", file=sys.stderr)
        return 2
    except (OSError, ValueError) as exc:
        if os.environ.get("FLEXSAT_DEBUG"):
            raise
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        print(f"flexsat: error: {msg}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("flexsat: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
