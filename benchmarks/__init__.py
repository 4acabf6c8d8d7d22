"""flexsat performance benchmarks (issue "Speed"; not part of the installed package).

Run from the repository root::

    python -m benchmarks.run --out out/bench [--quick] [--only qp,controller,closed_loop,scaling,campaign]

Modules, one benchmark each:

* :mod:`benchmarks.qp`: QP solve time on QPs recorded from closed-loop S2 runs (1a);
* :mod:`benchmarks.controller`: the hybrid controller's ``update()`` (1b);
* :mod:`benchmarks.closed_loop`: wall time of the 100 s S2 closed loop, first-call compilation (1c);
* :mod:`benchmarks.scaling`: cost against horizon ``N`` and number of flexible modes, log-log plot (1d);
* :mod:`benchmarks.campaign`: Monte Carlo throughput with 1 and 2 worker processes (1e);
* :mod:`benchmarks.common`: robust statistics, the machine description, scenario helpers.

Separate scripts (not in ``benchmarks.run``): :mod:`benchmarks.suite_compile` (what numba compilation
adds to the test suite: one run on an empty cache, one on the filled cache), :mod:`benchmarks.scenario_table`
(settling and peaks of S0 to S2 with and without the ESO) and :mod:`benchmarks.propagate_time`.

Every timing is reported with robust statistics (medians, 95th percentiles of repeated,
interleaved measurements); nothing here asserts on a timing.
"""
