"""Crash recovery: no process outlives a killed campaign, resume repairs a damaged folder, bad input fails fast."""

import json
import logging
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from flexsat.campaign import CampaignError, load_campaign, loads_campaign, read_provenance, run_campaign
from flexsat.campaign.executors import check_scheduler_address
from flexsat.campaign.fakes import fake_run
from flexsat.cli import main

SRC = str(Path(__file__).resolve().parents[1] / "src")

TEXT = """
[campaign]
name = "crash"
scenario = "S2"
runs = 12
seed = 777

[[variant]]
name = "hybrid"
[[variant]]
name = "baseline"
kind = "baseline"

[success]
final_error_deg = { le = 0.08 }

[dispersion.inertia_scale]
dist = "uniform"
low = 0.7
high = 1.3
[dispersion.attitude]
mode = "random_axis"
angle_deg = { dist = "so3_angle", high = 90.0 }
"""


def _cmp(df):
    return df.drop(columns=["wall_time_s"]).sort_values(["index", "variant"]).reset_index(drop=True)


@pytest.fixture
def campaign():
    return loads_campaign(TEXT, "crash.toml")


@pytest.fixture
def fresh(campaign, tmp_path):
    return run_campaign(campaign, tmp_path / "fresh", run_fn=fake_run, trajectories=False, chunk_size=3)


# ------------------------------------------------------------------------------------ kill -9


def _ppids() -> dict[int, int]:
    """pid -> parent pid of every process, from /proc/*/stat (``task/*/children`` is not in every kernel)."""
    out = {}
    for st in Path("/proc").glob("[0-9]*/stat"):
        try:
            out[int(st.parent.name)] = int(st.read_text().rsplit(")", 1)[1].split()[1])
        except (OSError, ValueError, IndexError):
            pass
    return out


def _descendants(pid: int) -> set[int]:
    pp = _ppids()
    seen, todo = set(), [pid]
    while todo:
        p = todo.pop()
        for c, parent in pp.items():
            if parent == p and c not in seen:
                seen.add(c)
                todo.append(c)
    return seen


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state != "Z"  # a zombie has ended; its reaper just has not collected it


def _kill_9_and_check(proc, tree: set[int], what: str) -> None:
    """``kill -9`` the process, then assert that none of ``tree`` is alive 5 s later."""
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=10)
    t_kill = time.monotonic()
    while time.monotonic() - t_kill < 5.0 and any(_alive(p) for p in tree):
        time.sleep(0.05)
    left = {p: Path(f"/proc/{p}/cmdline").read_bytes()[:100] for p in tree if _alive(p)}
    assert not left, f"alive 5 s after kill -9 of {what}: {left}"


def _reap(proc, tree: set[int]) -> None:
    """Never leave strays behind, even when an assertion failed."""
    if proc.poll() is None:
        proc.kill()
        proc.wait()
    for p in tree:
        if _alive(p):
            try:
                os.kill(p, signal.SIGKILL)
            except OSError:
                pass
    proc.stderr.close()


_LIBRARY = """
import sys
from flexsat.campaign import ProcessExecutor, load_campaign, run_campaign
from flexsat.campaign.fakes import fake_run_slow
with ProcessExecutor(2, context=sys.argv[3]) as ex:
    run_campaign(load_campaign(sys.argv[1], metric_names=None), sys.argv[2], executor=ex, run_fn=fake_run_slow,
                 trajectories=False, chunk_size=1)
"""


