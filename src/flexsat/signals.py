"""The one table of logged signals: names, units, widths and column names.

Every time history flexsat writes (the closed loop's :class:`flexsat.sim.SimResult`, the open-loop
:class:`flexsat.dynamics.integrate.Trajectory`) is described here, and nowhere else:

* :data:`PLANT_SIGNALS`: the truth plant's state and its diagnostics, the same for ``simulate``
  and ``propagate`` (same names, order and units);
* :data:`LOOP_SIGNALS`: what only the closed loop has (commands, controller signals, ``d(t)``,
  the attitude in Euler angles), appended after the plant block.

A signal of width 1 is one column named :attr:`Signal.column`; a wider one gives the columns
``<column>1 .. <column><width>``. The width follows the plant's size (:func:`width`): ``3``,
``modes`` (N), ``wheels`` (n), ``motor`` (n with the ``dc_motor`` actuator, 0 with ``ideal``), ``jitter``
(n with the wheel imbalance, else 0), ``jitter3`` (3 with the wheel imbalance, else 0) or ``stribeck`` (n with
Stribeck friction, else 0): without the imbalance or Stribeck friction their signals have no columns, so the
default log is unchanged.

Writers (:func:`to_pandas`, :func:`write_parquet`, :func:`to_csv`) take the named columns and
their units: units go into ``DataFrame.attrs["units"]`` and into each Parquet field's metadata
(key ``unit``). This module is on the ground floor: it imports nothing from flexsat.
"""

from __future__ import annotations

import io
from dataclasses import dataclass

import numpy as np

__all__ = [
    "Signal", "PLANT_SIGNALS", "LOOP_SIGNALS", "SIM_SIGNALS", "width", "column_names", "columns", "units",
    "stack_columns", "to_pandas", "write_parquet", "to_csv", "MPC_UNITS", "NAV_UNITS", "navigation_units",
    "with_units", "read_parquet_units",
]

WIDTHS = ("1", "3", "modes", "wheels", "motor", "jitter", "jitter3", "stribeck")


@dataclass(frozen=True)
class Signal:
    """One logged signal.

    name : attribute name on the result objects (``sigma_BN``).
    column : column name (width 1) or column prefix (``sigma`` -> ``sigma1, sigma2, sigma3``).
    unit : SI unit (``"-"`` for dimensionless; modal coordinates are in ``kg^1/2 m``).
    width : one of :data:`WIDTHS`.
    description : one line.
    """

    name: str
    column: str
    unit: str
    width: str
    description: str


PLANT_SIGNALS: tuple[Signal, ...] = (
    Signal("t", "t", "s", "1", "time"),
    Signal("sigma_BN", "sigma", "-", "3", "MRP of B relative to N, |sigma| <= 1"),
    Signal("omega_BN_B", "omega", "rad/s", "3", "body rate of B relative to N, in B"),
    Signal("eta", "eta", "kg^1/2 m", "modes", "modal coordinates"),
    Signal("eta_dot", "etadot", "kg^1/2 m/s", "modes", "modal rates"),
    Signal("h_w", "hw", "N m s", "wheels", "absolute axial wheel momenta I_w (g^T omega + Omega)"),
    Signal("i_a", "ia", "A", "motor", "armature currents (dc_motor)"),
    Signal("ledger_N", "ledgerN", "N m s", "3", "external impulse int_0^t C_BN^T d dt, in N"),
    Signal("friction_stribeck", "stribeck", "-", "stribeck", "friction law of each wheel: 1 Stribeck (spinning up "
           "from rest), 0 Coulomb (after a slow-down) (wheels.friction = stribeck only)"),
    Signal("theta_w", "thetaw", "rad", "jitter", "wheel angles, theta_dot = Omega (wheels.imbalance only)"),
    Signal("Omega", "Omega", "rad/s", "wheels", "wheel speeds relative to the hub, h_w / I_w - G^T omega"),
    Signal("H_N", "HN", "N m s", "3", "total angular momentum in N, C_BN^T H_B"),
    Signal("H_norm", "Hnorm", "N m s", "1", "|H_N|"),
    Signal("E_kin", "Ekin", "J", "1", "kinetic energy of hub, appendages and wheels"),
    Signal("E_pot", "Epot", "J", "1", "modal strain energy 1/2 eta^T K eta"),
    Signal("E_mag", "Emag", "J", "1", "magnetic energy of the armatures 1/2 L_a |i_a|^2 (0 for ideal)"),
)

