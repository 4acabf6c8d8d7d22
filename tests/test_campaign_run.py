"""Campaign execution: executors agree, failures are rows, resume loses and duplicates nothing, CLI, report."""

import io
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from flexsat.campaign import (
    CampaignError,
    ProcessExecutor,
    SerialExecutor,
    build_case,
    builtin_campaign_path,
    case_scenario,
    load_campaign,
    loads_campaign,
    read_provenance,
    read_summary,
    run_campaign,
)
from flexsat.campaign.cases import TrajectoryTask, run_trajectories
from flexsat.campaign.fakes import FakeRun, fake_run, fake_trajectory
from flexsat.cli import main

ROOT = Path(__file__).resolve().parents[1]

TEXT = """
[campaign]
name = "exec"
scenario = "S2"
runs = 14
seed = 4242

[[variant]]
name = "hybrid"
[[variant]]
name = "hybrid_no_eso"
controller = { eso = false }
[[variant]]
name = "baseline"
kind = "baseline"

[success]
settle_time = { le = 40.0 }
final_error_deg = { le = 0.08 }

[dispersion.inertia_scale]
dist = "uniform"
low = 0.7
high = 1.3
[dispersion.attitude]
mode = "random_axis"
angle_deg = { dist = "so3_angle", high = 90.0 }
[dispersion.wheel_effectiveness]   # wheel 1 above 1 about a third of the time: invalid rows
dist = "uniform"
low = 0.6
high = 1.15
index = [0]
[dispersion.disturbance_phase]
dist = "uniform"
low = 0.0
high = 6.283185307179586
[dispersion.body_rate]
dist = "normal"
mean = 0.0
std = 0.002

[output]
worst = 2
sample = 2
"""


@pytest.fixture(scope="module")
def campaign():
    return loads_campaign(TEXT, "exec.toml")


@pytest.fixture(scope="module")
def special(campaign):
    """Two valid indices: one whose runs raise, one whose runs return NaN."""
    valid = [i for i in range(campaign.runs) if build_case(campaign, i).scenario.faults.effectiveness[0] <= 1.0]
    invalid = [i for i in range(campaign.runs) if i not in valid]
    assert len(valid) >= 3 and invalid, "the test campaign must produce both valid and invalid cases"
    return {"fail": valid[1], "nan": valid[2], "invalid": invalid}


def _fake(special):
    return FakeRun(fail=(special["fail"],), nan=(special["nan"],))


def _cmp(df):
    return df.drop(columns=["wall_time_s"]).sort_values(["index", "variant"]).reset_index(drop=True)


@pytest.fixture(scope="module")
def serial_run(campaign, special, tmp_path_factory):
    d = tmp_path_factory.mktemp("serial") / "out"
    out = run_campaign(campaign, d, run_fn=_fake(special), trajectory_fn=fake_trajectory, chunk_size=5)
    return d, out


