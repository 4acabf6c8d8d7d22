"""``flexsat propagate SCENARIO --inputs INPUTS.csv --out TRAJ.{csv,parquet}``: open-loop run of the truth plant.

The scenario is a TOML file or a built-in name. The inputs table
(:mod:`flexsat.dynamics.inputs`) holds wheel motor torques ``us1..us<n>``
(Basilisk sign), optional external body torques ``L1..L3``, piezo inputs
``up1..up3`` and magnetorquer dipoles in B ``mtb1..mtb3`` (A m^2, the ``mmtb``
columns of ``flexsat simulate``'s trajectory), each row held from its ``t`` to the next row's ``t``; the last row
is held until the end of the run, which is ``--t-final`` or else the scenario's
``sim.t_final``. Without ``--inputs`` all inputs are zero. The trajectory file
(CSV for ``.csv``, Parquet with the units in the field metadata for ``.parquet``)
has the columns of :meth:`flexsat.dynamics.integrate.Trajectory.columns`, the same
names, order and units as the plant block of ``flexsat simulate``'s trajectory.
"""

from __future__ import annotations

import sys
from pathlib import Path

from flexsat.cli import output_path


def register(sub) -> None:
    p = sub.add_parser(
        "propagate",
        help="open-loop propagation of a scenario's truth plant under tabulated inputs",
        description=(
            "Open-loop run of a scenario's truth plant (truth inertia, actuator model, faults, disturbance; "
            "piezo loop only if controller.piezo). INPUTS.csv: header 't, us1..us<n>' (wheel motor torques, "
            "N m, + spins the wheel up) plus optional 'L1, L2, L3' (external body torque, N m), "
            "'up1, up2, up3' (piezo inputs) and 'mtb1, mtb2, mtb3' (magnetorquer dipole in B, A m^2; needs "
            "environment.magnetic_field); each row is held from its t to the next row's t, the last row "
            "until --t-final (default: the scenario's sim.t_final). The first row must be at t = 0."
        ),
    )
    p.add_argument("scenario", help="scenario TOML file or built-in name")
    p.add_argument("--inputs", default=None, help="inputs CSV (t, us1..us<n>[, L1..L3][, up1..up3][, mtb1..mtb3]); default: zero inputs")
    p.add_argument("--out", required=True, type=output_path,
                   help="trajectory file to write: .csv (CSV) or .parquet (Parquet)")
    p.add_argument("--dt-out", type=float, default=None, help="output period, s (default: scenario sim.dt_log)")
    p.add_argument("--dt", type=float, default=None, help="RK4 step, s (default: scenario sim.dt)")
    p.add_argument("--t-final", type=float, default=None, help="end of the run, s (default: scenario sim.t_final)")
    p.add_argument(
        "--method", choices=("rk4", "solve_ivp"), default=None, help="integrator (default: scenario sim.integrator)"
    )
    p.add_argument("--ivp-method", choices=("LSODA", "DOP853"), default="LSODA", help="solve_ivp method")
    p.add_argument("--rtol", type=float, default=1e-10, help="solve_ivp relative tolerance")
    p.add_argument("--atol", type=float, default=1e-12, help="solve_ivp absolute tolerance")
    p.set_defaults(func=run)


_FORMATS = {".csv": "csv", ".parquet": "parquet"}


def _load_scenario(spec: str):
    from flexsat import config

    if hasattr(config, "resolve_scenario"):
        return config.resolve_scenario(spec)
    if Path(spec).suffix.lower() == ".toml" or Path(spec).exists():
        return config.load_scenario(spec)
    return config.load_builtin(spec)


def run(args) -> int:
    import numpy as np

    from flexsat.dynamics.inputs import InputSchedule, read_inputs_csv
    from flexsat.errors import FlexsatError
    from flexsat.dynamics.integrate import propagate

    out = Path(args.out)
    fmt = _FORMATS.get(out.suffix.lower())
    if fmt is None:
        print(f"flexsat: error: --out {out}: unknown file type {out.suffix or '(none)'!r} "
              f"(use {' or '.join(_FORMATS)})", file=sys.stderr)
        return 2
    if not out.parent.is_dir():  # fail before the run, not after it
        raise FlexsatError(f"--out {out}: the folder {out.parent} does not exist")
    if out.is_dir():
        raise FlexsatError(f"--out {out}: is a folder, expected a {' or '.join(_FORMATS)} file")
    scn = _load_scenario(args.scenario)
    n = scn.wheels.n_wheels
    inputs = read_inputs_csv(args.inputs, n) if args.inputs else InputSchedule.zeros(n)
    traj = propagate(
        scn, inputs, dt=args.dt, dt_out=args.dt_out, t_final=args.t_final, method=args.method,
        ivp_method=args.ivp_method, rtol=args.rtol, atol=args.atol,
    )
    if fmt == "parquet":
        traj.to_parquet(out)
    else:
        out.write_text(traj.to_csv(), encoding="utf-8")
    H = traj.H_N
    drift = float(np.max(np.linalg.norm(H - H[0], axis=1))) if len(H) else 0.0
    print(
        f"scenario {scn.name}: {traj.t[-1]:g} s, {scn.wheels.actuator}, {traj.method}, "
        f"{traj.wall_time:.3f} s wall, {traj.nfev} rhs evaluations, {traj.n_switches} shadow switches"
    )
    print(f"  max |H_N(t) - H_N(0)| = {drift:.3e} N m s, |ledger(T)| = {np.linalg.norm(traj.ledger_N[-1]):.3e} N m s")
    print(f"wrote {out} ({traj.n_samples} rows, {len(traj.columns())} columns)")
    if not traj.success:
        print(f"flexsat: warning: {traj.message}", file=sys.stderr)
        return 1
    return 0
