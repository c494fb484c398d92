"""Faults in a run directory: damaged checkpoints, a full or read-only disk, leftovers of
killed writers, and files that must load without unpickling anything.

Every run here is the small configuration of ``fault_helpers`` (2 ensembles x 8
walkers x 200 steps, four checkpoints). Its uninterrupted run is the reference: a run
that resumes, falls back or starts clean must end with the same chain, bit for bit,
and the same summary, since the seed fixes every random stream.
"""

from __future__ import annotations

import builtins
import errno
import os
import shutil

import h5py
import numpy as np
import pytest

from bayes_tactile.cli.app import main
from bayes_tactile.inference.sampler import CheckpointError
from bayes_tactile.inference.sampler.checkpoint import verify_checkpoint
from bayes_tactile.io.files import MARKER
from bayes_tactile.workflows.run import mark_run_directory, run

from .fault_helpers import (
    assert_same_chain,
    assert_same_summary,
    one_line,
    read_chain,
    summary,
    tree,
    write_fault_run,
)


@pytest.fixture(scope="module")
def run_file(tmp_path_factory):
    return write_fault_run(tmp_path_factory.mktemp("config"))


@pytest.fixture(scope="module")
def reference(run_file, tmp_path_factory):
    """The uninterrupted run: its chain and summary."""
    outcome = run(run_file, out=tmp_path_factory.mktemp("reference") / "run")
    return {"chain": read_chain(outcome.directory / "chain.h5"), "summary": outcome.summary}


@pytest.fixture(scope="module")
def interrupted(run_file, tmp_path_factory):
    """A run stopped after two of its four checkpoints (100 steps per ensemble)."""
    directory = tmp_path_factory.mktemp("interrupted") / "run"
    outcome = run(run_file, out=directory, stop_after_chunks=2)
    assert outcome.status == "interrupted"
    return directory


@pytest.fixture
def copy_of_interrupted(interrupted, tmp_path):
    directory = tmp_path / "run"
    shutil.copytree(interrupted, directory)
    return directory


def cli_run(run_file, directory, *extra):
    return main(["run", str(run_file), "--out", str(directory), "--no-progress", *extra])


def replaced_dirs(directory):
    return sorted(directory.glob("replaced-*"))


# --------------------------------------------------------------------------------------
# Damaged checkpoints: detected, reported, moved aside, and the run starts clean
# --------------------------------------------------------------------------------------


