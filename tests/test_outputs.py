"""Where results go: the one atomic writer, file modes, and folders that are not ours.

``bayes_tactile.io.files.atomic_path`` is the only atomic writer; everything the
package writes (run files, the report page, its CSV tables and figures) is created
with the user's umask; a folder that holds files and carries no marker of ours is
refused by ``run --out`` and ``report --out`` before anything is written, with or
without ``--force``, a run directory whose marker is gone included.
"""

from __future__ import annotations

import json
import os
import shutil
import stat

import h5py
import pytest
from matplotlib.figure import Figure

from bayes_tactile.cli.app import main
from bayes_tactile.io.files import (
    MARKER,
    atomic_path,
    atomic_write_json,
    marker_kind,
    remove_stale_temporaries,
    temporary_name,
    write_marker,
)
from bayes_tactile.reporting import report
from bayes_tactile.reporting.html import Report, write_table_csv
from bayes_tactile.reporting.plots import save_figure
from bayes_tactile.workflows.run import RUN_FILES, run

from .fault_helpers import one_line, tree, write_fault_run

#: A umask that is neither the common 022 nor mkstemp's 077: files 0640, folders 0750.
UMASK = 0o027


@pytest.fixture(scope="module")
def run_file(tmp_path_factory):
    return write_fault_run(tmp_path_factory.mktemp("config"))


@pytest.fixture
def umask():
    old = os.umask(UMASK)
    try:
        yield UMASK
    finally:
        os.umask(old)


def _modes(root):
    """``{relative path: permission bits}`` of everything under ``root``."""
    return {
        str(p.relative_to(root)): stat.S_IMODE(p.lstat().st_mode) for p in sorted(root.rglob("*"))
    }


def _user_folder(path):
    """A folder of the user's: the names our runs write, a temporary of ours, notes."""
    path.mkdir(parents=True)
    files = {
        "config.json": '{"mine": true}\n',
        "config.toml": "mine = true\n",
        "chain.h5.tmp": "my scratch file\n",
        ".config.json.tmp-42": "my editor's backup\n",
        "index.html": "<p>my page</p>\n",
        "notes.txt": "mine\n",
    }
    for name, text in files.items():
        (path / name).write_text(text)
    (path / "figures").mkdir()
    (path / "figures" / "plot.png").write_bytes(b"my figure")
    return path


# --------------------------------------------------------------------------------------
# The atomic writer
# --------------------------------------------------------------------------------------


def test_atomic_path_yields_the_one_temporary_name_and_renames_it(tmp_path):
    target = tmp_path / "posterior.nc"
    with atomic_path(target) as tmp:
        assert tmp == tmp_path / f".posterior.nc.tmp-{os.getpid()}" == temporary_name(target)
        assert not tmp.exists()  # the writer creates it (h5py "w", netCDF, savefig)
        tmp.write_bytes(b"new")
    assert target.read_bytes() == b"new"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["posterior.nc"]


@pytest.mark.parametrize("error", [RuntimeError, KeyboardInterrupt])
def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path, error):
    target = tmp_path / "summary.json"
    target.write_text("old\n")
    with pytest.raises(error):
        with atomic_path(target) as tmp:
            tmp.write_text("half")
            raise error("the writer failed")
    assert target.read_text() == "old\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["summary.json"]


def test_a_missing_folder_is_named_and_nothing_is_created(tmp_path):
    with pytest.raises(FileNotFoundError, match="folder does not exist"):
        with atomic_path(tmp_path / "nowhere" / "x.json"):
            pass
    assert list(tmp_path.iterdir()) == []


def test_the_checkpoint_writer_can_use_the_path_context_manager(tmp_path, umask):
    """The call the checkpoint writer makes: copy the old file, extend it with h5py."""
    target = tmp_path / "chain.h5"
    for step in range(2):
        with atomic_path(target) as tmp:
            if target.exists():
                shutil.copyfile(target, tmp)
            with h5py.File(tmp, "a") as f:
                f.attrs["steps"] = step + 1
    with h5py.File(target, "r") as f:
        assert f.attrs["steps"] == 2
    assert _modes(tmp_path) == {"chain.h5": 0o640}


