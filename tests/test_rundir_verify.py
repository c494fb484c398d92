"""A finished run directory is verified on load: schema of every file, and the hashes
that tie summary.json, posterior.nc and config.json together.

Every damage is applied to a sealed run (summary.json carries ``integrity``) and read
through ``load_run`` and the three commands that load a finished run: ``predict``,
``report`` and ``run --if-finished skip``. Each is refused with one line that names the
damaged file; nothing is written. A run directory of an older layout (0.2, 0.3, 0.6)
is refused with its version and what to do.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest

from bayes_tactile.cli.app import main
from bayes_tactile.rundir.read import (
    RunDirectoryError,
    load_run,
    resolved_config_hash,
    seal_summary,
)
from bayes_tactile.workflows.run import run

from .fault_helpers import one_line, tree, write_fault_run

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def run_file(tmp_path_factory):
    return write_fault_run(tmp_path_factory.mktemp("config"))


@pytest.fixture(scope="module")
def sealed(run_file, tmp_path_factory):
    return run(run_file, out=tmp_path_factory.mktemp("sealed") / "run").directory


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


#: damage -> (file, how, message)
DAMAGE = {
    "summary.json as a JSON list": (
        "summary.json",
        lambda p: p.write_text("[1, 2]\n"),
        "summary.json: holds a JSON list; the run writes a JSON object",
    ),
    "summary.json without parameters": (
        "summary.json",
        lambda p: _edit_json(p, _without("parameters")),
        "summary.json: parameters = '<missing>'; the run writes an object",
    ),
    "summary.json truncated": (
        "summary.json",
        _truncate,
        "summary.json: not valid JSON, truncated or damaged",
    ),
    "a summary median edited": (
        "summary.json",
        lambda p: _edit_json(p, _scale_median),
        "summary.json: edited since the run wrote it",
    ),
    "config.json with a wrong type": (
        "config.json",
        lambda p: _edit_json(p, _set_design("H", "1 mm")),
        "config.json: changed since the run wrote it",
    ),
    "the design edited": (
        "config.json",
        lambda p: _edit_json(p, _set_design("H", 1.1e-3)),
        "config.json: changed since the run wrote it",
    ),
    "a posterior variable deleted": (
        "posterior.nc",
        _delete_variable,
        "posterior.nc: changed since the run wrote it",
    ),
    "posterior draws edited": (
        "posterior.nc",
        _edit_posterior,
        "posterior.nc: changed since the run wrote it",
    ),
    "a compressed chunk damaged": (
        "posterior.nc",
        _break_a_compressed_chunk,
        "posterior.nc: changed since the run wrote it",
    ),
    "the run file as given edited": (
        "config.toml",
        lambda p: p.write_text(p.read_text().replace("walkers = 8", "walkers = 80")),
        "config.toml: changed since the run wrote it",
    ),
    "the run file as given a link to a file outside": (
        "config.toml",
        lambda p: _link_outside(p, "root:x:0:0:root:/root:/bin/bash\n"),
        "config.toml: a symbolic link, not the file the run wrote",
    ),
}


def _link_outside(path, text):
    """Replace ``path`` by a symbolic link to a file outside the run holding ``text``."""
    outside = path.parent.parent / f"outside-{path.name}"
    outside.write_text(text)
    path.unlink()
    path.symlink_to(outside)


def _damaged(case, sealed, tmp_path):
    name, damage, message = DAMAGE[case]
    directory = tmp_path / "run"
    shutil.copytree(sealed, directory)
    damage(directory / name)
    return directory, name, message


def test_an_intact_run_loads_without_a_message(sealed):
    assert load_run(sealed).messages == ()


@pytest.mark.parametrize("case", list(DAMAGE))
def test_load_run_refuses_each_damage_naming_the_file(case, sealed, tmp_path):
    directory, name, message = _damaged(case, sealed, tmp_path)
    with pytest.raises(RunDirectoryError) as raised:
        load_run(directory)
    text = str(raised.value)
    assert "\n" not in text
    assert message in text
    assert name in text and str(directory) in text


@pytest.mark.parametrize("command", ["predict", "report", "run --if-finished skip"])
@pytest.mark.parametrize("case", list(DAMAGE))
def test_the_commands_refuse_each_damage_in_one_line(
    case, command, sealed, run_file, tmp_path, capsys
):
    directory, name, message = _damaged(case, sealed, tmp_path)
    argv = _argv(command, directory, run_file, tmp_path)
    before = tree(directory)
    assert main(argv) == 2
    err = one_line(capsys.readouterr().err)
    assert err.startswith(f"bayes-tactile {argv[0]}: error: {directory}")
    assert message in err and name in err
    assert not (tmp_path / "report").exists()
    if command != "run --if-finished skip":
        assert tree(directory) == before


def _argv(command, directory, run_file, tmp_path):
    return {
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


def _of_0_2(directory):
    """summary.json without file hashes, as bayes_tactile 0.2 wrote it."""
    _edit_json(directory / "summary.json", _without("integrity"))


def _of_0_6(directory):
    """config.json without a stop rule (0.6 and earlier: theirs was tau-stable)."""
    config = json.loads((directory / "config.json").read_text())
    config["sampler"].pop("stop")
    config["config_hash"] = resolved_config_hash(config)
    (directory / "config.json").write_text(json.dumps(config, indent=2) + "\n")
    _edit_json(directory / "summary.json", lambda s: {**s, "config_hash": config["config_hash"]})
    _reseal(directory)


def _of_0_3(directory):
    """posterior.nc without the run's relative_ess (0.3 and earlier)."""
    with h5py.File(directory / "posterior.nc", "a") as f:
        del f["posterior"].attrs["relative_ess"]
    _reseal(directory)


