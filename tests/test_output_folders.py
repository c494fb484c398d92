"""Every command that writes judges its output folder alike, and no lock follows a link.

``plan``, ``compare``, ``campaign`` and ``sbc`` use the policy of ``run`` and
``report`` (``bayes_tactile.io.files.output_directory``): a folder that holds files
and carries no marker of the command's kind, a symbolic link to such a folder, a path
that is a file, the root folder and the home folder are refused before anything is
written (exit 2, one line naming the folder and what to give instead), and the
user's files are byte for byte the same afterwards (``tree`` hashes every file and
folder). The lock file ``.lock`` is opened without following a symbolic link and is
not truncated: a link, or a file that does not hold a process id, is refused and its
target or content stays as it was. ``report`` holds the lock of its folder, so a
second report into it is refused while the first writes.

The commands' inputs are the smallest of their own tests; every refusal here comes
before any sampling, so only ``report``, ``compare`` and the plan written twice need
the one short run of this module.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from bayes_tactile.cli.app import main
from bayes_tactile.io.files import (
    MARKER,
    ForeignDirectoryError,
    LockedError,
    check_output_directory,
    directory_lock,
    marker_kind,
    write_marker,
)
from bayes_tactile.workflows.run import run

from .fault_helpers import one_line, tree, write_fault_run
from .test_campaign import _campaign_file, _prior
from .test_sbc import _write_problem

#: What each command calls its output folder in its messages, and the marker kind of it.
WHAT = {
    "run": ("run directory", "run"),
    "report": ("report folder", "report"),
    "plan": ("plan folder", "plan"),
    "compare": ("comparison folder", "comparison"),
    "campaign": ("campaign folder", "campaign"),
    "sbc": ("simulation-based calibration folder", "sbc"),
    "sbc-results": ("simulation-based calibration results folder", "sbc-results"),
}
#: Commands that resolve their output folder (so their messages name the real path).
RESOLVED = {"campaign", "sbc"}
#: A file outside every output folder that a planted ``.lock`` link points to.
PRECIOUS = "precious.txt"


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    """The input file of every command, and one finished run for report and compare."""
    folder = tmp_path_factory.mktemp("inputs")
    run_file = write_fault_run(folder)
    finished = run(run_file, out=folder / "finished").directory
    (folder / "s.toml").write_text('[design]\nbase = "paper"\n')
    plan_file = folder / "p.toml"
    plan_file.write_text(
        'name = "p"\n[belief]\nprior = "weakly-informative"\nsensor = "s.toml"\n'
        '[candidates]\nunits = "um"\ndepths = [30, 60, 90]\n[budget]\nreadings = 2\n'
        "[monte_carlo]\nouter = 200\ninner = 200\n"
    )
    compare_file = folder / "c.toml"
    compare_file.write_text(
        f'name = "c"\nmode = "transfer"\n[calibration]\nrun = {json.dumps(str(finished))}\n'
        '[[designs]]\nlabel = "a"\nunits = "um"\nD_e = 20\n'
    )
    _prior(folder / "narrow.toml", 140.0, 30.0)
    campaign_file = _campaign_file(folder, ["narrow.toml"], likelihoods=("normal",))
    sbc_file = _write_problem(folder, simulate_sigma=None, name="sbc-small")
    return {
        "run": run_file,
        "report": finished,
        "plan": plan_file,
        "compare": compare_file,
        "campaign": campaign_file,
        "sbc": sbc_file,
    }


def _argv(command, inputs, target):
    """The command line of ``command`` writing into ``target``."""
    if command == "sbc-results":
        return ["sbc", str(inputs["sbc"]), "--report", str(target), "--no-progress"]
    argv = [command, str(inputs[command]), "--out", str(target)]
    if command in ("run", "campaign", "sbc"):
        argv.append("--no-progress")
    return argv


def _named(command, path):
    """``path`` as the command's message names it."""
    return os.path.realpath(path) if command in RESOLVED else str(path)


def _user_folder(path):
    """A folder of the user's, holding files named like the outputs of every command."""
    path.mkdir(parents=True)
    for name in ("index.html", "plan.csv", "metrics.csv", "campaign.csv", "sbc.json"):
        (path / name).write_text(f"my {name}\n")
    (path / "report").mkdir()
    (path / "report" / "index.html").write_text("<p>my page</p>\n")
    return path