LOOP_SIGNALS: tuple[Signal, ...] = (
    Signal("voltage", "volt", "V", "motor", "armature voltages of the current loop (dc_motor)"),
    Signal("P_elec", "Pelec", "W", "1", "electrical power into the motors, sum e_i i_i (0 for ideal)"),
    Signal("tau_cmd", "taucmd", "N m", "wheels", "wheel motor torque commands (Basilisk sign)"),
    Signal("tau_w", "tauw", "N m", "wheels", "net axial wheel torques h_w_dot"),
    Signal("u_c", "uc", "N m", "3", "saturated body torque command of the controller "
           "(a user controller leaving it None: -G_nom tau_cmd, nominal axes)"),
    Signal("u_c_raw", "ucraw", "N m", "3", "body torque command before saturation "
           "(left None by a user controller: u_c)"),
    Signal("u_delivered", "u", "N m", "3", "body torque the wheels exert, -G tau_w"),
    Signal("u_p", "up", "-", "3", "delivered piezo inputs (paper units)"),
    Signal("v", "v", "rad/s^2", "3", "virtual input of the feedback linearisation "
           "(NaN: not given by a user controller)"),
    Signal("v_eff", "veff", "rad/s^2", "3", "virtual input after the disturbance compensation "
           "(NaN: not given by a user controller)"),
    Signal("xi_hat", "xihat", "rad/s^2", "3", "ESO estimate of the lumped disturbance "
           "(NaN: not given by a user controller)"),
    Signal("d", "d", "N m", "3", "external disturbance torque d(t), in B"),
    Signal("T_jit", "Tjit", "N m", "jitter3", "wheel-imbalance torque on the hub, in B (wheels.imbalance only)"),
    Signal("T_env", "Tenv", "N m", "3", "environment torque in B: gravity gradient + residual dipole"),
    Signal("T_mtb", "Tmtb", "N m", "3", "magnetorquer torque in B, m_mtb x B_B"),
    Signal("B_B", "BB", "T", "3", "geomagnetic field in B (truth)"),
    Signal("m_mtb", "mmtb", "A m^2", "3", "magnetorquer dipole in B (after the rod limits)"),
    Signal("sigma_RN", "sigmaRN", "-", "3", "reference attitude, MRP of R relative to N (0 when regulating)"),
    Signal("sigma_BR", "sigmaBR", "-", "3", "tracking error, MRP of B relative to R, |sigma_BR| <= 1"),
    Signal("omega_BR_B", "omegaBR", "rad/s", "3", "rate error omega_BN_B - C_BN omega_RN_N, in B"),
    Signal("euler_deg", "euler", "deg", "3", "3-2-1 Euler angles (phi, theta, psi)"),
    Signal("att_error_deg", "att_error_deg", "deg", "1", "principal angle of the tracking error sigma_BR"),
)

#: The closed loop's columns: the plant block, then the loop block.
SIM_SIGNALS: tuple[Signal, ...] = PLANT_SIGNALS + LOOP_SIGNALS


def width(sig: Signal, n_modes: int, n_wheels: int, dc_motor: bool, jitter: bool = False,
          stribeck: bool = False) -> int:
    """Number of columns of ``sig`` for a plant of ``n_modes`` modes and ``n_wheels`` wheels (``jitter``: with
    the wheel imbalance; ``stribeck``: with Stribeck friction)."""
    return {"1": 1, "3": 3, "modes": n_modes, "wheels": n_wheels, "motor": n_wheels if dc_motor else 0,
            "jitter": n_wheels if jitter else 0, "jitter3": 3 if jitter else 0,
            "stribeck": n_wheels if stribeck else 0}[sig.width]


def _names(sig: Signal, w: int) -> list[str]:
    return [sig.column] if sig.width == "1" else [f"{sig.column}{j + 1}" for j in range(w)]


def column_names(signals, n_modes: int, n_wheels: int, dc_motor: bool, jitter: bool = False,
                 stribeck: bool = False) -> list[str]:
    """The column names of ``signals`` in order."""
    out: list[str] = []
    for s in signals:
        out += _names(s, width(s, n_modes, n_wheels, dc_motor, jitter, stribeck))
    return out


def columns(obj, signals) -> dict[str, np.ndarray]:
    """Named 1-D columns from the attributes of ``obj`` (``(K,)`` for width 1, ``(K, w)`` otherwise)."""
    out: dict[str, np.ndarray] = {}
    for s in signals:
        a = np.asarray(getattr(obj, s.name))
        if s.width == "1":
            out[s.column] = a
        else:
            for j in range(a.shape[1]):
                out[f"{s.column}{j + 1}"] = a[:, j]
    return out


def units(signals, cols) -> dict[str, str]:
    """``column -> unit`` for the columns of ``cols`` (a mapping or a list of names)."""
    unit_of: dict[str, str] = {}
    for s in signals:
        if s.width == "1":
            unit_of[s.column] = s.unit
    prefixes = [s for s in signals if s.width != "1"]
    out = {}
    for c in cols:
        if c in unit_of:
            out[c] = unit_of[c]
            continue
        for s in prefixes:
            if c.startswith(s.column) and c[len(s.column):].isdigit():
                out[c] = s.unit
                break
    return out