@pytest.mark.skipif(not Path("/proc/self/stat").is_file(), reason="needs /proc (Linux)")
@pytest.mark.parametrize("how", ["cli", "forkserver"])
def test_kill_9_leaves_no_process_alive_within_5_s(tmp_path, how):
    path = tmp_path / "crash.toml"
    path.write_text(TEXT.replace("runs = 12", "runs = 200"))
    d = tmp_path / "out"
    if how == "cli":  # the default pool (spawn on Linux: PR_SET_PDEATHSIG on the workers)
        cmd = [sys.executable, "-m", "flexsat", "campaign", str(path), "--out", str(d), "--jobs", "2",
               "--chunk-size", "1", "--run-fn", "flexsat.campaign.fakes:fake_run_slow", "--no-trajectories"]
    else:  # forkserver: the workers' parent is the forkserver; the parent-sentinel thread ends them
        cmd = [sys.executable, "-c", _LIBRARY, str(path), str(d), how]
    env = {**os.environ, "PYTHONPATH": SRC}
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, cwd=tmp_path, env=env)
    tree: set[int] = set()
    try:
        deadline = time.monotonic() + 240  # a cold numba cache: the CLI compiles kernels before starting workers
        while time.monotonic() < deadline:
            if proc.poll() is not None:
                pytest.fail("campaign ended before it could be killed: " + proc.stderr.read().decode())
            tree |= _descendants(proc.pid)
            if (d / "parts").is_dir() and len(list((d / "parts").glob("part-*.parquet"))) >= 2:
                tree |= _descendants(proc.pid)
                break
            time.sleep(0.05)
        else:
            pytest.fail("campaign wrote no parts in time")
        workers = [p for p in tree if _alive(p)]
        assert len(workers) >= 3, "expected 2 workers and a resource tracker"  # (+ forkserver)
        _kill_9_and_check(proc, tree, "the campaign")
    finally:
        _reap(proc, tree)
    # what was finished is intact and resumes to the same table
    c = load_campaign(path, metric_names=None).with_runs(12)
    out = run_campaign(c, d, resume=True, run_fn=fake_run, trajectories=False)
    ref = run_campaign(c, tmp_path / "ref", run_fn=fake_run, trajectories=False)
    assert out.n_skipped >= 2
    pd.testing.assert_frame_equal(_cmp(out.summary), _cmp(ref.summary))


# ------------------------------------------------------------------------------------ damaged folders


def _interrupted(campaign, src, d):
    """A copy of a finished folder as a crash leaves it: no summary, the last part lost."""
    import shutil

    shutil.copytree(src, d)
    (d / "summary.parquet").unlink()
    parts = sorted((d / "parts").glob("part-*.parquet"))
    parts[-1].unlink()
    return parts[:-1]


