"""``flexsat scenarios``: list the built-in scenarios with their descriptions."""

from __future__ import annotations

import argparse


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "scenarios",
        help="list the built-in scenarios",
        description="List the built-in scenarios; use 'flexsat config dump NAME' to see one in full.",
    )
    p.set_defaults(func=_list)


def _list(args: argparse.Namespace) -> int:
    from flexsat.config import list_builtin

    rows = list_builtin()
    width = max(len(n) for n, _ in rows)
    for name, desc in rows:
        print(f"{name:<{width}}  {desc}")
    return 0
