"""Frequency-domain design tools (docs/analysis.md): linear models of the flexible plant, the controllers'
linear forms and the closed loop (:mod:`~flexsat.analysis.linear`, :mod:`~flexsat.analysis.loops`), stability
margins (:mod:`~flexsat.analysis.margins`). python-control (``pip install 'flexsat[analysis]'``) is needed for the
``StateSpace`` conversion and the margins; the linearisation itself is NumPy only."""