def test_resume_rebuilds_a_truncated_provenance(campaign, fresh, tmp_path, caplog):
    d = tmp_path / "r"
    _interrupted(campaign, fresh.directory, d)
    prov = d / "provenance.json"
    prov.write_bytes(prov.read_bytes()[: prov.stat().st_size // 2])
    with pytest.raises(CampaignError, match=r"provenance\.json is damaged.*--resume"):
        run_campaign(campaign, d, run_fn=fake_run, trajectories=False)
    with caplog.at_level(logging.WARNING, logger="flexsat.campaign"):
        out = run_campaign(campaign, d, resume=True, run_fn=fake_run, trajectories=False)
    warned = [r.getMessage() for r in caplog.records if "provenance.json" in r.getMessage()]
    assert len(warned) == 1 and str(prov) in warned[0] and "rebuilt" in warned[0]
    assert out.n_new == 6 and out.n_skipped == 18  # only the lost part's runs (3 indices x 2 variants)
    pd.testing.assert_frame_equal(_cmp(out.summary), _cmp(fresh.summary))
    rec = read_provenance(d)
    assert rec["fingerprint"] == campaign.fingerprint() and "reason" in rec["rebuilt"]
    assert len(rec["sessions"]) == 1 and rec["sessions"][0]["finished_utc"]
    # the next resume reads the rebuilt record like any other
    assert run_campaign(campaign, d, resume=True, run_fn=fake_run, trajectories=False).n_new == 0


def test_resume_rebuilds_a_missing_provenance(campaign, fresh, tmp_path, caplog):
    d = tmp_path / "r"
    _interrupted(campaign, fresh.directory, d)
    (d / "provenance.json").unlink()
    with pytest.raises(CampaignError, match="not empty and holds no campaign"):
        run_campaign(campaign, d, run_fn=fake_run, trajectories=False)
    with caplog.at_level(logging.WARNING, logger="flexsat.campaign"):
        out = run_campaign(campaign, d, resume=True, run_fn=fake_run, trajectories=False)
    assert any("provenance.json is missing" in r.getMessage() for r in caplog.records)
    pd.testing.assert_frame_equal(_cmp(out.summary), _cmp(fresh.summary))


def test_damaged_provenance_with_parts_of_another_campaign_is_refused(campaign, fresh, tmp_path):
    d = tmp_path / "r"
    _interrupted(campaign, fresh.directory, d)
    (d / "provenance.json").write_text('{"kind": "flexsat-campaign", "sessions": [')
    other = loads_campaign(TEXT.replace("seed = 777", "seed = 778"), "crash.toml")
    with pytest.raises(CampaignError, match=r"provenance\.json is damaged.*not made by this campaign"):
        run_campaign(other, d, resume=True, run_fn=fake_run, trajectories=False)
    assert (d / "provenance.json").read_text().endswith("[")  # left as it was
    with pytest.raises(CampaignError, match=r"provenance\.json is damaged"):
        read_provenance(d)


@pytest.mark.parametrize("damage", ["truncated", "empty", "foreign"])
def test_unreadable_part_is_moved_aside_and_its_runs_rerun(campaign, fresh, tmp_path, caplog, damage):
    d = tmp_path / "r"
    parts = _interrupted(campaign, fresh.directory, d)
    bad = parts[1]
    n_bad = len(pd.read_parquet(bad))
    if damage == "truncated":
        bad.write_bytes(bad.read_bytes()[:-40])
    elif damage == "empty":
        bad.write_bytes(b"")
    else:  # a valid Parquet file that is not a result table
        pd.DataFrame({"x": [1.0]}).to_parquet(bad)
    with caplog.at_level(logging.WARNING, logger="flexsat.campaign"):
        out = run_campaign(campaign, d, resume=True, run_fn=fake_run, trajectories=False)
    warned = [r.getMessage() for r in caplog.records if bad.name in r.getMessage()]
    assert len(warned) == 1 and "moved to" in warned[0]
    assert not bad.exists() and (d / "parts" / "damaged" / bad.name).is_file()
    assert out.n_new == 6 + n_bad and out.n_skipped == 24 - out.n_new
    pd.testing.assert_frame_equal(_cmp(out.summary), _cmp(fresh.summary))
    assert sorted(set(zip(out.summary["index"], out.summary["variant"]))) == sorted(
        zip(out.summary["index"], out.summary["variant"]))  # no duplicate rows


# ------------------------------------------------------------------------------------ bad input


def test_scheduler_address_format():
    for ok in ("tcp://127.0.0.1:8786", "127.0.0.1:8786", "tls://sched.example.org:8786", "tcp://[::1]:8786",
               "inproc://10.0.0.1/1234/1"):
        check_scheduler_address(ok)
    for bad, why in [("notanaddress", "no port"), ("http://h:1", "unknown protocol"), ("tcp://h:70000", "range"),
                     ("tcp://h:p", "not a scheduler address"), ("", "not a scheduler address")]:
        with pytest.raises(CampaignError, match=why):
            check_scheduler_address(bad)


def _campaign_file(tmp_path):
    p = tmp_path / "crash.toml"
    p.write_text(TEXT)
    return p


def test_bad_scheduler_fails_fast_with_one_line(tmp_path, capsys):
    path = _campaign_file(tmp_path)
    t0 = time.monotonic()
    rc = main(["campaign", str(path), "--out", str(tmp_path / "o"), "--scheduler", "notanaddress",
               "--run-fn", "flexsat.campaign.fakes:fake_run"])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "notanaddress" in err and time.monotonic() - t0 < 3
    pytest.importorskip("distributed")
    with socket.socket() as s:  # a bound port with no listener: connections are refused
        s.bind(("127.0.0.1", 0))
        addr = f"tcp://127.0.0.1:{s.getsockname()[1]}"
        t0 = time.monotonic()
        rc = main(["campaign", str(path), "--out", str(tmp_path / "o"), "--scheduler", addr,
                   "--scheduler-timeout", "1", "--run-fn", "flexsat.campaign.fakes:fake_run"])
        wall = time.monotonic() - t0
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and f"cannot connect to the dask scheduler at {addr}" in err, err
    assert wall < 10
    assert not (tmp_path / "o").exists()


def test_non_utf8_campaign_file_is_named(tmp_path, capsys):
    p = tmp_path / "latin1.toml"
    p.write_bytes(TEXT.replace('name = "crash"', 'name = "crash"\ndescription = "d\xe9j\xe0"').encode("latin-1"))
    rc = main(["campaign", str(p), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and str(p) in err and "UTF-8" in err and "line 4" in err


# ------------------------------------------------------------------------------------ host information


def test_host_information_is_optional(campaign, tmp_path, monkeypatch):
    import platform

    path = _campaign_file(tmp_path)
    cmd = [sys.executable, "-m", "flexsat", "campaign", str(path.resolve()), f"--out={tmp_path / 'x'}"]
    kw = dict(run_fn=fake_run, trajectories=False, command=cmd, campaign_path=str(path.resolve()))
    run_campaign(campaign, tmp_path / "with", **kw)
    text = (tmp_path / "with" / "provenance.json").read_text()
    rec = json.loads(text)
    assert rec["host_info"] is True and rec["platform"]["node"] == platform.node()
    assert rec["campaign_file"]["path"] == str(path.resolve()) and str(tmp_path) in text

    run_campaign(campaign, tmp_path / "without", host_info=False, **kw)
    monkeypatch.setenv("FLEXSAT_NO_HOST_INFO", "1")
    run_campaign(campaign, tmp_path / "env", **kw)
    for d in ("without", "env"):
        text = (tmp_path / d / "provenance.json").read_text()
        rec = json.loads(text)
        assert rec["host_info"] is False and "node" not in rec["platform"] and rec["platform"]["machine"]
        assert str(tmp_path) not in text and os.path.dirname(sys.executable) not in text
        assert rec["campaign_file"]["path"] == "crash.toml"
        assert rec["sessions"][0]["command"] == [os.path.basename(sys.executable), "-m", "flexsat", "campaign",
                                                 "crash.toml", "--out=x"]


@pytest.mark.skipif(not Path("/proc/self/stat").is_file(), reason="needs /proc (Linux)")
def test_kill_9_of_reproduce_with_jobs_leaves_no_worker_alive_within_5_s(tmp_path):
    """``flexsat reproduce --jobs 2`` uses the same dying-with-the-parent pool (flexsat.workers)."""
    cmd = [sys.executable, "-m", "flexsat", "reproduce", "--quick", "--jobs", "2", "--out", str(tmp_path / "r")]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, cwd=tmp_path,
                            env={**os.environ, "PYTHONPATH": SRC})
    tree: set[int] = set()
    try:
        deadline = time.monotonic() + 240  # a cold cache: the parent compiles before it starts workers
        while time.monotonic() < deadline:
            if proc.poll() is not None:
                pytest.fail("reproduce ended before its workers were seen: " + proc.stderr.read().decode()[-500:])
            tree |= _descendants(proc.pid)
            workers = [p for p in tree if _alive(p) and b"multiprocessing" in Path(f"/proc/{p}/cmdline").read_bytes()]
            if len(workers) >= 2:
                break
            time.sleep(0.02)
        else:
            pytest.fail("reproduce started no workers in time")
        _kill_9_and_check(proc, tree, "reproduce")
    finally:
        _reap(proc, tree)