def test_failures_nans_and_invalid_cases_are_rows(campaign, special, serial_run):
    d, out = serial_run
    df = out.summary
    assert len(df) == campaign.runs * 3 and not df.duplicated(["index", "variant"]).any()
    assert df["index"].tolist() == sorted(df["index"].tolist())
    f = df[df["index"] == special["fail"]]
    assert (f["status"] == "failed").all() and not f["success"].any()
    assert (f["error"] == f"RuntimeError: injected failure in run {special['fail']}").all()  # one line
    assert f["metric.settle_time"].isna().all()
    n = df[df["index"] == special["nan"]]
    assert (n["status"] == "failed").all() and n["error"].str.contains("has_nan").all()
    assert n["metric.final_error_deg"].isna().all() and n["metric.settle_time"].notna().all()
    inv = df[df["index"].isin(special["invalid"])]
    assert (inv["status"] == "invalid").all() and inv["error"].str.startswith("faults.effectiveness").all()
    assert (inv["disp.wheel_effectiveness.0"] > 1.0).all()
    ok = df[df["status"] == "ok"]
    assert len(ok) == len(df) - 3 * (2 + len(special["invalid"]))
    expect = (ok["metric.settle_time"] <= 40.0) & (ok["metric.final_error_deg"] <= 0.08)
    assert (ok["success"] == expect).all() and ok["success"].any() and not ok["success"].all()
    # common random numbers: all variants of a run share the dispersed values
    disp = [c for c in df.columns if c.startswith("disp.")]
    assert (df.groupby("index")[disp].nunique(dropna=False) == 1).all().all()
    # the NaN metric of the baseline (qp_iterations_median) is not a failure
    assert ok[ok["variant"] == "baseline"]["metric.qp_iterations_median"].isna().all()
    # the summary file and provenance
    assert _cmp(pd.read_parquet(d / "summary.parquet")).equals(_cmp(df))
    prov = read_provenance(d)
    assert prov["master_seed"] == 4242 and prov["fingerprint"] == campaign.fingerprint()
    assert prov["campaign_file"]["text"] == TEXT and len(prov["campaign_file"]["sha256"]) == 64
    assert prov["sessions"][-1]["finished_utc"] and prov["sessions"][-1]["rows_new"] == len(df)
    assert prov["platform"]["numpy"] == np.__version__
    assert df["seed_entropy"].eq("4242").all() and (df["seed_spawn_key"] == df["index"].astype(str)).all()


def test_summaries_per_variant(serial_run, special):
    _, out = serial_run
    s = {x.variant: x for x in out.summaries}
    n_inv = len(special["invalid"])
    for v in ("hybrid", "hybrid_no_eso", "baseline"):
        assert s[v].n_invalid == n_inv and s[v].n_failed == 2 and s[v].n_rows == 14
        assert set(s[v].percentiles) == {"settle_time", "peak_torque", "peak_eta", "final_error_deg"}
    # the fake penalises no-ESO and baseline: their settling is later on identical cases
    assert s["hybrid"].percentiles["settle_time"][1] < s["hybrid_no_eso"].percentiles["settle_time"][1]
    assert s["hybrid_no_eso"].percentiles["settle_time"][1] < s["baseline"].percentiles["settle_time"][1]


def test_two_workers_equal_one_worker(campaign, special, serial_run, tmp_path):
    _, ref = serial_run
    with ProcessExecutor(2) as ex:
        out = run_campaign(campaign, tmp_path / "pool", executor=ex, run_fn=_fake(special),
                           trajectory_fn=fake_trajectory, chunk_size=2)
    assert len(list((tmp_path / "pool" / "parts").glob("part-*.parquet"))) == 7
    pd.testing.assert_frame_equal(_cmp(out.summary), _cmp(ref.summary))
    assert [e["index"] for e in out.trajectories] == [e["index"] for e in ref.trajectories]


@pytest.mark.slow
def test_dask_local_cluster_equals_one_worker(campaign, special, serial_run, tmp_path):
    pytest.importorskip("distributed")
    from distributed import LocalCluster

    from flexsat.campaign import DaskExecutor

    _, ref = serial_run
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None) as cluster:
        with DaskExecutor(cluster.scheduler_address) as ex:
            assert ex.workers == 2
            out = run_campaign(campaign, tmp_path / "dask", executor=ex, run_fn=_fake(special),
                               trajectory_fn=fake_trajectory)
    pd.testing.assert_frame_equal(_cmp(out.summary), _cmp(ref.summary))
    assert "dask.distributed" in read_provenance(tmp_path / "dask")["sessions"][-1]["executor"]


