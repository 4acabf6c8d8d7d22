"""Reproduction of the paper: tables, figures, the HTML report and the deviations record.

Modules (import them directly; nothing heavy is imported here):

* :mod:`flexsat.report.paper_data`: the paper's printed Tables 2-4 (tag (paper));
* :mod:`flexsat.report.tables`: paper-shaped tables with flexsat, paper and bound rows, Markdown/CSV;
* :mod:`flexsat.report.figures`: ``plot_x(result, ax=None, **style) -> (fig, axes)`` functions;
* :mod:`flexsat.report.deviations`: every departure from the paper (source of ``docs/deviations.md``);
* :mod:`flexsat.report.html`: the self-contained ``report.html``;
* :mod:`flexsat.report.compare`: several runs side by side (``flexsat compare``);
* :mod:`flexsat.report.quicklook`: one run's standard figures, report and notebook table
  (``SimResult.plot()``, ``flexsat simulate --plots``, ``flexsat plot``);
* :mod:`flexsat.report.reproduce`: the orchestration, :func:`~flexsat.report.reproduce.reproduce`,
  returning everything in memory (the CLI ``flexsat reproduce`` writes it).
"""

__all__ = ["paper_data", "tables", "figures", "deviations", "html", "reproduce", "compare", "quicklook"]
