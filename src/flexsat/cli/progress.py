"""Progress on long work: a tqdm bar on a terminal, one line per phase everywhere.

* :class:`ProgressBar`: a ``progress(done, total)`` callable (what :func:`flexsat.campaign.run_campaign`
  and the reproduction's run loop call) drawing a :mod:`tqdm` bar on stderr, with rate and ETA. It
  draws only when stderr is a terminal (``enabled=None``), so logs, pipes and CI output carry no
  carriage returns; it closes itself when ``done`` reaches ``total``, so the next line starts clean.
* Phase lines: the library logs the phases of long work (campaign: run, consolidate, trajectories;
  reproduction: simulations, tables, figures) at INFO on the logger :data:`PHASE_LOGGER`;
  :func:`configure_phase_log` (called by :func:`flexsat.cli.main`) shows them on stderr at the default
  verbosity as ``flexsat: MESSAGE``, one line each (and never twice, whatever ``-v``).

The bar never reaches a result: it writes to the stream only, and the library sees a plain callable.
"""

from __future__ import annotations

import logging
import sys

#: The logger of phase messages (library modules log on it; the CLI shows it at the default verbosity).
PHASE_LOGGER = "flexsat.phase"


def configure_phase_log(stream=None) -> None:
    """Show :data:`PHASE_LOGGER` records (INFO and up) on ``stream`` (default: the current stderr) as one line."""
    lg = logging.getLogger(PHASE_LOGGER)
    for h in list(lg.handlers):  # a second main() in one process: the first call's stderr may be gone
        lg.removeHandler(h)
    h = logging.StreamHandler(sys.stderr if stream is None else stream)
    h.setFormatter(logging.Formatter("flexsat: %(message)s"))
    lg.addHandler(h)
    lg.setLevel(logging.INFO)
    lg.propagate = False


class ProgressBar:
    """``progress(done, total)`` drawn as a tqdm bar on ``stream`` (default stderr), only on a terminal.

    Parameters
    ----------
    desc : text before the bar (``"campaign"``).
    unit : what is counted (``"row"``, ``"run"``).
    stream : where to draw (default: ``sys.stderr`` at the first call).
    enabled : ``None``: only when ``stream`` is a terminal; ``True`` / ``False`` to force.
    """

    def __init__(self, desc: str, unit: str, *, stream=None, enabled: bool | None = None):
        self.desc, self.unit, self.stream, self.enabled = desc, unit, stream, enabled
        self._bar = None
        self._closed = False

    @property
    def active(self) -> bool:
        """The bar is on screen (drawn and not yet closed)."""
        return self._bar is not None and not self._closed

    def __call__(self, done: int, total: int) -> None:
        if self._closed:
            return
        if self._bar is None:
            stream = sys.stderr if self.stream is None else self.stream
            on = self.enabled if self.enabled is not None else bool(getattr(stream, "isatty", lambda: False)())
            if not on:
                self._closed = True
                return
            from tqdm import tqdm

            self._bar = tqdm(total=total, desc=self.desc, unit=self.unit, file=stream, dynamic_ncols=True,
                             leave=True, mininterval=0.1, smoothing=0.1)
        bar = self._bar
        if bar.total != total:
            bar.total = total
        bar.update(done - bar.n)
        if done >= total:
            self.finish()

    def write(self, message: str, file=None) -> None:
        """Print ``message`` (default on stdout) above the bar, or plainly when no bar is drawn."""
        out = sys.stdout if file is None else file
        if self.active:
            from tqdm import tqdm

            tqdm.write(message, file=out)
        else:
            print(message, file=out, flush=True)

    def finish(self) -> None:
        """Close the bar (the cursor moves to a new line); later calls do nothing."""
        if self._bar is not None and not self._closed:
            self._bar.close()
        self._closed = True