def test_report_files_and_figures_get_the_umask_not_0600(tmp_path, umask):
    fig = Figure()
    fig.subplots().plot([0, 1], [0, 1])
    save_figure(fig, tmp_path / "line", dpi=30)
    write_table_csv([[1.0, "a"]], ["x", "y"], tmp_path / "t.csv")
    Report("title").write(tmp_path / "index.html")
    atomic_write_json(tmp_path / "s.json", {"a": 1})
    assert set(_modes(tmp_path).values()) == {0o640}
    assert sorted(_modes(tmp_path)) == ["index.html", "line.pdf", "line.png", "s.json", "t.csv"]


def test_every_file_of_a_run_and_its_report_gets_the_umask(run_file, tmp_path, umask):
    directory = tmp_path / "runs" / "run"
    run(run_file, out=directory)
    out = tmp_path / "report"
    report.build_report(directory, out, max_draws=100)
    modes = _modes(tmp_path)
    assert {"runs/run/chain.h5", "runs/run/posterior.nc", f"runs/run/{MARKER}"} <= set(modes)
    assert {"report/index.html", "report/figures", "report/tables/data.csv"} <= set(modes)
    folders = {k for k in modes if (tmp_path / k).is_dir()}
    assert {k: modes[k] for k in folders} == {k: 0o750 for k in folders}
    files = set(modes) - folders
    assert {k: modes[k] for k in files} == {k: 0o640 for k in files}
    # Built again into its own folder: it is ours (marked), so it is written again.
    before = (out / "index.html").stat().st_mtime_ns
    report.build_report(directory, out, max_draws=100)
    assert (out / "index.html").stat().st_mtime_ns >= before
    assert marker_kind(out) == "report"


# --------------------------------------------------------------------------------------
# run --out and report --out at a folder that is not ours
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("extra", [[], ["--force"]])
def test_run_refuses_a_folder_of_the_users_and_touches_nothing(run_file, tmp_path, capsys, extra):
    folder = _user_folder(tmp_path / "mine")
    before = tree(tmp_path)
    code = main(["run", str(run_file), "--out", str(folder), "--no-progress", *extra])
    assert code == 2
    err = one_line(capsys.readouterr().err)
    assert err == (
        f"bayes-tactile run: error: {folder}: not empty and not a run directory of "
        f"bayes_tactile (it has no {MARKER}); give a new or empty folder, so that no file of "
        "yours is overwritten (nothing was written)"
    )
    assert tree(tmp_path) == before


def test_run_refuses_the_root_folder(run_file, capsys):
    before = sorted(os.listdir("/"))
    assert main(["run", str(run_file), "--out", "/", "--no-progress"]) == 2
    assert "/: the root folder, never a run directory" in one_line(capsys.readouterr().err)
    assert sorted(os.listdir("/")) == before


def test_a_folder_that_only_looks_like_a_run_directory_is_refused(run_file, tmp_path, capsys):
    """config.json with the run writer's keys, but whose config_hash is not its own."""
    folder = tmp_path / "mine"
    folder.mkdir()
    keys = ("name", "dataset", "design", "prior", "likelihood", "sampler", "config_hash")
    config = {key: {} for key in keys} | {"config_hash": "0" * 64}
    (folder / "config.json").write_text(json.dumps(config))
    before = tree(tmp_path)
    assert main(["run", str(run_file), "--out", str(folder), "--no-progress"]) == 2
    assert "not empty and not a run directory" in one_line(capsys.readouterr().err)
    assert tree(tmp_path) == before


def test_run_accepts_an_empty_folder_and_marks_it(run_file, tmp_path):
    folder = tmp_path / "empty"
    folder.mkdir()
    outcome = run(run_file, out=folder, stop_after_chunks=1)
    assert outcome.status == "interrupted"
    assert marker_kind(folder) == "run"
    assert json.loads((folder / MARKER).read_text())["kind"] == "run"


