"""Real processes killed with SIGKILL, and two processes on one directory.

* A run (``bayes-tactile run`` in a subprocess) is killed at 20 moments drawn from a
  seeded generator: at a random time, during the sampling, inside a checkpoint
  write (the moment ``.chain.h5.tmp-PID`` appears) and inside the netCDF write (the moment
  ``.posterior.nc.tmp-PID`` appears). After every kill the checkpoint on disk is a
  prefix of the uninterrupted chain, every restart says it resumed from exactly that
  checkpoint, and the last restart ends with the uninterrupted chain and summary.
  Two kill sequences of ten run side by side (one per core).
* A campaign (``bayes-tactile campaign``, a local process pool) is killed with its
  workers at random moments; run again, every member is done exactly once, with the
  result of its uninterrupted run.
* A run sent SIGINT (Ctrl-C) or SIGTERM at nine moments, from its imports to the
  netCDF write, says so in one line and exits 130 or 143; it leaves no temporary the
  next run does not clear, and the last restart ends with the uninterrupted chain.
* A second process on a run directory that another one is writing is refused.

These take about a minute and a half and are marked slow.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from bayes_tactile.workflows.run import run

from .calib_helpers import FIXED_C2_Q_GAMMA
from .fault_helpers import RUN_SPECIFIC, assert_same_chain, read_chain, summary, write_fault_run

pytestmark = pytest.mark.slow

SCRIPT = Path(sys.executable).with_name("bayes-tactile")
#: 30 checkpoints of 50 steps, about three seconds of sampling: the kills spread over
#: the start-up, the sampling and its checkpoint writes, and the writing of results.
#: tau_factor 1000 keeps the run from converging before its step cap (with the default
#: rule it converged after a few hundred steps, before the later signals' moments).
KILL_SAMPLER = {
    "chunk": 50,
    "check_every": 50,
    "max_steps": 1500,
    "tau_factor": 1000,
    "stop_early": False,
}
KILLS_PER_SEQUENCE = 10
TIMEOUT = 120.0


def _launch(argv, log):
    return subprocess.Popen(
        [str(SCRIPT), *map(str, argv)],
        stdout=log,
        stderr=subprocess.STDOUT,
        start_new_session=True,  # its own process group: a kill takes its children too
    )


def _kill(proc):
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(timeout=TIMEOUT)
    _wait_until_gone(proc.pid)


def _wait_until_gone(pgid: int) -> None:
    """Wait until no live process of group ``pgid`` is left (zombies do not count).

    SIGKILL reaches a campaign's pool workers too, but they die in their own time: a
    worker still exiting holds its member directory's lock, and a rerun started at
    once would find that member locked ("another process is writing this directory").
    """
    deadline = time.monotonic() + TIMEOUT
    while time.monotonic() < deadline:
        alive = False
        for stat in Path("/proc").glob("[0-9]*/stat"):
            try:
                fields = stat.read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[2]) == pgid and fields[0] != "Z":
                alive = True
                break
        if not alive:
            return
        time.sleep(0.01)
    raise AssertionError(f"processes of group {pgid} still alive after {TIMEOUT} s")


def _holds_lock(directory, pid):
    try:
        return (directory / ".lock").read_text().strip() == str(pid)
    except OSError:
        return False


def _steps(checkpoint: Path) -> int:
    if not checkpoint.exists():
        return 0
    with h5py.File(checkpoint, "r") as f:
        steps = {int(f[g].attrs["iteration"]) for g in f if g.startswith("ensemble_")}
    assert len(steps) == 1
    return steps.pop()


def _plan(rng: np.random.Generator) -> list[tuple[str, float]]:
    """Ten kills: (trigger, parameter), netCDF kills among the last ones."""
    kinds = rng.choice(["time", "sampling", "checkpoint"], size=KILLS_PER_SEQUENCE - 3).tolist()
    kinds += ["netcdf", "time", "netcdf"]
    plan = []
    for kind in kinds:
        if kind == "time":  # from the launch: start-up, MAP search, sampling or writing
            plan.append((kind, float(rng.uniform(0.2, 3.0))))
        elif kind == "sampling":  # after the lock is taken
            plan.append((kind, float(rng.uniform(0.0, 0.8))))
        elif kind == "checkpoint":  # the n-th appearance of .chain.h5.tmp-PID
            plan.append((kind, float(rng.integers(1, 4))))
        else:  # inside the netCDF write, or after it before the results (26-34 ms later)
            plan.append((kind, float(rng.uniform(0.0, 0.02))))
    return plan


def _inode(path):
    try:
        return os.stat(path).st_ino
    except FileNotFoundError:
        return None


def _kill_when(proc, directory, kind, parameter):
    """Wait for the planned moment (or the netCDF write, whichever comes first); kill.

    chain.h5 and posterior.nc are built in memory and written in one write, so their
    temporaries exist for milliseconds and polling can miss one: a checkpoint is also
    seen by chain.h5's new inode (every checkpoint is a rename), and the netCDF write
    by posterior.nc appearing, in which case the kill lands just after it.
    """
    nc_tmp = f".posterior.nc.tmp-{proc.pid}"
    # The checkpoint's temporary (bayes_tactile.io.files.atomic_path).
    chain_tmp = f".chain.h5.tmp-{proc.pid}"
    t0 = time.monotonic()
    locked_at = None
    appearances, present = 0, (directory / chain_tmp).exists()
    last_inode, commits = _inode(directory / "chain.h5"), 0
    while True:
        assert proc.poll() is None, "the run finished before its planned kill"
        now = time.monotonic()
        assert now - t0 < TIMEOUT
        names = set(os.listdir(directory)) if directory.exists() else set()
        tmp = chain_tmp in names
        if tmp and not present:
            appearances += 1
        present = tmp
        inode = _inode(directory / "chain.h5")
        if inode is not None and inode != last_inode:
            commits += 1
        last_inode = inode
        if locked_at is None and _holds_lock(directory, proc.pid):
            locked_at = now
        writing_nc = nc_tmp in names or "posterior.nc" in names
        if kind == "time" and (now - t0 >= parameter or writing_nc):
            break
        if kind == "sampling" and (
            (locked_at is not None and now - locked_at >= parameter) or writing_nc
        ):
            break
        if kind == "checkpoint" and (max(appearances, commits) >= parameter or writing_nc):
            break
        if kind == "netcdf" and writing_nc:
            if nc_tmp in names:
                time.sleep(parameter)
            break
        time.sleep(0.0005)
    _kill(proc)
    names = set(os.listdir(directory)) if directory.exists() else set()
    if nc_tmp in names:
        return "netCDF write"
    if "posterior.nc" in names:
        return "after the netCDF write"
    if not _holds_lock(directory, proc.pid):
        return "start-up"
    if chain_tmp in names:
        return "checkpoint write"
    if _steps(directory / "chain.h5") == KILL_SAMPLER["max_steps"]:
        return "after the last checkpoint"
    return "MAP search or sampling"


def _kill_sequence(run_file, directory, plan, log_dir, record, reference_chain):
    """Launch, kill as planned, check the checkpoint after each kill; then finish."""
    argv = ["run", run_file, "--out", directory, "--no-progress"]
    for i, (kind, parameter) in enumerate(plan):
        before = _steps(directory / "chain.h5")
        log_path = log_dir / f"{directory.name}-{i}.log"
        with open(log_path, "wb") as log:
            proc = _launch(argv, log)
            phase = _kill_when(proc, directory, kind, parameter)
        after = _steps(directory / "chain.h5")
        if after:
            # The last complete checkpoint: the uninterrupted chain's first steps.
            assert_same_chain(directory / "chain.h5", reference_chain, steps=after)
        record.append(
            {
                "kill": i,
                "plan": kind,
                "phase": phase,
                "steps_before": before,
                "steps_after": after,
                "log": log_path.read_text(),
            }
        )
    with open(log_dir / f"{directory.name}-final.log", "wb") as log:
        proc = _launch(argv, log)
        proc.wait(timeout=TIMEOUT)
    record.append(
        {
            "final": proc.returncode,
            "log": (log_dir / f"{directory.name}-final.log").read_text(),
            "steps_before": record[-1]["steps_after"],
        }
    )


def test_a_run_killed_at_20_moments_ends_with_the_uninterrupted_chain(tmp_path):
    run_file = write_fault_run(tmp_path, name="killed", **KILL_SAMPLER)
    reference = run(run_file, out=tmp_path / "reference")
    reference_chain = read_chain(reference.directory / "chain.h5")

    rng = np.random.default_rng(20180403)
    records = {}
    threads = []
    for sequence in ("a", "b"):
        records[sequence] = []
        thread = threading.Thread(
            target=_kill_sequence,
            args=(
                run_file,
                tmp_path / sequence,
                _plan(rng),
                tmp_path,
                records[sequence],
                reference_chain,
            ),
        )
        threads.append(thread)
        thread.start()
    for thread in threads:
        thread.join(timeout=8 * TIMEOUT)
    phases = []
    for sequence, record in records.items():
        directory = tmp_path / sequence
        # A failed check in a thread leaves its record short.
        assert record and "final" in record[-1], (sequence, record)
        for entry in record[:-1]:
            phases.append(entry["phase"])
            # Never a clean start: the checkpoint only grows and is always trusted.
            assert entry["steps_after"] >= entry["steps_before"], entry
            assert "not trusted" not in entry["log"] and "starting clean" not in entry["log"], entry
            # A restart that got as far as reading the checkpoint says where it resumed.
            if "resumed from" in entry["log"]:
                assert (
                    f"resumed from the checkpoint at step {entry['steps_before']} of each"
                    in entry["log"]
                )
        final = record[-1]
        assert final["final"] == 0, final["log"]
        if final["steps_before"]:
            assert (
                f"resumed from the checkpoint at step {final['steps_before']} of each"
                in final["log"]
            )
        assert_same_chain(directory / "chain.h5", reference_chain)
        got, expected = summary(directory), reference.summary
        assert {k: v for k, v in got.items() if k not in RUN_SPECIFIC} == {
            k: v for k, v in expected.items() if k not in RUN_SPECIFIC
        }
        # Nothing left behind: no temporaries, no fallback copy, nothing moved aside.
        assert sorted(p.name for p in directory.iterdir()) == [
            ".bayes_tactile.json",
            ".lock",
            "chain.h5",
            "config.json",
            "config.toml",
            "posterior.nc",
            "summary.json",
        ]
    assert len(phases) == 20
    # The seeded plan lands in each window at least once. chain.h5 and posterior.nc
    # are each written by one write of a buffer built in memory, so a kill inside that
    # write is rare and not required; a kill right after the netCDF write (the file
    # renamed into place, the results not yet written) is.
    assert "MAP search or sampling" in phases, phases
    assert {"netCDF write", "after the netCDF write"} & set(phases), phases


# --------------------------------------------------------------------------------------
# SIGINT and SIGTERM: one line, 130 / 143, nothing left behind, the same chain at the end
# --------------------------------------------------------------------------------------

#: (signal, moment, delay in s): the imports (once ``main`` holds the signals, while the
#: sampler, scipy and h5py load), the sampling, two checkpoint writes and four netCDF
#: writes (each restart after the last checkpoint writes posterior.nc again). The
#: results follow posterior.nc by 26-34 ms on this run (the summary, summary.json) and
#: the process exits 7-10 ms later: a delay past about 20 ms would land after the run.
SIGNAL_PLAN = [
    (signal.SIGINT, "imports", 0.0),
    (signal.SIGTERM, "imports", 0.15),
    (signal.SIGTERM, "sampling", 0.3),
    (signal.SIGINT, "checkpoint", 0.0),
    (signal.SIGTERM, "checkpoint", 0.0),
    (signal.SIGINT, "netcdf", 0.0),
    (signal.SIGTERM, "netcdf", 0.0),
    (signal.SIGINT, "netcdf", 0.01),
    (signal.SIGTERM, "netcdf", 0.015),
]
SIGNAL_LINES = {
    signal.SIGINT: (130, "bayes-tactile run: interrupted; run the command again to resume"),
    signal.SIGTERM: (
        143,
        "bayes-tactile run: terminated (SIGTERM); run the command again to resume",
    ),
}


def _catches_sigterm(pid: int) -> bool:
    """Has the process installed a SIGTERM handler (``main`` has started)?

    Python catches SIGINT from its start-up on, SIGTERM only once ``cli.main`` holds
    the signals; before that the interpreter itself is starting (see cli/app.py).
    """
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False
    caught = next(line for line in status.splitlines() if line.startswith("SigCgt:"))
    return bool(int(caught.split()[1], 16) & (1 << (signal.SIGTERM - 1)))


def _signal_when(proc, directory, moment, delay):
    """Return at the moment (polled every 0.5 ms), ``delay`` seconds after it."""
    nc_tmp = f".posterior.nc.tmp-{proc.pid}"
    chain_tmp = f".chain.h5.tmp-{proc.pid}"
    first_inode = _inode(directory / "chain.h5")
    # A posterior.nc an earlier, interrupted process wrote is not this one's moment.
    first_nc = _inode(directory / "posterior.nc")
    t0 = time.monotonic()
    while True:
        assert proc.poll() is None, f"the run ended before its {moment} signal"
        assert time.monotonic() - t0 < TIMEOUT
        names = set(os.listdir(directory)) if directory.exists() else set()
        if moment == "imports" and _catches_sigterm(proc.pid):
            break
        if moment == "sampling" and _holds_lock(directory, proc.pid):
            break
        # The temporaries live for milliseconds (one write each); a new chain.h5 or
        # posterior.nc inode marks the moment just after, if polling missed them.
        if moment == "checkpoint" and (
            chain_tmp in names or _inode(directory / "chain.h5") not in (None, first_inode)
        ):
            break
        if moment == "netcdf" and (
            nc_tmp in names or _inode(directory / "posterior.nc") not in (None, first_nc)
        ):
            break
        time.sleep(0.0005)
    time.sleep(delay)


def test_sigint_and_sigterm_at_any_moment_give_one_line_and_a_resumable_run(tmp_path):
    run_file = write_fault_run(tmp_path, name="signalled", **KILL_SAMPLER)
    reference = run(run_file, out=tmp_path / "reference")
    reference_chain = read_chain(reference.directory / "chain.h5")
    directory = tmp_path / "signalled"
    argv = ["run", run_file, "--out", directory, "--no-progress", "--quiet"]
    for i, (signum, moment, delay) in enumerate(SIGNAL_PLAN):
        before = _steps(directory / "chain.h5")
        out_path, err_path = tmp_path / f"{i}.out", tmp_path / f"{i}.err"
        with open(out_path, "wb") as out, open(err_path, "wb") as err:
            proc = subprocess.Popen(
                [str(SCRIPT), *map(str, argv)], stdout=out, stderr=err, start_new_session=True
            )
            _signal_when(proc, directory, moment, delay)
            os.killpg(proc.pid, signum)
            status = proc.wait(timeout=TIMEOUT)
        where = (i, signal.Signals(signum).name, moment, delay)
        stdout, stderr = out_path.read_text(), err_path.read_text()
        expected_status, line = SIGNAL_LINES[signum]
        assert (status, stderr) == (expected_status, line + "\n"), (where, stdout, stderr)
        assert "Traceback" not in stdout and "Exception ignored" not in stdout, (where, stdout)
        # A checkpoint copy cut short stays as chain.h5.tmp, which the next run clears
        # (io.files.remove_stale_temporaries) and the sampler overwrites; the atomic
        # writes' .NAME.tmp-PID files are removed on the way out.
        names = sorted(os.listdir(directory)) if directory.exists() else []
        assert [n for n in names if ".tmp" in n] in ([], ["chain.h5.tmp"]), (where, names)
        after = _steps(directory / "chain.h5")
        assert after >= before, where
        if after:
            assert_same_chain(directory / "chain.h5", reference_chain, steps=after)
    final = subprocess.run(
        [str(SCRIPT), *map(str, argv)], capture_output=True, text=True, timeout=TIMEOUT
    )
    assert final.returncode == 0, final.stderr
    assert_same_chain(directory / "chain.h5", reference_chain)
    got, expected = summary(directory), reference.summary
    assert {k: v for k, v in got.items() if k not in RUN_SPECIFIC} == {
        k: v for k, v in expected.items() if k not in RUN_SPECIFIC
    }
    assert sorted(p.name for p in directory.iterdir()) == [
        ".bayes_tactile.json",
        ".lock",
        "chain.h5",
        "config.json",
        "config.toml",
        "posterior.nc",
        "summary.json",
    ]


# --------------------------------------------------------------------------------------
# Two processes on one run directory
# --------------------------------------------------------------------------------------


def test_a_second_process_on_a_run_directory_is_refused(tmp_path):
    run_file = write_fault_run(tmp_path, name="shared")
    directory = tmp_path / "shared"
    with open(tmp_path / "first.log", "wb") as log:
        first = _launch(["run", run_file, "--no-progress"], log)
        # Hold the first process while it owns the directory (SIGSTOP keeps the lock).
        t0 = time.monotonic()
        while not _holds_lock(directory, first.pid):
            assert first.poll() is None and time.monotonic() - t0 < TIMEOUT
            time.sleep(0.001)
        os.killpg(first.pid, signal.SIGSTOP)
        try:
            before = sorted(p.name for p in directory.iterdir())
            second = subprocess.run(
                [str(SCRIPT), "run", str(run_file), "--no-progress"],
                capture_output=True,
                text=True,
                timeout=TIMEOUT,
            )
            after = sorted(p.name for p in directory.iterdir())
        finally:
            os.killpg(first.pid, signal.SIGCONT)
        assert first.wait(timeout=TIMEOUT) == 0
    assert second.returncode == 2
    assert second.stdout == ""
    assert second.stderr == (
        f"bayes-tactile run: error: {directory}: another process (pid {first.pid}) is writing "
        "this directory; wait for it to finish\n"
    )
    assert after == before  # the refused process wrote nothing
    assert (directory / "summary.json").is_file()
    assert not list(directory.glob("replaced-*"))


# --------------------------------------------------------------------------------------
# A campaign killed at random moments
# --------------------------------------------------------------------------------------

CAMPAIGN_PRIOR = (
    """