def _refused(command, inputs, target, root, capsys):
    """Run ``command`` into ``target``: exit 2, nothing under ``root`` or beside the
    inputs changed (no default folder made either); returns the line without its prefix."""
    before, beside = tree(root), tree(inputs["run"].parent)
    assert main(_argv(command, inputs, target)) == 2
    assert tree(root) == before
    assert tree(inputs["run"].parent) == beside
    word = "sbc" if command == "sbc-results" else command
    line = one_line(capsys.readouterr().err)
    prefix = f"bayes-tactile {word}: error: "
    assert line.startswith(prefix), line
    return line.removeprefix(prefix)


def _not_ours(folder, what):
    return (
        f"{folder}: not empty and not a {what} of bayes_tactile (it has no {MARKER}); give a "
        "new or empty folder, so that no file of yours is overwritten (nothing was written)"
    )


COMMANDS = ["plan", "compare", "campaign", "sbc", "sbc-results", "run", "report"]


# --------------------------------------------------------------------------------------
# A folder of the user's, a link to one, a file
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("command", COMMANDS)
def test_a_folder_of_the_users_is_refused_and_kept(command, inputs, tmp_path, capsys):
    folder = _user_folder(tmp_path / "mine")
    what = WHAT[command][0]
    assert _refused(command, inputs, folder, tmp_path, capsys) == _not_ours(
        _named(command, folder), what
    )


@pytest.mark.parametrize("command", COMMANDS)
def test_a_link_to_a_folder_of_the_users_is_refused_and_kept(command, inputs, tmp_path, capsys):
    folder = _user_folder(tmp_path / "mine")
    link = tmp_path / "link"
    link.symlink_to(folder, target_is_directory=True)
    what = WHAT[command][0]
    assert _refused(command, inputs, link, tmp_path, capsys) == _not_ours(
        _named(command, link), what
    )
    assert link.is_symlink()


@pytest.mark.parametrize("command", COMMANDS)
def test_a_path_that_is_a_file_is_refused_and_kept(command, inputs, tmp_path, capsys):
    path = tmp_path / "results"
    path.write_text("my results, not a folder\n")
    what = WHAT[command][0]
    assert _refused(command, inputs, path, tmp_path, capsys) == (
        f"{_named(command, path)}: a file, not a folder; give a new or empty folder as the "
        f"{what} (nothing was written)"
    )


@pytest.mark.parametrize("command", COMMANDS)
def test_the_home_folder_is_refused_even_through_a_link(
    command, inputs, tmp_path, capsys, monkeypatch
):
    """A folder standing for $HOME (set for the test): refused also when empty."""
    home = tmp_path / "home"
    home.mkdir()
    monkeypatch.setenv("HOME", str(home))
    what = WHAT[command][0]
    for target in (home, tmp_path / "to-home"):
        if target != home:
            target.symlink_to(home, target_is_directory=True)
        assert _refused(command, inputs, target, tmp_path, capsys) == (
            f"{_named(command, target)}: your home folder, never a {what}; give a new or "
            "empty folder inside it (nothing was written)"
        )


@pytest.mark.parametrize("command", sorted(WHAT))
def test_the_judge_refuses_the_root_and_home_folders_whatever_they_hold(
    command, tmp_path, monkeypatch
):
    """Judged without writing anything, so ``/`` itself is safe to pass here."""
    what, kind = WHAT[command]
    with pytest.raises(ForeignDirectoryError, match=rf"^/: the root folder, never a {what};"):
        check_output_directory("/", kind, what=what)
    home = tmp_path / "home"
    home.mkdir()
    write_marker(home, kind)  # even marked as ours
    monkeypatch.setenv("HOME", str(home))
    with pytest.raises(ForeignDirectoryError, match="your home folder"):
        check_output_directory(home, kind, what=what)
    (tmp_path / "link").symlink_to(tmp_path / "nowhere")
    with pytest.raises(ForeignDirectoryError, match="a symbolic link to nothing, not a folder"):
        check_output_directory(tmp_path / "link", kind, what=what)
    # A folder inside the home folder is judged as any other.
    assert check_output_directory(home / "new", kind, what=what) == "new"


