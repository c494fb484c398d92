"""Faults during a campaign: a killed worker, a member directory that cannot
be made, a Dask worker that dies after finishing a member and before reporting it.

Everything is real: a forkserver process pool whose worker kills itself with
SIGKILL (what the kernel's out-of-memory killer sends), a file where a member's
directory must go, and a dask.distributed LocalCluster on 127.0.0.1 whose worker
process is killed with SIGKILL. The members are the small force-only runs of
test_campaign.py (about a second each); the killing is done by the function the
worker runs per member (``run_members(..., execute=...)``), a module-level wrapper
of :func:`execute_member` defined here, so the campaign code under test is the
shipped one.
"""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from bayes_tactile.cli.app import main
from bayes_tactile.io.files import directory_lock, write_marker
from bayes_tactile.workflows.campaign.config import load_campaign
from bayes_tactile.workflows.campaign.execute import (
    MemberTask,
    execute_member,
    member_status,
    run_members,
)
from bayes_tactile.workflows.campaign.members import FINISHED
from bayes_tactile.workflows.campaign.runner import CAMPAIGN_KIND

from .test_campaign import _campaign_file, _prior

#: The prior label of the member whose worker dies.
VICTIM = "killer"


def _kill_the_victim(task: MemberTask) -> dict:
    """Run the member, except that the victim's process kills itself first, every time."""
    if task.member.settings["prior"] == VICTIM:
        os.kill(os.getpid(), signal.SIGKILL)
    return execute_member(task)


def _finish_then_die_once(task: MemberTask) -> dict:
    """Run the member, then (the first time only) kill the worker before it can report."""
    record = execute_member(task)
    marker = task.member.directory / "test-worker-died"
    if not marker.exists():
        marker.touch()
        os.kill(os.getpid(), signal.SIGKILL)
    return record


def _three_members(folder, name: str):
    for label, sd in (("narrow", 30.0), (VICTIM, 100.0), ("wide", 300.0)):
        _prior(folder / f"{label}.toml", 140.0, sd)
    priors = ["narrow.toml", f"{VICTIM}.toml", "wide.toml"]
    return _campaign_file(folder, priors, likelihoods=("normal",), name=name)


def _attempts(member) -> list[dict]:
    return json.loads((member.directory / "member.json").read_text())["attempts"]


def test_a_member_that_kills_its_worker_fails_alone(tmp_path):
    campaign = load_campaign(_three_members(tmp_path, "killed"), out=tmp_path / "out")
    by_prior = {m.settings["prior"]: m for m in campaign.members}
    records = run_members(campaign.members, workers=2, progress=False, execute=_kill_the_victim)
    victim = records[by_prior[VICTIM].name]
    assert victim["status"] == "failed"
    assert victim["message"].startswith("worker lost: BrokenProcessPool"), victim["message"]
    assert "(twice, the second time alone)" in victim["message"], victim["message"]
    assert [a["status"] for a in _attempts(by_prior[VICTIM])] == ["failed"]
    for label in ("narrow", "wide"):
        member = by_prior[label]
        assert records[member.name]["status"] in FINISHED, records[member.name]
        # Perhaps broken off with the pool (no record: its process was ended) and run
        # again alone: finished once, never blamed.
        assert [a["status"] for a in _attempts(member)] == [records[member.name]["status"]]
    # The next call retries the failed member only.
    again = run_members(campaign.members, workers=2, progress=False)
    assert list(again) == [by_prior[VICTIM].name]
    assert member_status(by_prior[VICTIM])[0] in FINISHED


def test_a_member_directory_that_cannot_be_made_fails_that_member_only(tmp_path, capsys):
    config = _three_members(tmp_path, "blocked")
    campaign = load_campaign(config)
    blocked = next(m for m in campaign.members if m.settings["prior"] == VICTIM)
    # The campaign's own folder (marked), with a file where one member's folder goes.
    blocked.directory.parent.mkdir(parents=True)
    write_marker(campaign.out, CAMPAIGN_KIND)
    blocked.directory.write_text("a file where the member's directory must go\n")

    assert main(["campaign", str(config), "--workers", "2", "--no-progress"]) == 1
    err = capsys.readouterr().err
    assert f"FAILED {blocked.name}: FileExistsError" in err
    state = json.loads((campaign.out / "campaign.json").read_text())
    statuses = {m["name"]: m["status"] for m in state["members"]}
    assert statuses.pop(blocked.name) == "failed"
    assert set(statuses.values()) <= set(FINISHED) and len(statuses) == 2
    message = next(m["message"] for m in state["members"] if m["name"] == blocked.name)
    assert "FileExistsError" in message and "member.json not written" in message
    with open(campaign.out / "campaign.csv", newline="", encoding="utf-8") as fh:
        rows = {r["member"]: r for r in csv.DictReader(fh)}
    assert rows[blocked.name]["status"] == "failed" and rows[blocked.name]["attempts"] == "1"
    page = (campaign.out / "report" / "index.html").read_text(encoding="utf-8")
    assert "FAILED MEMBERS" in page and blocked.name in page