[C1]
distribution = "normal"
mu = {mu}
sigma = {sigma}
unit = "kPa"
"""
    + FIXED_C2_Q_GAMMA  # no braces in it, so .format leaves it alone
)


def _campaign(directory: Path) -> Path:
    for name, mu, sigma in (("narrow", 140.0, 30.0), ("wide", 140.0, 300.0)):
        (directory / f"{name}.toml").write_text(
            textwrap.dedent(CAMPAIGN_PRIOR.format(mu=mu, sigma=sigma))
        )
    lines = [
        'name = "killed-campaign"',
        'datasets = ["paper-table1"]',
        'priors = ["narrow.toml", "wide.toml"]',
        "seeds = [11, 12]",
        "[likelihoods.normal]",
        'observables = ["F"]',
        'F = { family = "normal", sigma = 0.3, sigma_unit = "N" }',
        "[sampler]",
    ]
    sampler = {
        "ensembles": 2,
        "walkers": 8,
        "chunk": 100,
        "check_every": 100,
        # Long enough (about a second a member) for the kills below to land inside
        # members; never converged, so each member runs all of them.
        "max_steps": 2000,
        "stop_early": False,
        "tau_factor": 1000,
        "prior_draws": 100,
        "progress": False,
    }
    lines += [f"{k} = {json.dumps(v)}" for k, v in sampler.items()]
    path = directory / "campaign.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


def _member_work_since(campaign, launched: float) -> bool:
    """Has a member's run written its configuration or a checkpoint since ``launched``?"""
    for member in campaign.members:
        for name in ("config.json", "chain.h5"):
            try:
                if (member.directory / name).stat().st_mtime >= launched:
                    return True
            except OSError:
                pass
    return False