# --------------------------------------------------------------------------------------
# The lock file: never followed, never truncated unless it is ours
# --------------------------------------------------------------------------------------


def _outside(tmp_path):
    precious = tmp_path / PRECIOUS
    precious.write_text("my precious notes\n")
    return precious


@pytest.mark.parametrize("command", [c for c in COMMANDS if c != "sbc-results"])
def test_a_lock_linked_to_a_file_outside_is_refused_and_not_followed(
    command, inputs, tmp_path, capsys
):
    """In a folder of ours of the command's kind: the lock itself refuses the link.

    (An SBC locks its results folder only to write the results, after its replicates;
    the link is refused then the same way.)
    """
    precious = _outside(tmp_path)
    folder = tmp_path / "out"
    folder.mkdir()
    write_marker(folder, WHAT[command][1])
    (folder / ".lock").symlink_to(precious)
    lock = Path(_named(command, folder)) / ".lock"
    assert _refused(command, inputs, folder, tmp_path, capsys) == (
        f"{lock}: a symbolic link, not a lock file of bayes_tactile; move it away or give "
        "another folder (it was not opened or changed; nothing was written)"
    )
    assert precious.read_text() == "my precious notes\n"


@pytest.mark.parametrize("command", COMMANDS)
def test_a_folder_holding_only_a_linked_lock_is_not_taken_for_ours(
    command, inputs, tmp_path, capsys
):
    precious = _outside(tmp_path)
    folder = tmp_path / "out"
    folder.mkdir()
    (folder / ".lock").symlink_to(precious)
    assert _refused(command, inputs, folder, tmp_path, capsys) == _not_ours(
        _named(command, folder), WHAT[command][0]
    )
    assert precious.read_text() == "my precious notes\n"


def test_a_users_file_named_lock_is_never_truncated(inputs, tmp_path, capsys):
    """Alone in a folder, the folder is not empty; in a folder of ours, the lock refuses it."""
    alone = tmp_path / "alone"
    alone.mkdir()
    (alone / ".lock").write_text("my lock-picking notes\n")
    assert _refused("run", inputs, alone, tmp_path, capsys) == _not_ours(alone, "run directory")
    ours = tmp_path / "ours"
    ours.mkdir()
    write_marker(ours, "run")
    (ours / ".lock").write_text("my lock-picking notes\n")
    assert _refused("run", inputs, ours, tmp_path, capsys) == (
        f"{ours / '.lock'}: a file holding something other than a process id, not a lock "
        "file of bayes_tactile; move it away or give another folder (it was not opened or "
        "changed; nothing was written)"
    )
    # A folder, or a FIFO, in place of the lock: refused too, and a FIFO is not waited on.
    (ours / ".lock").unlink()
    os.mkfifo(ours / ".lock")
    with pytest.raises(ForeignDirectoryError, match="something other than a process id"):
        with directory_lock(ours):
            pass
    (ours / ".lock").unlink()
    (ours / ".lock").mkdir()
    with pytest.raises(ForeignDirectoryError, match=r"\.lock: a folder, not a lock file"):
        with directory_lock(ours):
            pass


def test_a_lock_of_ours_is_reused_and_holds_the_pid(tmp_path):
    folder = tmp_path / "out"
    folder.mkdir()
    (folder / ".lock").write_text("12345")  # left by a process that has ended
    assert check_output_directory(folder, "plan", what="plan folder") == "empty"
    with directory_lock(folder):
        assert (folder / ".lock").read_text() == str(os.getpid())


def test_a_second_report_into_one_folder_is_refused_while_the_first_writes(
    inputs, tmp_path, capsys
):
    folder = tmp_path / "report"
    with directory_lock(folder):  # the first report, holding its folder
        assert main(["report", str(inputs["report"]), "--out", str(folder)]) == 2
        assert one_line(capsys.readouterr().err) == (
            f"bayes-tactile report: error: {folder}: another process (pid {os.getpid()}) is "
            "writing this directory; wait for it to finish"
        )
        assert sorted(p.name for p in folder.iterdir()) == [".lock"]
    with pytest.raises(LockedError):
        with directory_lock(tmp_path / "other"), directory_lock(tmp_path / "other"):
            pass