def test_resume_after_losing_parts(campaign, special, serial_run, tmp_path):
    src, ref = serial_run
    d = tmp_path / "r"
    shutil.copytree(src, d)
    (d / "summary.parquet").unlink()
    parts = sorted((d / "parts").glob("part-*.parquet"))
    lost = pd.concat([pd.read_parquet(p) for p in parts[:2]])
    for p in parts[:2]:
        p.unlink()
    shutil.copy(parts[2], d / "parts" / (parts[2].stem + "-dup.parquet"))  # a duplicated part
    (d / "parts" / ".part-x.parquet.123.tmp").write_bytes(b"half-written")  # a stale temporary
    out = run_campaign(campaign, d, resume=True, run_fn=_fake(special), trajectory_fn=fake_trajectory)
    assert out.n_new == len(lost) and out.n_skipped == len(ref.summary) - len(lost)
    pd.testing.assert_frame_equal(_cmp(out.summary), _cmp(ref.summary))
    assert not list((d / "parts").glob(".*.tmp"))
    assert len(read_provenance(d)["sessions"]) == 2
    # resuming a complete folder runs nothing
    again = run_campaign(campaign, d, resume=True, run_fn=_fake(special), trajectory_fn=fake_trajectory)
    assert again.n_new == 0
    # extending the campaign adds only the new indices
    more = run_campaign(campaign.with_runs(16), d, resume=True, run_fn=_fake(special), trajectory_fn=fake_trajectory)
    assert more.n_new == 6 and len(more.summary) == 48


def test_folder_guards(campaign, special, serial_run, tmp_path):
    src, _ = serial_run
    with pytest.raises(CampaignError, match="--resume"):
        run_campaign(campaign, src, run_fn=_fake(special))
    changed = loads_campaign(TEXT.replace("seed = 4242", "seed = 4243"))
    with pytest.raises(CampaignError, match="different campaign.*seed"):
        run_campaign(changed, src, resume=True, run_fn=_fake(special))
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / "file.txt").write_text("x")
    with pytest.raises(CampaignError, match="not empty"):
        run_campaign(campaign, tmp_path / "junk", run_fn=_fake(special))


def _write_campaign(tmp_path, runs):
    p = tmp_path / "exec.toml"
    p.write_text(TEXT.replace("runs = 14", f"runs = {runs}"))
    return p


def test_resume_after_killed_process(tmp_path):
    path = _write_campaign(tmp_path, 12)
    d = tmp_path / "killed"
    cmd = [sys.executable, "-m", "flexsat.cli", "campaign", str(path), "--out", str(d), "--chunk-size", "1",
           "--run-fn", "flexsat.campaign.fakes:fake_run_slow", "--no-trajectories"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, cwd=tmp_path)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            if len(list((d / "parts").glob("part-*.parquet"))) >= 3 if (d / "parts").is_dir() else False:
                break
            if proc.poll() is not None:
                pytest.fail("campaign finished before it could be killed: " + proc.stderr.read().decode())
            time.sleep(0.05)
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(timeout=30)
    n_parts = len(list((d / "parts").glob("part-*.parquet")))
    assert 3 <= n_parts < 12 and not (d / "summary.parquet").exists()
    c = load_campaign(path, metric_names=None)
    out = run_campaign(c, d, resume=True, run_fn=fake_run, trajectories=False)
    assert out.n_skipped >= 3 * n_parts - 3 and out.n_new + out.n_skipped == 36
    fresh = run_campaign(c, tmp_path / "fresh", run_fn=fake_run, trajectories=False)
    pd.testing.assert_frame_equal(_cmp(out.summary), _cmp(fresh.summary))