def test_force_moves_only_what_the_run_wrote(run_file, tmp_path, capsys):
    directory = tmp_path / "run"
    run(run_file, out=directory)
    (directory / "notes.txt").write_text("mine\n")
    (directory / ".notes.txt.tmp-5").write_text("my editor's\n")
    assert main(["run", str(run_file), "--out", str(directory), "--no-progress", "--force"]) == 0
    (moved,) = directory.glob("replaced-*")
    assert sorted(p.name for p in moved.iterdir()) == sorted(
        n for n in RUN_FILES if n != "chain.h5.prev"
    )
    assert (directory / "notes.txt").read_text() == "mine\n"
    assert (directory / ".notes.txt.tmp-5").read_text() == "my editor's\n"


def test_report_refuses_a_folder_of_the_users_and_a_run_directory(run_file, tmp_path, capsys):
    directory = tmp_path / "run"
    run(run_file, out=directory)
    folder = _user_folder(tmp_path / "mine")
    before = tree(tmp_path)
    assert main(["report", str(directory), "--out", str(folder)]) == 2
    assert one_line(capsys.readouterr().err) == (
        f"bayes-tactile report: error: {folder}: not empty and not a report folder of "
        f"bayes_tactile (it has no {MARKER}); give a new or empty folder, so that no file of "
        "yours is overwritten (nothing was written)"
    )
    assert main(["report", str(directory), "--out", str(directory)]) == 2
    assert one_line(capsys.readouterr().err) == (
        f"bayes-tactile report: error: {directory}: a run folder of bayes_tactile, not a report "
        "folder; give a new or empty folder (nothing was written)"
    )
    assert tree(tmp_path) == before


# --------------------------------------------------------------------------------------
# Leftovers are cleared only inside a folder of ours
# --------------------------------------------------------------------------------------


def test_stale_temporaries_are_cleared_only_in_a_marked_folder(tmp_path):
    stale = [".summary.json.tmp-12", "chain.h5.tmp", ".posterior.nc.ab_c12de.tmp"]
    kept = [".summary.json.tmp-draft", "notes.txt", ".notes.txt.tmp-5", "other.h5.tmp"]
    for name in stale + kept:
        (tmp_path / name).write_text("x")
    assert remove_stale_temporaries(tmp_path, RUN_FILES) == []
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(stale + kept)
    write_marker(tmp_path, "run")
    assert remove_stale_temporaries(tmp_path, RUN_FILES) == sorted(stale)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([*kept, MARKER])


def test_a_run_directory_without_its_marker_is_refused_and_kept(run_file, tmp_path, capsys):
    """As 0.2.0 wrote them (no marker): refused like any folder of files, with --force too."""
    directory = tmp_path / "run"
    run(run_file, out=directory, stop_after_chunks=2)
    (directory / MARKER).unlink()
    before = tree(tmp_path)
    for extra in ([], ["--force"]):
        assert main(["run", str(run_file), "--out", str(directory), "--no-progress", *extra]) == 2
        assert "not empty and not a run directory" in one_line(capsys.readouterr().err)
        assert tree(tmp_path) == before


def test_every_file_of_a_run_names_the_version_that_wrote_it(run_file, tmp_path):
    from bayes_tactile import __version__

    directory = tmp_path / "run"
    run(run_file, out=directory)
    written_by = f"bayes_tactile {__version__}"
    assert json.loads((directory / "config.json").read_text())["written_by"] == written_by
    summary = json.loads((directory / "summary.json").read_text())
    assert summary["versions"]["bayes_tactile"] == __version__
    assert json.loads((directory / MARKER).read_text())["written_by"] == written_by
    with h5py.File(directory / "chain.h5") as chain:
        assert chain.attrs["written_by"] == written_by
    with h5py.File(directory / "posterior.nc") as nc:
        for group in ("posterior", "sample_stats", "observed_data"):
            assert nc[group].attrs["inference_library"] == "bayes_tactile"
            assert nc[group].attrs["inference_library_version"] == __version__
