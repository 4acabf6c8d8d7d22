"""The paper's printed Tables 2 to 4, as published (tag **(paper)**).

Source: Salehipour, Malekzadeh and Mortazavi, "Hybrid Fault-Tolerant Controller
Based Nonlinear Model Predictive Control For a Flexible Satellite", §5
(seed text ``shared/seed/000_85de40efb470bdba.txt``; also docs/deviations.md §12 #26).

The numbers are copied digit for digit. The paper never defines its settling
rule, the units of eta, its initial conditions or its simulation length, and its
tables contradict one another (docs/deviations.md §12 #26, docs/deviations.md §12 #26), so they are shown
*beside* flexsat's numbers, never used as acceptance targets.

Each row maps the column keys of :data:`COLUMNS` to a value; ``max_torque`` is
the paper's single "Max torque (N.m)" entry.
"""

from __future__ import annotations

from types import MappingProxyType

__all__ = ["COLUMNS", "PAPER_TABLES", "paper_row"]

#: Column keys shared by the paper's three tables and flexsat's reproductions.
COLUMNS = (
    "settle_phi", "settle_theta", "settle_psi",
    "max_torque",
    "eta1_max", "eta2_max", "eta3_max",
    "eta1_settle", "eta2_settle", "eta3_settle",
)


def _row(phi, theta, psi, torque, e1, e2, e3, s1, s2, s3):
    return MappingProxyType(dict(zip(COLUMNS, (phi, theta, psi, torque, e1, e2, e3, s1, s2, s3))))


#: ``PAPER_TABLES[table][case]`` -> row (paper), cases in the paper's order.
PAPER_TABLES = MappingProxyType({
    # Table 2, "Hybrid controller specifications during actuator faults" (paper §5-1).
    "table2": MappingProxyType({
        "No fault": _row(28, 10, 25, 5, 0.045, 0.015, 0.003, 20, 20.7, 22),
        "Fault": _row(38, 30, 29, 5, 0.025, 0.01, 0.002, 22, 21, 25),
    }),
    # Table 3, "Comparison of controller performance with and without Cascade ESO" (paper §5-2).
    "table3": MappingProxyType({
        "Without Cascade ESO": _row(35, 35, 35, 5, 0.001, 0.004, 0.005, 32, 31, 30),
        "With Cascade ESO": _row(28, 28, 28, 5, 0.004, 0.01, 0.003, 22, 21, 20),
    }),
    # Table 4, "Two methods comparison" (paper §5-3, plant of Eqs. 79-80).
    "table4": MappingProxyType({
        "Method in this paper": _row(28, 30, 29, 5, 0.006, 0.002, 0.001, 12, 20, 11),
        "Method in ref[17]": _row(35, 35, 38, 5, 0.0001, 0.0001, 0.00001, 5, 15, 1),
    }),
})


def paper_row(table: str, case: str):
    """The printed row ``case`` of ``table`` (``"table2"``, ``"table3"``, ``"table4"``).

    Raises
    ------
    KeyError
        Unknown table or case; the message lists the known ones.
    """
    try:
        rows = PAPER_TABLES[table]
    except KeyError:
        raise KeyError(f"unknown paper table {table!r} (known: {', '.join(PAPER_TABLES)})") from None
    try:
        return rows[case]
    except KeyError:
        raise KeyError(f"table {table!r} has no case {case!r} (known: {', '.join(rows)})") from None
