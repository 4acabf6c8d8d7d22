"""``flexsat warmup``: compile every numba kernel into the on-disk cache (``make setup`` runs it)."""

from __future__ import annotations


def register(sub) -> None:
    p = sub.add_parser(
        "warmup",
        help="compile the kernels into numba's cache now, so that the first simulate or reproduce does not",
        description="Run every closed-loop variant of `flexsat reproduce` and an open-loop propagation for a few "
                    "controller periods, so that numba compiles every kernel once and stores it in its cache "
                    "(__pycache__ beside the sources, or $NUMBA_CACHE_DIR). Later runs load the kernels.",
    )
    p.add_argument("--check", action="store_true",
                   help="only tell whether the kernel cache is cold (exit 1) or warm (exit 0); compiles nothing")
    p.set_defaults(func=run)


def run(args) -> int:
    from flexsat.kernels import cold_kernels, warm_up

    if args.check:
        cold = cold_kernels()
        print("kernel cache: " + (f"cold ({', '.join(cold)} not compiled)" if cold else "warm"))
        return 1 if cold else 0
    times = warm_up()
    print(f"flexsat kernels ready ({times['total']:.1f} s)")
    return 0
