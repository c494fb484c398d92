"""A really full file system: ``bayes-tactile run`` in a subprocess on a small tmpfs.

The other disk-full tests (tests/test_faults.py) make one ``os`` call fail in-process;
here the file system itself is full, so every layer (HDF5, netCDF, the atomic writes)
meets a real ``ENOSPC``. Before, a full disk during a checkpoint made HDF5 fail on
the writer thread, left ``chain.h5.tmp`` filling the disk and crashed the interpreter
at exit (status 139, no error line). Required: exit 2, one line naming the file and
what is intact, no temporary left, and, once space is freed (the tmpfs remounted
larger), a resume that ends with the uninterrupted chain and summary.

The tmpfs is sized from the file sizes of a reference run on an ordinary disk (the
files of a seed are the same size on every file system), so that the first
checkpoint fits and the second does not, or the final checkpoint fits and
``posterior.nc`` does not. Mounting needs root (CAP_SYS_ADMIN); elsewhere the tests
are skipped with that reason. Real processes, about a minute: marked slow.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from bayes_tactile.workflows.run import run

from .fault_helpers import (
    assert_same_chain,
    assert_same_summary,
    one_line,
    read_chain,
    write_fault_run,
)

pytestmark = pytest.mark.slow

SCRIPT = Path(sys.executable).with_name("bayes-tactile")
TIMEOUT = 300.0
PAGE = 4096
#: Room for config.json, config.toml and .lock (one page each) and the directory.
SMALL_FILES = 4 * PAGE


def _pages(n_bytes: int) -> int:
    """Bytes a file of ``n_bytes`` takes on tmpfs (whole pages)."""
    return -(-n_bytes // PAGE) * PAGE


@pytest.fixture
def tmpfs(tmp_path):
    """``mount(size) -> directory`` of a fresh tmpfs of ``size`` bytes; ``resize(dir, size)``."""
    mounted = []

    def mount(size: int) -> Path:
        directory = tmp_path / f"tmpfs{len(mounted)}"
        directory.mkdir()
        done = subprocess.run(
            ["mount", "-t", "tmpfs", "-o", f"size={size // 1024}k", "tmpfs", str(directory)],
            capture_output=True,
            text=True,
        )
        if done.returncode:
            pytest.skip(f"mounting a tmpfs is not permitted here: {done.stderr.strip()}")
        mounted.append(directory)
        return directory

    def resize(directory: Path, size: int) -> None:
        subprocess.run(["mount", "-o", f"remount,size={size // 1024}k", str(directory)], check=True)

    mount.resize = resize
    yield mount
    for directory in mounted:
        subprocess.run(["umount", str(directory)], check=True)


def _cli(run_file: Path, directory: Path, *extra: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [str(SCRIPT), "run", str(run_file), "--out", str(directory), "--no-progress", *extra],
        capture_output=True,
        text=True,
        timeout=TIMEOUT,
    )


def _reference(run_file: Path, out: Path) -> dict:
    """The uninterrupted run on an ordinary disk, and the sizes of its files."""
    first = run(run_file, out=out / "first", stop_after_chunks=1)
    outcome = run(run_file, out=out / "full")
    return {
        "chain": read_chain(outcome.directory / "chain.h5"),
        "summary": outcome.summary,
        "first_checkpoint": (first.directory / "chain.h5").stat().st_size,
        "checkpoint": (outcome.directory / "chain.h5").stat().st_size,
        "posterior": (outcome.directory / "posterior.nc").stat().st_size,
    }


@pytest.fixture(scope="module")
def default_run(tmp_path_factory):
    """The fault tests' run file and its uninterrupted reference."""
    run_file = write_fault_run(tmp_path_factory.mktemp("config"))
    return run_file, _reference(run_file, tmp_path_factory.mktemp("reference"))


def _leftovers(directory: Path) -> list[str]:
    return sorted(p.name for p in directory.iterdir() if ".tmp" in p.name)


def test_full_disk_at_a_later_checkpoint_keeps_the_first_and_the_resume_is_uninterrupted(
    default_run, tmpfs
):
    run_file, ref = default_run
    first = ref["first_checkpoint"]
    # The first checkpoint (step 50) fits; the second needs the first and its
    # replacement on disk at once (about twice as much), which does not.
    fs = tmpfs(_pages(first) + SMALL_FILES + 12 * PAGE)
    directory = fs / "run"
    done = _cli(run_file, directory, "--quiet")
    assert done.returncode == 2, done.stderr
    assert one_line(done.stderr) == (
        f"bayes-tactile run: error: {directory / 'chain.h5'}: cannot write (No space left on "
        "device); the last complete checkpoint (step 50 of each ensemble) is intact; free "
        "space or make the directory writable and run again to resume"
    )
    assert _leftovers(directory) == []
    assert_same_chain(directory / "chain.h5", ref["chain"], steps=50)
    # Space freed: the resume ends with the uninterrupted chain and summary.
    tmpfs.resize(fs, 4 * _pages(ref["checkpoint"]) + 2 * _pages(ref["posterior"]) + SMALL_FILES)
    done = _cli(run_file, directory)
    assert done.returncode == 0, done.stderr
    assert "resumed from the checkpoint at step 50 of each ensemble" in done.stderr
    assert_same_chain(directory / "chain.h5", ref["chain"])
    assert_same_summary(directory, ref["summary"])
    assert _leftovers(directory) == []


