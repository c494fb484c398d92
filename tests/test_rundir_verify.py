"""A finished run directory is verified on load: schema of every file, and the hashes
that tie summary.json, posterior.nc and config.json together.

Every damage is applied to a sealed run (summary.json carries ``integrity``) and to the
same run made to look like one of 0.2.0 (no marker, no hashes), and read through
``load_run`` and the three commands that load a finished run: ``predict``, ``report``
and ``run --if-finished skip``. Each is refused with one line that names the damaged
file; nothing is written.
"""

from __future__ import annotations

import json
import shutil

import h5py
import pytest

from bayes_tactile.cli.app import main
from bayes_tactile.io.files import MARKER
from bayes_tactile.rundir.read import RunDirectoryError, load_run
from bayes_tactile.workflows.run import run

from .fault_helpers import one_line, tree, write_fault_run


@pytest.fixture(scope="module")
def run_file(tmp_path_factory):
    return write_fault_run(tmp_path_factory.mktemp("config"))


@pytest.fixture(scope="module")
def sealed(run_file, tmp_path_factory):
    return run(run_file, out=tmp_path_factory.mktemp("sealed") / "run").directory


@pytest.fixture(scope="module")
def legacy(sealed, tmp_path_factory):
    """The same run as bayes_tactile 0.2.0 wrote it: no marker, no hashes."""
    directory = tmp_path_factory.mktemp("legacy") / "run"
    shutil.copytree(sealed, directory)
    (directory / MARKER).unlink()
    summary = json.loads((directory / "summary.json").read_text())
    summary.pop("integrity")
    (directory / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return directory


def _edit_json(path, change):
    data = json.loads(path.read_text())
    data = change(data)
    path.write_text(json.dumps(data, indent=2) + "\n")


def _without(key):
    def change(data):
        data.pop(key)
        return data

    return change


def _set_design(key, value):
    def change(data):
        data["design"][key] = value
        return data

    return change


def _scale_median(data):
    data["parameters"]["mu0"]["q50"] *= 1.1
    return data


def _truncate(path):
    text = path.read_bytes()
    path.write_bytes(text[: len(text) // 2])


def _delete_variable(path):
    with h5py.File(path, "a") as f:
        del f["posterior"]["gamma"]


def _edit_posterior(path):
    with h5py.File(path, "a") as f:
        values = f["posterior"]["C1"]
        values[...] = values[...] * 1.01


def _break_a_compressed_chunk(path):
    with h5py.File(path, "r") as f:
        info = f["posterior"]["C1"].id.get_chunk_info(0)
    assert info.size > 64  # gzip-compressed by ArviZ
    with open(path, "r+b") as fh:
        fh.seek(info.byte_offset + info.size // 2)
        fh.write(b"\xff" * 16)


#: damage -> (file, how, message of a sealed run, message of a 0.2.0 run)
DAMAGE = {
    "summary.json as a JSON list": (
        "summary.json",
        lambda p: p.write_text("[1, 2]\n"),
        "summary.json: holds a JSON list; the run writes a JSON object",
        "summary.json: holds a JSON list; the run writes a JSON object",
    ),
    "summary.json without parameters": (
        "summary.json",
        lambda p: _edit_json(p, _without("parameters")),
        "summary.json: parameters = '<missing>'; the run writes an object",
        "summary.json: parameters = '<missing>'; the run writes an object",
    ),
    "summary.json truncated": (
        "summary.json",
        _truncate,
        "summary.json: not valid JSON, truncated or damaged",
        "summary.json: not valid JSON, truncated or damaged",
    ),
    "a summary median edited": (
        "summary.json",
        lambda p: _edit_json(p, _scale_median),
        "summary.json: edited since the run wrote it",
        "parameters.mu0.q50 = ",
    ),
    "config.json with a wrong type": (
        "config.json",
        lambda p: _edit_json(p, _set_design("H", "1 mm")),
        "config.json: changed since the run wrote it",
        "config.json: [design] is not usable (SensorDesign.H = '1 mm': must be a real number",
    ),
    "the design edited": (
        "config.json",
        lambda p: _edit_json(p, _set_design("H", 1.1e-3)),
        "config.json: changed since the run wrote it",
        "config.json: not the configuration of this run",
    ),
    "a posterior variable deleted": (
        "posterior.nc",
        _delete_variable,
        "posterior.nc: changed since the run wrote it",
        "posterior.nc: the sampled parameters ['gamma'] are missing from the posterior group",
    ),
    "posterior draws edited": (
        "posterior.nc",
        _edit_posterior,
        "posterior.nc: changed since the run wrote it",
        "of the draws in posterior.nc (one of the two was edited)",
    ),
    "a compressed chunk damaged": (
        "posterior.nc",
        _break_a_compressed_chunk,
        "posterior.nc: changed since the run wrote it",
        "posterior.nc: cannot read",
    ),
}


@pytest.fixture(params=["sealed", "0.2.0"])
def kind(request):
    return request.param


def _damaged(case, kind, sealed, legacy, tmp_path):
    name, damage, sealed_message, legacy_message = DAMAGE[case]
    directory = tmp_path / "run"
    shutil.copytree(sealed if kind == "sealed" else legacy, directory)
    damage(directory / name)
    return directory, name, sealed_message if kind == "sealed" else legacy_message


def test_an_intact_run_loads_without_a_message(sealed, legacy):
    assert load_run(sealed).messages == ()
    (message,) = load_run(legacy).messages
    assert message.endswith(
        "summary.json has no file hashes (a run of bayes_tactile 0.2.0): the configuration hash "
        "and the posterior quantiles were checked, the bytes of posterior.nc and config.json "
        "could not be; run it again with --force to seal it"
    )


@pytest.mark.parametrize("case", list(DAMAGE))
def test_load_run_refuses_each_damage_naming_the_file(case, kind, sealed, legacy, tmp_path):
    directory, name, message = _damaged(case, kind, sealed, legacy, tmp_path)
    with pytest.raises(RunDirectoryError) as raised:
        load_run(directory)
    text = str(raised.value)
    assert "\n" not in text
    assert message in text
    assert name in text and str(directory) in text


@pytest.mark.parametrize("command", ["predict", "report", "run --if-finished skip"])
@pytest.mark.parametrize("case", list(DAMAGE))
def test_the_commands_refuse_each_damage_in_one_line(
    case, command, kind, sealed, legacy, run_file, tmp_path, capsys
):
    directory, name, message = _damaged(case, kind, sealed, legacy, tmp_path)
    argv = {
        "predict": ["predict", str(directory), "--dC", "3"],
        "report": ["report", str(directory), "--out", str(tmp_path / "report")],
        "run --if-finished skip": [
            "run",
            str(run_file),
            "--out",
            str(directory),
            "--no-progress",
            "--if-finished",
            "skip",
        ],
    }[command]
    if kind == "0.2.0" and command.startswith("run") and name == "config.json":
        # Without a marker, config.json is what shows the folder is a run directory of
        # 0.2.0: an edited one makes it a folder the run does not know, refused as such.
        message = "not empty and not a run directory of bayes_tactile"
    before = tree(directory)
    assert main(argv) == 2
    err = one_line(capsys.readouterr().err)
    assert err.startswith(f"bayes-tactile {argv[0]}: error: {directory}")
    assert message in err and (name in err or "not a run directory" in err)
    assert not (tmp_path / "report").exists()
    if command != "run --if-finished skip":
        assert tree(directory) == before


def test_the_commands_use_a_run_of_0_2_0(legacy, run_file, tmp_path, capsys):
    directory = tmp_path / "run"
    shutil.copytree(legacy, directory)
    assert main(["predict", str(directory), "--dC", "3"]) == 0
    args = ["run", str(run_file), "--out", str(directory), "--no-progress"]
    assert main([*args, "--if-finished", "skip"]) == 0
    assert "keeping it (--if-finished skip)" in capsys.readouterr().out


def test_a_run_of_0_6_with_its_own_tau_rtol_still_loads(legacy, tmp_path):
    """0.6 and earlier wrote no sampler.stop: their one rule read tau_rtol, which 0.7
    refuses beside stop = "ess" (the default) in a run file, not in a finished run."""
    from bayes_tactile.rundir.read import resolved_config_hash

    directory = tmp_path / "run"
    shutil.copytree(legacy, directory)
    config = json.loads((directory / "config.json").read_text())
    sampler = config["sampler"]
    sampler.pop("stop")
    sampler.pop("ess_target")
    sampler.update(tau_rtol=0.05, tau_stability="pooled")
    config["config_hash"] = resolved_config_hash(config)
    (directory / "config.json").write_text(json.dumps(config, indent=2) + "\n")
    _edit_json(directory / "summary.json", lambda s: {**s, "config_hash": config["config_hash"]})
    assert load_run(directory).config["sampler"]["tau_rtol"] == 0.05