def test_a_dask_worker_lost_after_finishing_leaves_one_finished_attempt(tmp_path):
    from distributed import LocalCluster

    config = _campaign_file(tmp_path, ["narrow.toml"], likelihoods=("normal",), name="lost")
    _prior(tmp_path / "narrow.toml", 140.0, 30.0)
    campaign = load_campaign(config, out=tmp_path / "out")
    (member,) = campaign.members
    with LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address="127.0.0.1:0",
    ) as cluster:  # the dashboard on a free loopback port: 8787 may be taken
        records = run_members(
            campaign.members,
            scheduler=cluster.scheduler_address,
            progress=False,
            execute=_finish_then_die_once,
        )
    # The task ran twice (the first worker died after the run), the member once.
    assert (member.directory / "test-worker-died").is_file()
    attempts = _attempts(member)
    assert len(attempts) == 1 and attempts[0]["status"] in FINISHED, attempts
    assert "another process" not in attempts[0]["message"]
    assert records[member.name]["status"] == attempts[0]["status"]
    assert records[member.name]["pid"] == attempts[0]["pid"]
    assert member_status(member)[3] == 1


def test_temporaries_a_killed_campaign_left_in_a_member_directory_are_removed(tmp_path):
    """A campaign killed while writing a member's run.toml or member.json leaves
    ``.NAME.tmp-PID`` beside them (io/files.py's atomic writes); the next campaign
    removes them, under the member directory's lock, and nothing else."""
    campaign = load_campaign(_three_members(tmp_path, "stale"), out=tmp_path / "out")
    member = campaign.members[0]
    member.directory.mkdir(parents=True)
    stale = [".run.toml.tmp-99999999", ".member.json.tmp-99999999"]
    for name in stale:
        (member.directory / name).write_text("half written\n")
    (member.directory / "notes.txt").write_text("the user's, kept\n")
    records = run_members([member], workers=1, progress=False)
    assert records[member.name]["status"] in FINISHED, records[member.name]
    left = {p.name for p in member.directory.iterdir()}
    assert not left & set(stale)
    assert "notes.txt" in left


def test_a_member_another_process_holds_is_reported_interrupted_not_failed(tmp_path):
    """A worker of a campaign killed a moment ago may still hold a member's directory
    when the campaign is run again: that member was not attempted, so it is reported
    as interrupted (to be run again), with the holder named, and its member.json is
    left to the holder."""
    campaign = load_campaign(_three_members(tmp_path, "held"), out=tmp_path / "out")
    member = campaign.members[0]
    with directory_lock(member.directory):
        records = run_members([member], workers=1, progress=False)
    record = records[member.name]
    assert record["status"] == "interrupted", record
    assert f"pid {os.getpid()}" in record["message"], record["message"]
    assert "run the campaign again" in record["message"]
    assert not (member.directory / "member.json").exists()
    # Once the holder is gone, the member runs.
    records = run_members([member], workers=1, progress=False)
    assert records[member.name]["status"] in FINISHED, records[member.name]


def _worker_pid(_task: object) -> int:
    return os.getpid()


def _busy(seconds: float) -> None:
    import time

    time.sleep(seconds)


def test_workers_of_a_killed_campaign_end_instead_of_waiting_forever(tmp_path):
    """SIGKILL of the process that started the pool (the OOM killer, kill -9) leaves
    its workers without anyone to give them tasks; they exit within a second or two,
    instead of holding their memory (and the forkserver) until the machine reboots."""
    code = (
        "import os, signal\n"
        "from bayes_tactile.workflows.campaign.execute import local_pool\n"
        "from tests.test_campaign_faults import _busy, _worker_pid\n"
        "pool = local_pool(2)\n"
        "pids = set(pool.map(_worker_pid, range(8)))\n"
        "for pid in sorted(pids): print(pid, flush=True)\n"
        "busy = [pool.submit(_busy, 60) for _ in range(2)]\n"
        "os.kill(os.getpid(), signal.SIGKILL)\n"
    )
    root = Path(__file__).resolve().parents[1]
    proc = subprocess.run(
        [sys.executable, "-c", code], cwd=root, capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    pids = [int(line) for line in proc.stdout.split()]
    assert pids, proc.stderr
    deadline = time.monotonic() + 20
    alive = pids
    while alive and time.monotonic() < deadline:
        time.sleep(0.2)
        alive = [pid for pid in pids if _running(pid)]
    assert not alive, f"workers {alive} outlived the killed campaign"


def _running(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    with open(f"/proc/{pid}/stat") as stat:  # a zombie has ended: only its entry is left
        return stat.read().split(")")[-1].split()[0] != "Z"


def test_a_scheduler_without_dask_installed_is_refused_before_anything_runs(
    tmp_path, capsys, monkeypatch
):
    # An entry of None in sys.modules makes `import distributed` raise ImportError,
    # as it does where the optional `dask` extra is not installed.
    monkeypatch.setitem(sys.modules, "distributed", None)
    config = _three_members(tmp_path, "no-dask")
    argv = ["campaign", str(config), "--scheduler", "tcp://127.0.0.1:8786", "--no-progress"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "--scheduler tcp://127.0.0.1:8786" in err
    assert "pip install 'bayes_tactile[dask]'" in err
    assert not load_campaign(config).out.exists()