def _reseal(directory):
    summary = json.loads((directory / "summary.json").read_text())
    (directory / "summary.json").write_text(json.dumps(seal_summary(summary, directory)))


OLD_LAYOUTS = {
    "0.2": (_of_0_2, "summary.json: no file hashes: a run directory of bayes_tactile 0.2,"),
    "0.3 or earlier": (
        _of_0_3,
        "posterior.nc: the posterior has no relative_ess: a run directory of bayes_tactile "
        "0.3 or earlier,",
    ),
    "0.6 or earlier": (
        _of_0_6,
        "config.json: [sampler] records no stop rule: a run directory of bayes_tactile 0.6 "
        "or earlier,",
    ),
}


@pytest.mark.parametrize("command", ["load_run", "predict", "report"])
@pytest.mark.parametrize("version", list(OLD_LAYOUTS))
def test_a_run_directory_of_an_older_layout_is_refused_naming_its_version(
    version, command, sealed, run_file, tmp_path, capsys
):
    make_old, message = OLD_LAYOUTS[version]
    directory = tmp_path / "run"
    shutil.copytree(sealed, directory)
    make_old(directory)
    advice = "run it again with this version (bayes-tactile run RUN_FILE --force)"
    if command == "load_run":
        with pytest.raises(RunDirectoryError) as raised:
            load_run(directory)
        text = str(raised.value)
    else:
        assert main(_argv(command, directory, run_file, tmp_path)) == 2
        text = one_line(capsys.readouterr().err)
    assert message in text and advice in text and str(directory) in text


def test_a_finished_run_of_the_tau_stable_rule_still_loads(sealed, tmp_path, capsys):
    """A run file refuses the retired stop = "tau-stable" and its keys; a finished run of
    0.7 that records them still loads, and the commands use it."""
    directory = tmp_path / "run"
    shutil.copytree(sealed, directory)
    config = json.loads((directory / "config.json").read_text())
    sampler = config["sampler"]
    sampler.pop("ess_target")
    sampler.update(stop="tau-stable", tau_rtol=0.05, tau_stability="pooled")
    config["config_hash"] = resolved_config_hash(config)
    (directory / "config.json").write_text(json.dumps(config, indent=2) + "\n")
    _edit_json(directory / "summary.json", lambda s: {**s, "config_hash": config["config_hash"]})
    _reseal(directory)
    loaded = load_run(directory)
    assert loaded.messages == ()
    assert loaded.config["sampler"]["stop"] == "tau-stable"
    assert loaded.config["sampler"]["tau_rtol"] == 0.05
    assert main(["predict", str(directory), "--dC", "3"]) == 0


