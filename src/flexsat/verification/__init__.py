"""Verification: requirements as temporal specifications with a margin per run, falsification, rare failures.

Modules (docs/verification.md):

* :mod:`~flexsat.verification.stl`: the requirement language (a small STL), its parser and robustness monitor
  (pure: arrays in, margins out);
* :mod:`~flexsat.verification.requirements`: named requirements, the signals and events of a run, each
  requirement's margin and critical time on a :class:`~flexsat.sim.SimResult`;
* :mod:`~flexsat.verification.space`: a campaign's dispersions as the unit cube;
* :mod:`~flexsat.verification.falsify`: the worst-case search (Bayesian optimisation or CMA-ES) and minimal,
  reproducible counterexamples;
* :mod:`~flexsat.verification.rare`: rare-failure probabilities by importance sampling, with intervals.

Floors: ``stl`` and ``requirements`` sit above ``sim`` and ``metrics`` and below ``campaign`` (a campaign file's
``[requirements]`` uses them); ``space``, ``falsify``, ``rare`` and ``plots`` sit above ``campaign``
(they run its cases on its executors).
"""