# --------------------------------------------------------------------------------------
# Folders of ours: reused; --force moves only our files
# --------------------------------------------------------------------------------------


def test_a_plan_folder_of_ours_is_reused_and_force_moves_only_the_plans_files(
    inputs, tmp_path, capsys
):
    folder = tmp_path / "plan"
    argv = _argv("plan", inputs, folder)
    assert main(argv) == 0
    assert marker_kind(folder) == "plan"
    (folder / "notes.txt").write_text("mine\n")
    assert main(argv) == 2  # a finished plan is kept
    assert "pass --force to move it aside" in capsys.readouterr().err
    assert main([*argv, "--force"]) == 0
    (moved,) = folder.glob("replaced-*")
    assert (moved / "plan.json").is_file() and not (moved / "notes.txt").exists()
    assert (folder / "notes.txt").read_text() == "mine\n"
    assert (folder / "plan.json").is_file()


@pytest.mark.parametrize(
    ("command", "files", "ours"),
    [
        ("plan", {"plan.json": "_PLAN"}, True),
        ("plan", {"plan.json": '{"mine": true}'}, False),
        ("compare", {"comparison.json": "_COMPARISON"}, True),
        ("compare", {"comparison.json": "[1, 2]"}, False),
        ("campaign", {"campaign.json": "_CAMPAIGN"}, True),
        ("campaign", {"members/a-1/x": "", "campaign.csv": "member\n"}, False),
        ("sbc", {"report/sbc.json": "_SBC"}, True),
        ("sbc", {"replicates/r/x": ""}, False),
        ("sbc-results", {"sbc.json": "_SBC"}, True),
        ("sbc-results", {"sbc.json": '{"name": "mine"}'}, False),
    ],
)
def test_folders_of_0_7_without_a_marker_are_known_by_their_content(command, files, ours, tmp_path):
    """Written before these folders carried a marker: recognised (and resumed), not refused;
    a folder of the user's holding files of those names is refused."""
    from bayes_tactile.workflows.campaign.runner import _is_campaign_of_0_7
    from bayes_tactile.workflows.compare.core import _is_comparison_of_0_7
    from bayes_tactile.workflows.plan.core import _is_plan_of_0_7
    from bayes_tactile.workflows.sbc.runner import _is_sbc_of_0_7, _is_sbc_results_of_0_7

    documents = {
        "_PLAN": dict.fromkeys(
            ("name", "source", "belief", "design", "version", "targets", "messages")
        ),
        "_COMPARISON": dict.fromkeys(("name", "mode", "messages", "source", "version")),
        "_CAMPAIGN": {"name": "c", "source": "c.toml", "version": "0.7.1", "members": []},
        "_SBC": dict.fromkeys(("name", "source", "replicates", "draws_L", "counts", "uniformity")),
    }
    recognise = {
        "plan": _is_plan_of_0_7,
        "compare": _is_comparison_of_0_7,
        "campaign": _is_campaign_of_0_7,
        "sbc": _is_sbc_of_0_7,
        "sbc-results": _is_sbc_results_of_0_7,
    }[command]
    folder = tmp_path / "out"
    for name, text in files.items():
        path = folder / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(documents[text]) if text in documents else text)
    what, kind = WHAT[command]
    if ours:
        assert check_output_directory(folder, kind, what=what, recognise=recognise) == "unmarked"
    else:
        with pytest.raises(ForeignDirectoryError, match="not empty and not a"):
            check_output_directory(folder, kind, what=what, recognise=recognise)


def test_a_campaign_of_0_7_interrupted_before_its_state_is_known_by_its_members(tmp_path):
    from bayes_tactile.workflows.campaign.runner import _is_campaign_of_0_7

    member = tmp_path / "out" / "members" / "m-0123"
    member.mkdir(parents=True)
    write_marker(member, "run")
    (tmp_path / "out" / "campaign.csv").write_text("member\n")
    assert _is_campaign_of_0_7(tmp_path / "out")