def test_cli_campaign_and_report(tmp_path, capsys):
    path = _write_campaign(tmp_path, 6)
    d = tmp_path / "cli"
    rc = main(["campaign", str(path), "--out", str(d), "--jobs", "1", "--run-fn", "flexsat.campaign.fakes:fake_run",
               "--trajectory-fn", "flexsat.campaign.fakes:fake_trajectory"])
    cap = capsys.readouterr()
    assert rc == 0, cap.err
    assert "\r" not in cap.err  # no progress bar when stderr is not a terminal
    for v in ("hybrid", "hybrid_no_eso", "baseline"):
        assert f"\n{v}: " in cap.out
    assert cap.out.count("(Wilson 95 %)") == 3 and "worst runs" in cap.out and "settle_time" in cap.out
    assert (d / "summary.parquet").is_file() and (d / "trajectories" / "manifest.json").is_file()
    man = json.loads((d / "trajectories" / "manifest.json").read_text())["trajectories"]
    assert man and all(e["file"] for e in man)
    assert {r for e in man for r in e["roles"]} == {"worst", "sample"}

    rc = main(["campaign-report", str(d)])
    assert rc == 0
    html = (d / "report.html").read_text()
    assert html.count("data:image/png;base64,") >= 5
    assert "http://" not in html and "https://" not in html and "<script" not in html
    assert "Wilson" in html and "exec" in html
    assert {p.name for p in (d / "figures").iterdir()} >= {"cdf.png", "success.png", "envelope_sample.png"}

    # --runs override + --resume through the CLI
    rc = main(["campaign", str(path), "--out", str(d), "--resume", "--runs", "8", "--no-trajectories",
               "--run-fn", "flexsat.campaign.fakes:fake_run"])
    cap = capsys.readouterr()
    assert rc == 0 and "6 rows run, 18 already done" in cap.err
    assert len(read_summary(d)) == 24


def test_cli_errors_are_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text(TEXT.replace("seed = 4242", "seed = 4242\ncolour = 1"))
    rc = main(["campaign", str(bad), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "unknown key 'campaign.colour'" in err
    rc = main(["campaign", str(tmp_path / "nope.toml"), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert rc == 2 and "no such campaign file" in err
    rc = main(["campaign-report", str(tmp_path)])
    assert rc == 2 and "not a campaign folder" in capsys.readouterr().err


def test_progress_bar_format():
    from flexsat.cli.progress import ProgressBar

    buf = io.StringIO()
    bar = ProgressBar("campaign", "row", stream=buf, enabled=True)
    bar(0, 20)
    bar(10, 20)
    bar(20, 20)  # closes itself at the total
    bar(20, 20)
    bar.finish()
    s = buf.getvalue()
    assert s.startswith("\r") and "campaign:   0%" in s and "0/20" in s
    assert "campaign: 100%" in s and "20/20" in s and "row/s" in s and s.endswith("\n") and s.count("\n") == 1
    off = io.StringIO()
    quiet = ProgressBar("campaign", "row", stream=off)  # not a terminal: draws nothing
    quiet(5, 20)
    quiet.finish()
    assert off.getvalue() == ""


def test_real_simulator_end_to_end(tmp_path):
    """Two short runs of the shipped smoke campaign with the real closed loop; rerun reproduces exactly."""
    pytest.importorskip("flexsat.sim")
    c = load_campaign(builtin_campaign_path("smoke")).with_runs(2)
    out = run_campaign(c, tmp_path / "e2e", trajectories=False)
    df = out.summary
    assert len(df) == 6
    hyb = df[df["variant"].isin(["hybrid", "hybrid_no_eso"])]
    assert (hyb["status"] == "ok").all(), hyb["error"].tolist()
    assert np.isfinite(hyb["metric.final_error_deg"]).all() and (hyb["metric.has_nan"] == 0).all()
    base = df[df["variant"] == "baseline"]
    assert base["status"].isin(["ok", "failed"]).all()
    assert base[base["status"] == "failed"]["error"].str.len().gt(0).all()
    # rerunning one index reproduces its metrics bit for bit
    from flexsat.metrics import compute_metrics
    from flexsat.sim import simulate

    scn = case_scenario(c, 1, "hybrid")
    again = compute_metrics(simulate(scn), scn).as_dict()
    row = df[(df["index"] == 1) & (df["variant"] == "hybrid")].iloc[0]
    for k, v in again.items():
        col = f"metric.{k}"
        assert (np.isnan(v) and np.isnan(row[col])) or v == row[col], k
    (_, _, traj, err), = run_trajectories(TrajectoryTask(c, ((1, "hybrid"),), __import__(
        "flexsat.campaign.cases", fromlist=["simulate_trajectory"]).simulate_trajectory))
    assert err is None and traj["att_error_deg"].iloc[-1] == row["metric.final_error_deg"]