def _offset_of(path, dataset, index):
    """Byte offset of one element of an uncompressed dataset in the file."""
    with h5py.File(path, "r") as f:
        d = f[dataset]
        assert d.compression is None
        if d.chunks is None:
            start, local, shape = d.id.get_offset(), index, d.shape
        else:
            origin = tuple(i // c * c for i, c in zip(index, d.chunks, strict=True))
            start = d.id.get_chunk_info_by_coord(origin).byte_offset
            local, shape = tuple(i - o for i, o in zip(index, origin, strict=True)), d.chunks
        offset = start + d.dtype.itemsize * int(np.ravel_multi_index(local, shape))
        value = d[index].tobytes()
    assert path.read_bytes()[offset : offset + len(value)] == value
    return offset


def _double_or_halve(path, offset):
    """Flip the lowest exponent bit of the little-endian float64 at ``offset``."""
    raw = bytearray(path.read_bytes())
    raw[offset + 6] ^= 0x10
    path.write_bytes(bytes(raw))


def _edit(path, action):
    with h5py.File(path, "r+") as f:
        action(f)


def _flip_lowest_mantissa_bit(path, offset):
    """Flip the last bit of the little-endian float64 at ``offset`` (a change of 1 ulp)."""
    raw = bytearray(path.read_bytes())
    raw[offset] ^= 0x01
    path.write_bytes(bytes(raw))


def _change_random_state_key(f):
    """Change one byte of one of the 624 MT19937 keys: still a valid state, another stream."""
    keys = np.array(f["ensemble_1"].attrs["random_state_1"])
    keys[100] ^= 0x01
    f["ensemble_1"].attrs["random_state_1"] = keys


DAMAGE = {
    "truncated to half": (
        lambda p: p.write_bytes(p.read_bytes()[: p.stat().st_size // 2]),
        "not a readable HDF5 file",
    ),
    "truncated to nothing": (lambda p: p.write_bytes(b""), "not a readable HDF5 file"),
    "random bytes": (
        lambda p: p.write_bytes(np.random.default_rng(3).bytes(p.stat().st_size)),
        "not a readable HDF5 file",
    ),
    "a text file": (lambda p: p.write_text("chain: lost\n"), "not a readable HDF5 file"),
    "signature overwritten": (
        lambda p: p.write_bytes(b"\0" * 8 + p.read_bytes()[8:]),
        "not a readable HDF5 file",
    ),
    "a chain value overwritten on disk": (
        lambda p: _double_or_halve(p, _offset_of(p, "ensemble_1/chain", (37, 3, 2))),
        "ensemble 1, step 38, walker 3",
    ),
    "a log-probability overwritten on disk": (
        lambda p: _double_or_halve(p, _offset_of(p, "ensemble_0/log_prob", (50, 5))),
        "ensemble 0, step 51, walker 5",
    ),
    "a chain value edited": (
        lambda p: _edit(p, lambda f: f["ensemble_0/chain"].__setitem__((10, 0, 1), 0.5)),
        "ensemble 0, step 11, walker 0",
    ),
    "an acceptance count edited": (
        lambda p: _edit(p, lambda f: f["ensemble_1/accepted"].__setitem__(2, 10**6)),
        "ensemble 1: acceptance counts outside 0..100",
    ),
    "a random state removed": (
        lambda p: _edit(p, lambda f: f["ensemble_0"].attrs.__delitem__("random_state_1")),
        "ensemble 0",
    ),
    "one byte of a random-state key changed": (
        lambda p: _edit(p, _change_random_state_key),
        "ensemble 1: checksum mismatch",
    ),
    "the random-state position edited": (
        lambda p: _edit(p, lambda f: f["ensemble_0"].attrs.__setitem__("random_state_2", 7)),
        "ensemble 0: checksum mismatch",
    ),
    "the last bit of a chain value flipped on disk": (
        lambda p: _flip_lowest_mantissa_bit(p, _offset_of(p, "ensemble_0/chain", (60, 2, 1))),
        "ensemble 0: checksum mismatch",
    ),
    "the checksum removed": (
        lambda p: _edit(p, lambda f: f["ensemble_1"].attrs.__delitem__("bayes_tactile_sha256")),
        "ensemble 1 has no checksum",
    ),
    "an ensemble removed": (
        lambda p: _edit(p, lambda f: f.__delitem__("ensemble_1")),
        "checkpoint is corrupt or truncated",
    ),
    "the step count edited": (
        lambda p: _edit(p, lambda f: f["ensemble_0"].attrs.__setitem__("iteration", 10**6)),
        "ensemble 0",
    ),
}


@pytest.fixture(scope="module")
def verify(run_file):
    """``verify_checkpoint`` with the run's log-posterior, settings and fingerprint."""
    from bayes_tactile.data.csv_reader import load_dataset
    from bayes_tactile.inference.posterior import LogPosterior
    from bayes_tactile.inference.priors.files import load_prior
    from bayes_tactile.workflows.config import load_run_config
    from bayes_tactile.workflows.run import _fingerprint

    cfg = load_run_config(run_file)
    dataset, prior = load_dataset(cfg.dataset), load_prior(cfg.prior)
    log_posterior = LogPosterior(dataset, cfg.design, prior, cfg.likelihood)
    fingerprint = _fingerprint(cfg, dataset, prior)
    return lambda path: verify_checkpoint(path, log_posterior, cfg.sampler, fingerprint)


def test_verify_checkpoint_accepts_what_the_sampler_wrote(interrupted, verify):
    assert verify(interrupted / "chain.h5") == 100
    assert verify(interrupted / "absent.h5") == 0


@pytest.mark.parametrize("case", list(DAMAGE))
def test_every_damage_is_found_with_its_reason(case, copy_of_interrupted, verify):
    damage, reason = DAMAGE[case]
    checkpoint = copy_of_interrupted / "chain.h5"
    damage(checkpoint)
    with pytest.raises(CheckpointError) as err:
        verify(checkpoint)
    assert str(err.value).startswith(f"{checkpoint}: ") and reason in str(err.value)


# Every damage takes the same path from here; one case per kind of check.
@pytest.mark.parametrize(
    "case",
    [
        "truncated to half",
        "a log-probability overwritten on disk",
        "an acceptance count edited",
        "one byte of a random-state key changed",
    ],
)
def test_damaged_checkpoint_is_moved_aside_and_the_run_starts_clean(
    case, run_file, copy_of_interrupted, reference, capsys
):
    damage, reason = DAMAGE[case]
    checkpoint = copy_of_interrupted / "chain.h5"
    damage(checkpoint)
    damaged = checkpoint.read_bytes()

    assert cli_run(run_file, copy_of_interrupted) == 0
    out = capsys.readouterr().err
    notice = next(line for line in out.splitlines() if line.startswith("checkpoint not trusted"))
    assert str(checkpoint) in notice and reason in notice, notice
    assert notice.endswith("no earlier checkpoint: starting clean")
    # Reported in summary.json too, and the damaged file is kept, unchanged.
    assert notice in summary(copy_of_interrupted)["messages"]
    (moved,) = replaced_dirs(copy_of_interrupted)
    assert str(moved) in notice
    assert (moved / "chain.h5").read_bytes() == damaged
    # A clean start with the same seed is the uninterrupted run.
    assert_same_chain(checkpoint, reference["chain"])
    assert_same_summary(copy_of_interrupted, reference["summary"])


def test_a_directory_in_place_of_the_checkpoint_is_moved_aside(
    run_file, copy_of_interrupted, reference, capsys
):
    checkpoint = copy_of_interrupted / "chain.h5"
    checkpoint.unlink()
    checkpoint.mkdir()
    (checkpoint / "notes.txt").write_text("kept\n")
    assert cli_run(run_file, copy_of_interrupted) == 0
    assert "starting clean" in capsys.readouterr().err
    (moved,) = replaced_dirs(copy_of_interrupted)
    assert (moved / "chain.h5" / "notes.txt").read_text() == "kept\n"
    assert_same_chain(checkpoint, reference["chain"])


def test_checkpoint_of_another_configuration_is_moved_aside_with_its_configuration(
    copy_of_interrupted, tmp_path, reference, capsys
):
    other = write_fault_run(tmp_path, seed=7)  # same name and folder layout, another seed
    old_config = (copy_of_interrupted / "config.json").read_bytes()
    assert cli_run(other, copy_of_interrupted) == 0
    out = capsys.readouterr().err
    assert "checkpoint of another configuration" in out
    assert "moved it and its configuration to" in out and out.count("starting clean") == 1
    (moved,) = replaced_dirs(copy_of_interrupted)
    assert sorted(p.name for p in moved.iterdir()) == ["chain.h5", "config.json", "config.toml"]
    assert (moved / "config.json").read_bytes() == old_config
    assert summary(copy_of_interrupted)["seed"] == 7


def _resume_one_chunk(run_file, directory):
    """Resume 100 -> 150 steps: chain.h5.prev keeps the 100-step checkpoint it started from."""
    outcome = run(run_file, out=directory, stop_after_chunks=1)
    assert outcome.status == "interrupted"
    assert read_chain(directory / "chain.h5.prev")["ensemble_0"]["iteration"] == 100
    assert read_chain(directory / "chain.h5")["ensemble_0"]["iteration"] == 150


def test_falls_back_to_the_checkpoint_it_last_resumed_from(
    run_file, copy_of_interrupted, reference, capsys
):
    _resume_one_chunk(run_file, copy_of_interrupted)
    checkpoint = copy_of_interrupted / "chain.h5"
    checkpoint.write_bytes(checkpoint.read_bytes()[:4096])
    assert cli_run(run_file, copy_of_interrupted) == 0
    out = capsys.readouterr().err
    assert "falling back to chain.h5.prev, the checkpoint at step 100 of each ensemble" in out
    assert "resumed from the checkpoint at step 100 of each ensemble" in out
    assert_same_chain(checkpoint, reference["chain"])
    assert_same_summary(copy_of_interrupted, reference["summary"])
    # A finished run needs no fallback.
    assert not (copy_of_interrupted / "chain.h5.prev").exists()


def test_a_missing_checkpoint_is_replaced_by_the_previous_one(
    run_file, copy_of_interrupted, reference, capsys
):
    _resume_one_chunk(run_file, copy_of_interrupted)
    (copy_of_interrupted / "chain.h5").unlink()
    assert cli_run(run_file, copy_of_interrupted) == 0
    out = capsys.readouterr().err
    assert "chain.h5 is missing; using chain.h5.prev" in out
    assert "resumed from the checkpoint at step 100 of each ensemble" in out
    assert_same_chain(copy_of_interrupted / "chain.h5", reference["chain"])


def test_both_checkpoints_damaged_starts_clean(run_file, copy_of_interrupted, reference, capsys):
    _resume_one_chunk(run_file, copy_of_interrupted)
    for name in ("chain.h5", "chain.h5.prev"):
        (copy_of_interrupted / name).write_text("overwritten\n")
    assert cli_run(run_file, copy_of_interrupted) == 0
    out = capsys.readouterr().err
    assert "with chain.h5.prev, not trusted either" in out and out.count("starting clean") == 1
    (moved,) = replaced_dirs(copy_of_interrupted)
    assert sorted(p.name for p in moved.iterdir()) == ["chain.h5", "chain.h5.prev"]
    assert_same_chain(copy_of_interrupted / "chain.h5", reference["chain"])


# --------------------------------------------------------------------------------------
# Leftovers of killed writers
# --------------------------------------------------------------------------------------


def test_temporaries_of_killed_writers_are_removed_and_nothing_else(
    run_file, copy_of_interrupted, reference
):
    leftovers = [
        ".posterior.nc.tmp-4242",
        ".summary.json.tmp-17",
        ".config.json.tmp-9",
        "..bayes_tactile.json.tmp-3",  # the marker's (.NAME.tmp-PID of .bayes_tactile.json)
        "chain.h5.tmp",  # the checkpoint copy of 0.2.0
        ".summary.json.k2x_9q0a.tmp",  # mkstemp of 0.2.0
    ]
    for name in leftovers:
        (copy_of_interrupted / name).write_bytes(b"half a file")
    unrelated = ["notes.txt", ".posterior.nc.tmp-draft", "other.h5.tmp"]
    for name in unrelated:
        (copy_of_interrupted / name).write_text("mine\n")
    assert cli_run(run_file, copy_of_interrupted) == 0
    names = {p.name for p in copy_of_interrupted.iterdir()}
    assert not names & set(leftovers)
    assert set(unrelated) <= names
    assert_same_chain(copy_of_interrupted / "chain.h5", reference["chain"])


# --------------------------------------------------------------------------------------
# Disk full, read-only file system, no permission
# --------------------------------------------------------------------------------------


def _refuse(monkeypatch, function_name, code, when):
    """Make ``os.<function_name>`` raise OSError(code) when ``when(path)`` holds."""
    real = getattr(os, function_name)

    def fake(path, *args, **kwargs):
        target = args[0] if function_name == "replace" else path
        if when(os.fspath(target)):
            raise OSError(code, os.strerror(code), os.fspath(target))
        return real(path, *args, **kwargs)

    monkeypatch.setattr(os, function_name, fake)


def _named(name):
    return lambda path: os.path.basename(path) == name


def test_disk_full_at_a_checkpoint_keeps_the_last_one_and_the_run_resumes(
    run_file, copy_of_interrupted, reference, monkeypatch, capsys
):
    checkpoint = copy_of_interrupted / "chain.h5"
    before = checkpoint.read_bytes()
    with monkeypatch.context() as patch:
        _refuse(patch, "replace", errno.ENOSPC, _named("chain.h5"))
        assert cli_run(run_file, copy_of_interrupted, "--quiet") == 2
    err = one_line(capsys.readouterr().err)
    assert err == (
        f"bayes-tactile run: error: {checkpoint}: cannot write (No space left on device); the last "
        "complete checkpoint (step 100 of each ensemble) is intact; free space or make the "
        "directory writable and run again to resume"
    )
    assert checkpoint.read_bytes() == before
    assert not [p.name for p in copy_of_interrupted.iterdir() if ".tmp" in p.name]
    assert not (copy_of_interrupted / "summary.json").exists()
    # Space again: the run resumes and is the uninterrupted one.
    assert cli_run(run_file, copy_of_interrupted) == 0
    assert "resumed from the checkpoint at step 100" in capsys.readouterr().err
    assert_same_chain(checkpoint, reference["chain"])
    assert_same_summary(copy_of_interrupted, reference["summary"])


def test_disk_full_while_writing_the_checkpoint_removes_the_partial_temporary(
    run_file, copy_of_interrupted, monkeypatch, capsys
):
    # The checkpoint is built in memory and written by one plain write to a temporary
    # beside it; here that write stops after 1000 bytes. (A real full file system:
    # tests/test_full_disk.py.)
    from bayes_tactile.inference.sampler import checkpoint as module

    checkpoint = copy_of_interrupted / "chain.h5"
    before = checkpoint.read_bytes()

    def open_half_then_fail(path, mode="r", *args, **kwargs):
        fh = builtins.open(path, mode, *args, **kwargs)
        if "w" not in mode:
            return fh

        class Half:
            def __enter__(self):
                return self

            def __exit__(self, *exc):
                fh.close()

            def write(self, data):
                fh.write(bytes(data)[:1000])
                fh.flush()
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))

        return Half()

    monkeypatch.setattr(module, "open", open_half_then_fail, raising=False)
    assert cli_run(run_file, copy_of_interrupted, "--quiet") == 2
    err = one_line(capsys.readouterr().err)
    assert "chain.h5: cannot write (No space left on device)" in err
    assert "step 100 of each ensemble) is intact" in err
    assert checkpoint.read_bytes() == before
    assert not [p.name for p in copy_of_interrupted.iterdir() if ".tmp" in p.name]


def test_disk_full_at_the_posterior_keeps_the_chain_and_a_rerun_finishes_without_sampling(
    run_file, copy_of_interrupted, reference, monkeypatch, capsys
):
    with monkeypatch.context() as patch:
        _refuse(patch, "replace", errno.ENOSPC, _named("posterior.nc"))
        assert cli_run(run_file, copy_of_interrupted, "--quiet") == 2
    err = one_line(capsys.readouterr().err)
    target = copy_of_interrupted / "posterior.nc"
    assert err.startswith(
        f"bayes-tactile run: error: {target}: cannot write (No space left on device); "
    )
    assert "chain.h5 holds the complete chain" in err and "nothing is sampled again" in err
    names = {p.name for p in copy_of_interrupted.iterdir()}
    assert "posterior.nc" not in names and "summary.json" not in names
    assert not [n for n in names if ".tmp" in n]
    assert_same_chain(copy_of_interrupted / "chain.h5", reference["chain"])
    assert cli_run(run_file, copy_of_interrupted) == 0
    assert "resumed from the checkpoint at step 200" in capsys.readouterr().err
    assert_same_summary(copy_of_interrupted, reference["summary"])


def test_disk_full_on_a_forced_rerun_keeps_the_previous_result(
    run_file, tmp_path, monkeypatch, capsys
):
    directory = tmp_path / "run"
    run(run_file, out=directory)
    finished = tree(directory)
    with monkeypatch.context() as patch:
        # The atomic write of summary.json, not the move of the old one aside.
        _refuse(patch, "replace", errno.ENOSPC, lambda p: p == str(directory / "summary.json"))
        assert cli_run(run_file, directory, "--force") == 2
    captured = capsys.readouterr()
    assert "summary.json: cannot write (No space left on device)" in captured.err.splitlines()[-1]
    (moved,) = replaced_dirs(directory)
    assert f"moved the previous result to {moved}" in captured.err
    kept = {
        k.removeprefix(moved.name + "/"): v
        for k, v in tree(directory).items()
        if k.startswith(moved.name + "/")
    }
    # The lock and the marker are the directory's, not the result's: they stay.
    assert kept == {k: v for k, v in finished.items() if k not in (".lock", MARKER)}


def test_read_only_directory_refuses_and_changes_nothing(run_file, tmp_path, monkeypatch, capsys):
    directory = tmp_path / "run"
    run(run_file, out=directory)
    before = tree(tmp_path)
    # As root chmod does not stop writes; a read-only file system refuses to open the
    # lock file for writing and to create the replaced-<time>/ folder.
    _refuse(monkeypatch, "open", errno.EROFS, lambda p: p.endswith(".lock"))
    _refuse(monkeypatch, "mkdir", errno.EROFS, lambda p: True)
    assert cli_run(run_file, directory, "--force") == 2
    err = one_line(capsys.readouterr().err)
    assert err == (
        f"bayes-tactile run: error: {directory}: cannot write (Read-only file system); cannot "
        "create or lock this directory; nothing was written"
    )
    assert tree(tmp_path) == before


def test_read_only_parent_creates_nothing(run_file, tmp_path, monkeypatch, capsys):
    _refuse(monkeypatch, "mkdir", errno.EROFS, lambda p: True)
    assert cli_run(run_file, tmp_path / "new" / "run") == 2
    assert "cannot write (Read-only file system)" in one_line(capsys.readouterr().err)
    assert list(tmp_path.iterdir()) == []


def test_disk_full_at_the_first_file_leaves_no_directory(run_file, tmp_path, monkeypatch, capsys):
    _refuse(monkeypatch, "replace", errno.ENOSPC, _named("config.json"))
    assert cli_run(run_file, tmp_path / "run") == 2
    err = one_line(capsys.readouterr().err)
    assert err == (
        f"bayes-tactile run: error: {tmp_path / 'run' / 'config.json'}: cannot write "
        "(No space left on device); nothing was written"
    )
    assert list(tmp_path.iterdir()) == []


def test_permission_denied_is_one_line_and_leaves_the_directory_as_it_was(
    run_file, tmp_path, monkeypatch, capsys
):
    directory = tmp_path / "run"
    directory.mkdir()
    mark_run_directory(directory)  # a run directory of ours, with a file of the user's
    (directory / "notes.txt").write_text("mine\n")
    before = tree(tmp_path)
    real_open = builtins.open

    def fake_open(file, *args, **kwargs):
        if os.path.basename(os.fspath(file)).startswith(".config.json.tmp-"):
            raise PermissionError(errno.EACCES, os.strerror(errno.EACCES), os.fspath(file))
        return real_open(file, *args, **kwargs)

    monkeypatch.setattr(builtins, "open", fake_open)
    assert cli_run(run_file, directory) == 2
    err = one_line(capsys.readouterr().err)
    assert err.endswith("config.json: cannot write (Permission denied); nothing was written")
    assert tree(tmp_path) == before


def test_a_run_that_fails_before_its_first_checkpoint_puts_a_forced_result_back(
    run_file, tmp_path, monkeypatch, capsys
):
    from bayes_tactile.workflows import run as runner

    directory = tmp_path / "run"
    run(run_file, out=directory)
    before = tree(tmp_path)

    from bayes_tactile.io.errors import UserError

    class StartError(UserError, RuntimeError):
        pass

    def fail(*args, **kwargs):
        raise StartError("the MAP search found no finite start")

    monkeypatch.setattr(runner, "run_ensembles", fail)
    assert cli_run(run_file, directory, "--force", "--quiet") == 2
    assert one_line(capsys.readouterr().err).endswith("the MAP search found no finite start")
    assert tree(tmp_path) == before

    # A bug (any other exception) is exit 1 with its traceback, and the result is back too.
    def bug(*args, **kwargs):
        raise RuntimeError("an internal error")

    monkeypatch.setattr(runner, "run_ensembles", bug)
    assert cli_run(run_file, directory, "--force") == 1
    assert "Traceback" in capsys.readouterr().err
    assert tree(tmp_path) == before


# --------------------------------------------------------------------------------------
# Loading results never unpickles
# --------------------------------------------------------------------------------------


def _forbid_unpickling(monkeypatch):
    import _pickle
    import pickle

    def refuse(*args, **kwargs):
        raise AssertionError("something tried to unpickle")

    for module in (pickle, _pickle):
        for name in ("load", "loads", "Unpickler"):
            monkeypatch.setattr(module, name, refuse)
    monkeypatch.setattr(np, "load", refuse)


def test_results_load_and_resume_without_unpickling(
    run_file, copy_of_interrupted, reference, monkeypatch
):
    import arviz as az
    import emcee
    import xarray as xr

    from bayes_tactile.workflows.run import load_finished

    _forbid_unpickling(monkeypatch)
    outcome = run(run_file, out=copy_of_interrupted)  # reads chain.h5 and resumes
    assert outcome.sampling.resumed_from == 100
    idata = az.from_netcdf(copy_of_interrupted / "posterior.nc")
    assert idata.posterior["mu0"].shape[0] == 2
    with xr.open_dataset(
        copy_of_interrupted / "posterior.nc", group="posterior", engine="h5netcdf"
    ) as ds:
        assert "C1" in ds
    backend = emcee.backends.HDFBackend(
        str(copy_of_interrupted / "chain.h5"), name="ensemble_0", read_only=True
    )
    assert backend.get_chain().shape == (200, 8, 4)
    assert backend.random_state[0] == "MT19937"
    assert load_finished(run_file, out=copy_of_interrupted).summary["steps"] == 200
    assert_same_chain(copy_of_interrupted / "chain.h5", reference["chain"])


def test_run_files_hold_no_serialised_objects(run_file, tmp_path):
    """No object, opaque or pickled-bytes dtype anywhere in chain.h5 or posterior.nc."""
    directory = run(run_file, out=tmp_path / "run").directory
    kinds = set()

    def plain(dtype, name):
        # Numbers, booleans, strings, object references and variable-length or compound
        # types of these (netCDF's dimension scales); never opaque bytes or Python objects.
        kinds.add(dtype.kind)
        if dtype.kind == "O":
            if (
                h5py.check_string_dtype(dtype) is not None
                or h5py.check_ref_dtype(dtype) is not None
            ):
                return
            base = h5py.check_vlen_dtype(dtype)
            assert base is not None, (name, dtype)
            plain(base, name)
        elif dtype.kind == "V":
            assert dtype.names is not None, (name, dtype)
            for field in dtype.names:
                plain(dtype[field], name)
        else:
            assert dtype.kind in "fiubS", (name, dtype)

    def visit(name, obj):
        if isinstance(obj, h5py.Dataset):
            plain(obj.dtype, name)
        for key in obj.attrs:
            plain(obj.attrs.get_id(key).dtype, f"{name}@{key}")
            value = np.asarray(obj.attrs[key])
            if value.dtype.kind in "SO":
                for item in value.ravel():
                    raw = item if isinstance(item, bytes) else str(item).encode()
                    assert not raw.startswith(b"\x80"), (name, raw[:8])  # a pickle's first byte

    for name in ("chain.h5", "posterior.nc"):
        with h5py.File(directory / name, "r") as f:
            f.visititems(visit)
    assert "f" in kinds


def test_the_sampler_itself_refuses_a_checkpoint_whose_random_state_changed(copy_of_interrupted):
    """``read_checkpoint`` (the sampler's own resume) checks the checksum by default."""
    from bayes_tactile.inference.sampler import ensemble_checksum, read_checkpoint

    checkpoint = copy_of_interrupted / "chain.h5"
    with h5py.File(checkpoint, "r") as f:
        fingerprint = f.attrs["fingerprint"]
        walkers, ndim = f["ensemble_0/chain"].shape[1:]
    shape = dict(ensembles=2, walkers=walkers, ndim=ndim, fingerprint=fingerprint)
    intact = read_checkpoint(checkpoint, **shape)
    for c in intact:
        assert c.checksum == ensemble_checksum(
            c.steps, c.chain, c.log_prob, c.accepted, c.random_state
        )
    _edit(checkpoint, _change_random_state_key)
    with pytest.raises(CheckpointError, match="ensemble 1: checksum mismatch"):
        read_checkpoint(checkpoint, **shape)
    # Read without the check, the altered state is a valid MT19937 state: only the
    # checksum tells it apart.
    altered = read_checkpoint(checkpoint, **shape, verify_checksum=False)
    state = np.random.RandomState()
    state.set_state(tuple(altered[1].random_state))
    assert altered[1].random_state[1][100] != intact[1].random_state[1][100]