def test_full_disk_at_the_first_checkpoint_leaves_nothing_and_the_rerun_is_uninterrupted(
    default_run, tmpfs
):
    run_file, ref = default_run
    fs = tmpfs(_pages(ref["first_checkpoint"]) // 2)
    directory = fs / "run"
    done = _cli(run_file, directory, "--quiet")
    assert done.returncode == 2, done.stderr
    assert one_line(done.stderr) == (
        f"bayes-tactile run: error: {directory / 'chain.h5'}: cannot write (No space left on "
        "device); no checkpoint was written"
    )
    # A run that fails before its first checkpoint puts the directory back: none.
    assert not directory.exists()
    tmpfs.resize(fs, 4 * _pages(ref["checkpoint"]) + 2 * _pages(ref["posterior"]) + SMALL_FILES)
    done = _cli(run_file, directory)
    assert done.returncode == 0, done.stderr
    assert_same_chain(directory / "chain.h5", ref["chain"])
    assert_same_summary(directory, ref["summary"])


def test_full_disk_at_the_posterior_keeps_the_chain_and_the_rerun_writes_the_results(
    tmp_path, tmpfs
):
    # Many prior draws make posterior.nc (about 2.3 MB) far larger than chain.h5.
    run_file = write_fault_run(tmp_path, prior_draws=20_000)
    ref = _reference(run_file, tmp_path / "reference")
    checkpoint = _pages(ref["checkpoint"])
    assert ref["posterior"] > 2 * checkpoint
    # The last checkpoint is written beside the one before it (both fit); then
    # posterior.nc's temporary beside the complete chain does not.
    fs = tmpfs(2 * checkpoint + SMALL_FILES + 12 * PAGE)
    directory = fs / "run"
    done = _cli(run_file, directory, "--quiet")
    assert done.returncode == 2, done.stderr
    assert one_line(done.stderr) == (
        f"bayes-tactile run: error: {directory / 'posterior.nc'}: cannot write (No space left "
        "on device); chain.h5 holds the complete chain: free space or make the directory "
        "writable and run again to write the results (nothing is sampled again)"
    )
    assert _leftovers(directory) == []
    names = {p.name for p in directory.iterdir()}
    assert "posterior.nc" not in names and "summary.json" not in names
    assert_same_chain(directory / "chain.h5", ref["chain"])
    tmpfs.resize(fs, 2 * checkpoint + 2 * _pages(ref["posterior"]) + SMALL_FILES)
    done = _cli(run_file, directory)
    assert done.returncode == 0, done.stderr
    assert "resumed from the checkpoint at step 200 of each ensemble" in done.stderr
    assert_same_chain(directory / "chain.h5", ref["chain"])
    assert_same_summary(directory, ref["summary"])
    assert _leftovers(directory) == []


@pytest.mark.parametrize("kib", [8, 24, 48])
def test_a_plan_into_a_full_disk_leaves_no_partial_folder(kib, tmpfs, tmp_path, capsys):
    # Too small at the marker (8 KiB), at a table (24 KiB), at the figure (48 KiB) of a
    # plan needing about 400 KiB: one line naming the file, and the plan folder is gone
    # (its outputs were staged, the folder was new); with room the same plan succeeds.
    from bayes_tactile.cli.app import main

    from .test_failed_runs import _plan_file

    disk = tmpfs(kib * 1024)
    plan_file = _plan_file(tmp_path, "depths = [30, 60]")
    out = disk / "plan"
    assert main(["plan", str(plan_file), "--out", str(out)]) == 2
    line = one_line(capsys.readouterr().err)
    assert line.startswith(f"bayes-tactile plan: error: {out}/"), line
    assert "cannot write (No space left on device)" in line and ".staging" not in line
    assert list(disk.iterdir()) == []
    tmpfs.resize(disk, 4 * 1024 * 1024)
    assert main(["plan", str(plan_file), "--out", str(out)]) == 0
    assert (out / "plan.json").is_file() and (out / "figures" / "eig_depth.png").is_file()
