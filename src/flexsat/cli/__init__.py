"""The ``flexsat`` command line: the only layer that prints, writes files and shows progress.

Each sub-command lives in its own module of this package and exposes
``register(subparsers)``, which adds its parser and sets ``func`` to a
callable ``func(args) -> int``. Exit codes (:data:`EXIT_USER_ERROR`, :data:`EXIT_INTERNAL_ERROR`):

* 0 success; 1 a run that finished without success (``SimResult.success`` false; a warning line);
* 2 a user error: bad arguments, a bad scenario or input file (:class:`flexsat.params.ParameterError`,
  :class:`flexsat.errors.FlexsatError`), a file that cannot be read or written (``OSError``), a file
  that is not UTF-8; one ``flexsat: error: ...`` line per problem on stderr;
* 2 also for a run out of memory (``MemoryError``);
* 3 an internal error: any other exception is a bug in flexsat, reported on one line that says so
  (rerun with ``FLEXSAT_DEBUG=1`` for the traceback);
* 130 interrupted.

No traceback reaches the user unless ``FLEXSAT_DEBUG=1``.

For a command that runs compiled kernels (:data:`COMPILING`), :func:`main` prints :data:`NOTICE` once
on stderr at the moment numba starts compiling a flexsat kernel (a cold cache: the first run in a
fresh environment spends about :data:`flexsat.kernels.COLD_COMPILE_S` compiling, or the time this machine
measured for its last cold cache (:func:`compile_notice`: the figure only when the whole closed loop
compiles); later runs load the kernels and print nothing). ``flexsat warmup`` (run by ``make setup``) fills the cache ahead;
``reproduce`` and ``campaign`` with ``--jobs`` > 1 on a cold cache run it first, so that the kernels
are compiled once, not once per worker.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import logging
import os
import sys

#: Sub-command modules, in the order ``flexsat --help`` lists them.
COMMANDS = [
    "config_cmd",
    "scenarios_cmd",
    "simulate_cmd",
    "plot_cmd",
    "compare_cmd",
    "propagate_cmd",
    "reproduce_cmd",
    "campaign_cmd",
    "falsify_cmd",
    "warmup_cmd",
    "analyze_cmd",
]

#: The first-run notice (stderr, once per process, only when a kernel is compiled).
NOTICE = "compiling flexsat kernels, first run only"

#: Sub-commands that run numba kernels (and compile them on a cold cache).
COMPILING = frozenset({"simulate", "propagate", "reproduce", "campaign", "warmup", "compare", "falsify"})

#: Exit code of a user error (bad argument, bad input file) and of an internal error (a bug).
EXIT_USER_ERROR, EXIT_INTERNAL_ERROR = 2, 3

#: Environment variable that lets every exception through with its traceback.
DEBUG_ENV = "FLEXSAT_DEBUG"


class _Parser(argparse.ArgumentParser):
    """argparse with a one-line error: ``flexsat: error: PROG: MESSAGE`` (no usage block), exit 2."""

    def error(self, message: str):  # noqa: D102 - argparse's hook
        msg = " ".join(message.split())
        prog = self.prog.removeprefix("flexsat").strip()
        print(f"flexsat: error: {prog + ': ' if prog else ''}{msg} (see {self.prog} --help)", file=sys.stderr)
        raise SystemExit(EXIT_USER_ERROR)


def output_path(value: str) -> str:
    """argparse ``type`` of an ``--out`` path: non-blank (``--out ""`` would write into the current folder)."""
    if not value.strip():
        raise argparse.ArgumentTypeError("must be a non-empty path (an empty one would write into the current folder)")
    return value


@contextlib.contextmanager
def output_folder(path):
    """``with output_folder(args.out) as out:``: the ``--out`` folder, created now (an unusable path fails
    before any work) and removed again if the block fails while the folder is still empty (a failure leaves
    no empty folder behind; a folder that existed before, or that holds a partial result, stays)."""
    from pathlib import Path

    out = Path(path)
    created = not out.exists()
    out.mkdir(parents=True, exist_ok=True)
    try:
        yield out
    except BaseException:
        if created:
            with contextlib.suppress(OSError):
                out.rmdir()  # only an empty folder
        raise


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return text or type(exc).__name__


#: File (in the kernel cache folder) holding the compile time this machine last measured for a cold cache, s.
COMPILE_TIME_FILE = "flexsat-compile-seconds.json"


def _compile_time_path():
    import os
    from pathlib import Path

    base = os.environ.get("NUMBA_CACHE_DIR")
    return Path(base) / COMPILE_TIME_FILE if base else Path(__file__).resolve().parents[1] / "__pycache__" / COMPILE_TIME_FILE


def measured_compile_s() -> float | None:
    """The compile time last measured on this machine for a cold cache (s), or ``None`` if none was recorded."""
    import json

    try:
        v = float(json.loads(_compile_time_path().read_text(encoding="utf-8"))["seconds"])
    except (OSError, ValueError, KeyError, TypeError):
        return None
    return v if v > 0 else None


def compile_notice(cold: bool, measured: float | None) -> str:
    """The first-run notice: ``"..., about N s"`` only when the key kernels are cold (the whole closed loop
    compiles), with the figure measured on this machine (else :data:`flexsat.kernels.COLD_COMPILE_S`, the
    figure measured for the docs); without a figure when only a few kernels compile."""
    from flexsat.kernels import COLD_COMPILE_S

    if not cold:
        return f"{NOTICE} (a few kernels)"
    return f"{NOTICE}, about {measured if measured is not None else COLD_COMPILE_S:.0f} s"


class _CompileTimer:
    """Wall time this process spends inside numba compilations (outermost ones), s."""

    total = 0.0
    depth = 0
    t0 = 0.0
    cold = False
    listening = False


def announce_compilation(command: str) -> None:
    """For a command that runs kernels: print the one-line first-run notice on stderr when (and only if)
    this process starts compiling a flexsat kernel (:func:`flexsat.kernels.on_first_compile`), and time the
    compilations of a cold cache (:func:`record_compile_time` keeps the figure for the next notice)."""
    if command not in COMPILING:
        return
    import time

    from numba.core import event

    from flexsat.kernels import cache_is_cold, on_first_compile

    _CompileTimer.cold = cache_is_cold()
    on_first_compile(lambda: print(compile_notice(_CompileTimer.cold, measured_compile_s()), file=sys.stderr,
                                   flush=True))

    from flexsat.kernels import ahead_state

    class _Timer(event.Listener):  # (the compilations inside compile_ahead are counted by its wall time instead)
        def on_start(self, ev):
            if _CompileTimer.depth == 0:
                _CompileTimer.t0 = time.perf_counter()
            _CompileTimer.depth += 1

        def on_end(self, ev):
            _CompileTimer.depth -= 1
            if _CompileTimer.depth == 0 and not ahead_state()[0]:
                _CompileTimer.total += time.perf_counter() - _CompileTimer.t0

    if _CompileTimer.cold and not _CompileTimer.listening:  # once per process (main() may run several times)
        event.register("numba:compile", _Timer())
        _CompileTimer.listening = True


def record_compile_time() -> None:
    """After a command that compiled a cold cache (more than 10 s of compilation): write the measured time."""
    import json

    from flexsat.kernels import ahead_state

    total = _CompileTimer.total + ahead_state()[1]  # this process's compilations and the two-process ones
    if not (_CompileTimer.cold and total > 10.0):
        return
    try:
        path = _compile_time_path()
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps({"seconds": round(total, 1)}), encoding="utf-8")
    except OSError:  # a read-only install: the documented figure stays
        pass


def build_parser() -> argparse.ArgumentParser:
    from flexsat import __version__

    parser = _Parser(
        prog="flexsat",
        description="Attitude control of flexible spacecraft: simulate, reproduce the paper, run campaigns.",
    )
    parser.add_argument("--version", action="version", version=f"flexsat {__version__}")
    parser.add_argument("-v", "--verbose", action="count", default=0, help="log more (-v info, -vv debug)")
    parser.add_argument("--untrusted", action="store_true",
                        help="treat scenario and campaign files as untrusted: refuse what would import and run "
                             "code named in them (controller.kind = \"python\", --run-fn); the same as "
                             "FLEXSAT_UNTRUSTED=1 (docs/security.md)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name in COMMANDS:
        importlib.import_module(f"flexsat.cli.{name}").register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argument errors (one line from _Parser.error) return 2; --help, --version exit
        if exc.code in (0, None):
            raise
        return EXIT_USER_ERROR
    from flexsat.errors import UNTRUSTED_ENV

    before = os.environ.get(UNTRUSTED_ENV)
    if args.untrusted:  # for this command and the workers it starts (they inherit the environment)
        os.environ[UNTRUSTED_ENV] = "1"
    try:
        return _run_command(args)
    finally:  # a second main() in one process (tests, notebooks) starts from the caller's environment
        if before is None:
            os.environ.pop(UNTRUSTED_ENV, None)
        else:
            os.environ[UNTRUSTED_ENV] = before


def _run_command(args) -> int:
    from flexsat.errors import FlexsatError
    from flexsat.params import ParameterError

    level = logging.WARNING - 10 * min(args.verbose, 2)
    # force: a second main() in one process (tests, notebooks) must not log to the first call's stderr
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s", stream=sys.stderr, force=True)
    from flexsat.cli.progress import configure_phase_log

    configure_phase_log()  # one line per phase of long work (campaign, reproduce) at the default verbosity
    try:
        announce_compilation(args.command)
        if (args.command in ("reproduce", "campaign") and (getattr(args, "jobs", None) or 1) > 1
                and not getattr(args, "run_fn", None)):  # a user run function may not use flexsat's kernels
            from flexsat.kernels import cache_is_cold, warm_up

            if cache_is_cold():  # compile once here rather than once in every worker process
                warm_up()
        rc = int(args.func(args) or 0)
        record_compile_time()
        return rc
    except (ParameterError, FlexsatError) as exc:
        if os.environ.get(DEBUG_ENV):
            raise
        for line in str(exc).splitlines() or [type(exc).__name__]:  # a file with several errors: one line each
            print(f"flexsat: error: {line}", file=sys.stderr)
        return EXIT_USER_ERROR
    except OSError as exc:  # a file that cannot be read or written (the message names it)
        if os.environ.get(DEBUG_ENV):
            raise
        print(f"flexsat: error: {_one_line(exc)}", file=sys.stderr)
        return EXIT_USER_ERROR
    except UnicodeDecodeError as exc:  # a reader that did not name its file; the loaders of flexsat do
        if os.environ.get(DEBUG_ENV):
            raise
        print(f"flexsat: error: an input file is not UTF-8 text (byte {exc.start}: {exc.reason})", file=sys.stderr)
        return EXIT_USER_ERROR
    except KeyboardInterrupt:
        print("flexsat: interrupted", file=sys.stderr)
        return 130
    except MemoryError as exc:  # a resource limit, not a bug; validation refuses what exceeds the budget
        if os.environ.get(DEBUG_ENV):
            raise
        print(f"flexsat: error: out of memory ({_one_line(exc)[:200]}); lower the sizes of the run or the "
              "$FLEXSAT_MEMORY_BUDGET_GIB that validation checks them against", file=sys.stderr)
        return EXIT_USER_ERROR
    except Exception as exc:  # anything else is a bug: say so, never dress it up as a user error
        if os.environ.get(DEBUG_ENV):
            raise
        print(f"flexsat: internal error: {type(exc).__name__}: {_one_line(exc)[:300]} (a bug in flexsat; rerun "
              f"with {DEBUG_ENV}=1 for the traceback)", file=sys.stderr)
        return EXIT_INTERNAL_ERROR


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