def stack_columns(cols, signals, n_rows: int) -> dict[str, np.ndarray]:
    """The inverse of :func:`columns`: ``name -> array`` from named columns (absent vectors: ``(K, 0)``)."""
    out = {}
    for s in signals:
        if s.width == "1":
            out[s.name] = np.asarray(cols[s.column], float) if s.column in cols else np.zeros(n_rows)
            continue
        parts = []
        j = 1
        while f"{s.column}{j}" in cols:
            parts.append(np.asarray(cols[f"{s.column}{j}"], float))
            j += 1
        out[s.name] = np.column_stack(parts) if parts else np.zeros((n_rows, 0))
    return out


def to_pandas(cols, unit_map):
    """A :class:`pandas.DataFrame` of ``cols`` with ``attrs["units"] = unit_map`` (pandas imported lazily)."""
    import pandas as pd

    df = pd.DataFrame(dict(cols))
    df.attrs["units"] = dict(unit_map)
    return df


def write_parquet(path, cols, unit_map, metadata: dict | None = None) -> None:
    """Write ``cols`` to Parquet; each field carries ``{"unit": ...}``, ``metadata`` goes to the schema."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    fields, arrays = [], []
    for name, a in cols.items():
        arr = pa.array(np.asarray(a))
        meta = {"unit": unit_map[name]} if name in unit_map else None
        fields.append(pa.field(name, arr.type, metadata=meta))
        arrays.append(arr)
    schema = pa.schema(fields, metadata={k: str(v) for k, v in (metadata or {}).items()} or None)
    pq.write_table(pa.Table.from_arrays(arrays, schema=schema), path)


#: Units of the per-MPC-step records (``SimResult.mpc``, ``mpc.parquet``; ``status`` is text).
MPC_UNITS: dict[str, str] = {"t": "s", "iterations": "-", "active_set_size": "-", "branch": "-", "solve_time": "s",
                             "V": "-", "lyapunov_active": "-"}

#: Units of the navigation log groups (``SimResult.navigation``, ``navigation.parquet``): a list gives the unit
#: of each component in turn, its last entry repeated (the attitude-and-bias covariance holds the attitude error
#: variances then the gyro-bias ones; the modal one the variances of eta then of eta_dot, one per mode each).
NAV_UNITS: dict[str, object] = {
    "t": "s", "sigma_hat": "-", "omega_hat": "rad/s", "beta_hat": "rad/s",
    "P_att_beta_diag": ["rad^2"] * 3 + ["rad^2/s^2"] * 3, "eta_hat": "kg^1/2 m", "eta_dot_hat": "kg^1/2 m/s",
    "P_modal_diag": "modal", "nis_star_tracker": "-", "nis_modal": "-", "torque_mismatch_hat": "N m",
    "P_mismatch_diag": "N^2 m^2", "knowledge_error_arcsec": "arcsec",
}


def navigation_units(widths: dict[str, int]) -> dict[str, str]:
    """``column -> unit`` of the navigation table whose groups have ``widths`` (0: one column named as the group;
    ``P_modal_diag`` has ``2 n_modes`` components: ``kg m^2`` for eta, then ``kg m^2/s^2`` for eta_dot)."""
    out = {"t": "s"}
    for k, w in widths.items():
        u = NAV_UNITS.get(k, "")
        if u == "modal":
            u = ["kg m^2"] * (w // 2) + ["kg m^2/s^2"]
        if w == 0:
            out[k] = u if isinstance(u, str) else u[0]
            continue
        for i in range(w):
            out[f"{k}{i + 1}"] = u if isinstance(u, str) else u[min(i, len(u) - 1)]
    return {k: v for k, v in out.items() if v}


def with_units(table, unit_map):
    """The :class:`pyarrow.Table` ``table`` with ``{"unit": ...}`` in the metadata of each field ``unit_map`` names
    (the schema's own metadata kept)."""
    import pyarrow as pa

    fields = [f.with_metadata({**(f.metadata or {}), b"unit": unit_map[f.name].encode()}) if f.name in unit_map
              else f for f in table.schema]
    return table.cast(pa.schema(fields, metadata=table.schema.metadata))


def read_parquet_units(path) -> dict[str, str]:
    """``column -> unit`` from the field metadata of a Parquet file written by :func:`write_parquet`."""
    import pyarrow.parquet as pq

    out = {}
    for f in pq.read_schema(path):
        if f.metadata and b"unit" in f.metadata:
            out[f.name] = f.metadata[b"unit"].decode()
    return out


def to_csv(cols, float_format: str = "%.17g") -> str:
    """CSV text of ``cols`` (header line of column names, one row per sample; round-trip exact by default)."""
    data = np.column_stack([np.asarray(a, float) for a in cols.values()]) if cols else np.zeros((0, 0))
    buf = io.StringIO()
    np.savetxt(buf, data, fmt=float_format, delimiter=",", header=",".join(cols), comments="")
    return buf.getvalue()
