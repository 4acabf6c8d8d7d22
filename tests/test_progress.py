"""Progress on long work: a tqdm bar only on a terminal, one ``flexsat:`` line per phase at the default verbosity."""

from __future__ import annotations

import io
import logging

from flexsat.cli import main
from flexsat.cli.progress import PHASE_LOGGER, ProgressBar


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_bar_draws_on_a_terminal_only_and_closes_at_the_total():
    tty, pipe = _Terminal(), io.StringIO()
    for stream in (tty, pipe):
        bar = ProgressBar("reproduce", "run", stream=stream)
        for k in range(4):
            bar(k, 3)
        bar.finish()
    assert pipe.getvalue() == ""
    s = tty.getvalue()
    assert "\r" in s and "reproduce: 100%" in s and "3/3" in s and s.endswith("\n")


def test_write_goes_above_the_bar_or_plainly(capsys):
    bar = ProgressBar("x", "run", stream=io.StringIO())  # not a terminal: plain print
    bar(0, 2)
    bar.write("  ran S0 (1.0 s)")
    assert capsys.readouterr().out == "  ran S0 (1.0 s)\n"


def _campaign(tmp_path):
    try:
        from test_campaign_run import _write_campaign
    except ImportError:  # tests/ imported as a package
        from tests.test_campaign_run import _write_campaign
    return _write_campaign(tmp_path, 4)


def test_campaign_phases_are_one_line_each_at_the_default_verbosity(tmp_path, capsys):
    path = _campaign(tmp_path)
    args = ["campaign", str(path), "--run-fn", "flexsat.campaign.fakes:fake_run",
            "--trajectory-fn", "flexsat.campaign.fakes:fake_trajectory"]
    assert main([*args, "--out", str(tmp_path / "a")]) == 0
    err = capsys.readouterr().err
    phases = [ln for ln in err.splitlines() if ln.startswith("flexsat: campaign ")]
    assert len(phases) == 3, err
    assert "rows to run, 0 already done" in phases[0] and "consolidating" in phases[1]
    assert "re-running" in phases[2] and "for trajectories" in phases[2]
    assert "\r" not in err  # stderr is not a terminal: no bar
    # -v shows the library's INFO records too, but each phase still once
    assert main(["-v", *args, "--out", str(tmp_path / "b")]) == 0
    err = capsys.readouterr().err
    assert sum("consolidating" in ln for ln in err.splitlines()) == 1, err


class _Collect(logging.Handler):
    def __init__(self):
        super().__init__(logging.INFO)
        self.messages: list[str] = []

    def emit(self, record):
        self.messages.append(record.getMessage())


def test_reproduction_reports_its_phases_and_counts_its_runs():
    from flexsat.report.reproduce import plan_runs, reproduce, run_scenarios

    runs = dict(list(plan_runs(quick=True, t_final=0.3).items())[:2])
    seen = []
    run_scenarios(runs, counter=lambda done, total: seen.append((done, total)))
    assert seen == [(0, 2), (1, 2), (2, 2)]
    lg, h = logging.getLogger(PHASE_LOGGER), _Collect()
    old_level = lg.level
    lg.addHandler(h)
    lg.setLevel(logging.INFO)
    try:
        reproduce(quick=True, t_final=0.3, figures=False)
    finally:
        lg.removeHandler(h)
        lg.setLevel(old_level)
    msgs = h.messages
    assert len(msgs) == 2 and msgs[0].startswith("reproduce: simulating") and "Tables 2-4" in msgs[1]