def test_a_check_with_a_walker_that_never_moved_is_recorded_without_a_tau(tmp_path):
    """emcee's tau estimator is NaN when one walker's parameter is constant over the
    window (each walker's autocorrelation is normalised by its variance); such a check
    is not converged, and summary.json (strict JSON) records its tau_max as null.
    Seed 5018 of the paper run (one of benchmarks/ess_spread.py's seeds) has a
    walker that never moves between the end of the adaptive moves' first phase and
    its first check; every entry is checked against the chain."""
    from bayes_tactile.workflows.config import load_run_config

    cfg = load_run_config(ROOT / "runs" / "paper-table1.toml", {"seed": 5018, "progress": False})
    outcome = run(cfg, out=tmp_path / "run", progress=False, command=[])
    result = outcome.sampling
    chains = np.stack([c.chain for c in result.chains])
    history = outcome.summary["tau_history"]
    assert [h["steps"] for h in history] == [n for n, _ in result.tau_history]
    for entry in history:
        window = chains[:, result.origin : entry["steps"]]
        stuck = bool(np.any(np.ptp(window, axis=1) == 0))
        assert (entry["tau_max"] is None) == stuck, entry
    assert any(h["tau_max"] is None for h in history)
    assert json.loads((tmp_path / "run" / "summary.json").read_text())["tau_history"] == history
    assert load_run(tmp_path / "run").messages == ()


def _edit_chain(path):
    with h5py.File(path, "a") as f:
        f["ensemble_0/chain"][5, 0, 0] += 1.0


@pytest.mark.parametrize(
    "damage, message",
    [
        (_edit_chain, "chain.h5: changed since the run wrote it"),
        (lambda p: _link_outside(p, "not a chain"), "chain.h5: a symbolic link"),
    ],
    ids=["edited", "a link"],
)
def test_a_chain_not_the_sealed_one_is_refused_by_the_report_and_its_reader(
    damage, message, sealed, tmp_path, capsys
):
    # chain.h5 is sealed with the run (summary.json integrity): the report's traces and
    # autocorrelation times come from it, so an edited one is refused, not drawn.
    assert "chain.h5" in json.loads((sealed / "summary.json").read_text())["integrity"]
    directory = tmp_path / "run"
    shutil.copytree(sealed, directory)
    damage(directory / "chain.h5")
    with pytest.raises(RunDirectoryError, match=message):
        load_run(directory).chains()
    assert main(["report", str(directory), "--out", str(tmp_path / "report")]) == 2
    assert message in one_line(capsys.readouterr().err)
    assert not (tmp_path / "report").exists()


def test_files_a_seal_does_not_cover_are_not_read_or_shown(sealed, tmp_path):
    # A run sealed before chain.h5 and config.toml were: neither is used (no traces,
    # no "run file as given"), and nothing of a file outside reaches the page.
    directory = tmp_path / "run"
    shutil.copytree(sealed, directory)
    summary = json.loads((directory / "summary.json").read_text())
    for name in ("chain.h5", "config.toml"):
        summary["integrity"].pop(name)
    summary.pop("integrity")
    sealed_again = seal_summary(summary, directory)
    for name in ("chain.h5", "config.toml"):
        sealed_again["integrity"].pop(name)
    from bayes_tactile.rundir.read import _content_sha256

    sealed_again["integrity"]["summary.json"] = _content_sha256(sealed_again)
    (directory / "summary.json").write_text(json.dumps(sealed_again))
    (directory / "config.toml").write_text('name = "secret-line"\n')
    loaded = load_run(directory)
    with pytest.raises(RunDirectoryError, match="not covered by this run's seal"):
        loaded.chains()
    # The report's sections that read them: provenance shows no run file, diagnostics
    # no traces (the whole page is rendered by test_report.py).
    from bayes_tactile.reporting.sections.common import make_context
    from bayes_tactile.reporting.sections.diagnostics import diagnostics
    from bayes_tactile.reporting.sections.provenance import reproducibility

    ctx = make_context(loaded, tmp_path / "report", max_draws=200)
    page = reproducibility(ctx)._render(None) + diagnostics(ctx)._render(None)
    assert "secret-line" not in page and "Run file as given" not in page
    assert "NO TRACES" in page and "not covered by this run" in page
    intact = reproducibility(make_context(load_run(sealed), tmp_path / "r2", 200))._render(None)
    assert "Run file as given (config.toml)" in intact