def test_a_campaign_killed_at_random_moments_runs_every_member_exactly_once(tmp_path):
    from bayes_tactile.workflows.campaign.config import load_campaign
    from bayes_tactile.workflows.campaign.members import FINISHED
    from bayes_tactile.workflows.campaign.runner import run_campaign

    config = _campaign(tmp_path)
    out = tmp_path / "out"
    campaign = load_campaign(config, out=out)
    assert len(campaign.members) == 4
    # Each member's uninterrupted run, in this process.
    reference = {
        m.name: run(m.config, out=tmp_path / "reference" / m.name).summary for m in campaign.members
    }

    rng = np.random.default_rng(1430)
    argv = ["campaign", config, "--out", out, "--workers", "2", "--no-progress"]
    # One kill at a random time from the launch, two at random times once the members'
    # runs have begun (the start-up of a campaign, its pool included, takes seconds).
    plan = [
        ("launch", rng.uniform(0.5, 3.0)),
        ("members", rng.uniform(0.0, 1.5)),
        ("members", rng.uniform(0.0, 1.5)),
    ]
    interrupted_members = []
    for i, (start, delay) in enumerate(plan):
        with open(tmp_path / f"campaign-{i}.log", "wb") as log:
            launched = time.time()
            proc = _launch(argv, log)
            t0 = time.monotonic()
            while start == "members" and not _member_work_since(campaign, launched):
                assert proc.poll() is None, (tmp_path / f"campaign-{i}.log").read_text()
                assert time.monotonic() - t0 < TIMEOUT
                time.sleep(0.005)
            t1 = time.monotonic()
            while time.monotonic() - t1 < delay and proc.poll() is None:
                time.sleep(0.005)
            assert proc.poll() is None, (tmp_path / f"campaign-{i}.log").read_text()
            _kill(proc)  # the campaign process, its process pool and the pool's workers
        interrupted_members.append(
            sum(
                (m.directory / "chain.h5").is_file()
                and not (m.directory / "summary.json").is_file()
                for m in campaign.members
            )
        )
    assert sum(interrupted_members) >= 1, interrupted_members  # some kill landed inside a member
    # Run again (in this process, without the report): everything finishes.
    result = run_campaign(campaign, workers=2, progress=False, report=False, loo=False)
    assert set(result.statuses.values()) <= set(FINISHED), result.statuses
    for member in campaign.members:
        directory = member.directory
        got, expected = summary(directory), reference[member.name]
        assert {k: v for k, v in got.items() if k not in RUN_SPECIFIC} == {
            k: v for k, v in expected.items() if k not in RUN_SPECIFIC
        }, member.name
        # Done exactly once: never finished twice (a second finish would have moved the
        # first aside or been refused), at most one finished attempt on record (a member
        # killed after its summary.json but before its record has none), none failed.
        assert not list(directory.glob("replaced-*")), member.name
        attempts = json.loads((directory / "member.json").read_text())["attempts"]
        assert sum(a["status"] in FINISHED for a in attempts) <= 1, attempts
        assert not [a for a in attempts if a["status"] == "failed"], attempts
        assert not [
            p.name for p in directory.iterdir() if ".tmp" in p.name or p.name.endswith(".prev")
        ]
    # A third call finds nothing to do.
    again = run_campaign(campaign, workers=2, progress=False, report=False, loo=False)
    assert again.records == {}
