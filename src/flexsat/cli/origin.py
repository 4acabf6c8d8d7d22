"""Where a scenario's settings come from: the file of its ``base`` chain that sets a key, and the one line naming
the controller a run uses (``flexsat simulate``, ``flexsat analyze``)."""

from __future__ import annotations

__all__ = ["setting_origin", "controller_line"]


def setting_origin(spec: str, key: str) -> str:
    """Which file of a scenario's ``base`` chain sets the dotted ``key`` (``"mysat.toml"``, ``"S0.toml (the base
    of mysat.toml)"``), or ``"the default"``; ``spec`` a built-in name or a path."""
    import tomllib
    from pathlib import Path

    from flexsat.config import _builtin_files, builtin_names

    chain = []  # (label, parsed) from the file itself down its bases
    seen = set()
    name, text, base_dir = None, None, Path(".")
    if spec in builtin_names():
        name, text = f"{spec}.toml", _builtin_files()[spec].read_text(encoding="utf-8")
    elif Path(spec).is_file():
        p = Path(spec).resolve()
        name, text, base_dir = p.name, p.read_text(encoding="utf-8"), p.parent
    while text is not None and name not in seen:
        seen.add(name)
        d = tomllib.loads(text)
        chain.append((name, d))
        base = d.get("base")
        text = None
        if isinstance(base, str):
            if base in builtin_names():
                name, text = f"{base}.toml", _builtin_files()[base].read_text(encoding="utf-8")
            elif (base_dir / base).is_file():
                bp = (base_dir / base).resolve()
                name, text, base_dir = bp.name, bp.read_text(encoding="utf-8"), bp.parent
    parts = key.split(".")
    for i, (label, d) in enumerate(chain):
        node = d
        for p in parts:
            node = node.get(p) if isinstance(node, dict) else None
            if node is None:
                break
        if node is not None:
            return label if i == 0 else f"{label} (the base of {chain[0][0]})"
    return "the default"


def controller_line(spec: str, scn) -> str:
    """One line naming the controller a run uses and where its choice came from (the kind, and for the hybrid its
    variant and tuning): a file based on a paper scenario inherits ``controller.variant = "paper"``."""
    c = scn.controller
    line = f"controller: {c.kind} (controller.kind from {setting_origin(spec, 'controller.kind')})"
    if c.kind == "hybrid":
        line += (f", variant {c.variant} (from {setting_origin(spec, 'controller.variant')}), tuning.mode "
                 f"{scn.tuning.mode} (from {setting_origin(spec, 'tuning.mode')})")
    elif c.kind in ("pd", "lqr"):
        line += f", gains {'as written in [standard]' if scn.tuning.mode == 'manual' else 'from the spacecraft'}"
    return line
