"""The shipped files (priors, sensors, example runs, data) and ``bayes-tactile example``.

That the wheel carries these files and that a pip user's quick start runs from it is
checked by ``scripts/check_wheel.sh`` in ``.ci/run`` (it builds and installs a wheel).
"""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
import pytest

from bayes_tactile.cli.app import main
from bayes_tactile.data.csv_reader import load_dataset
from bayes_tactile.inference.priors.files import PRIORS_DIR
from bayes_tactile.io.errors import UserError
from bayes_tactile.io.shipped import EXAMPLES, copy_example, shipped_dir
from bayes_tactile.workflows.config import load_run_config

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("kind", ["priors", "sensors", "runs", "data"])
def test_the_shipped_folders_are_the_repositorys(kind):
    assert shipped_dir(kind).resolve() == (ROOT / kind).resolve()
    assert PRIORS_DIR.resolve() == (ROOT / "priors").resolve()


def test_package_data_covers_every_shipped_file():
    patterns = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    patterns = patterns["tool"]["setuptools"]["package-data"]["bayes_tactile"]
    shipped = ROOT / "bayes_tactile" / "shipped"
    covered = {p for pattern in patterns for p in ROOT.joinpath("bayes_tactile").glob(pattern)}
    for kind, suffixes in (
        ("priors", {".toml"}),
        ("sensors", {".toml"}),
        ("runs", {".toml"}),
        ("data", {".csv"}),
    ):
        for path in (ROOT / kind).iterdir():
            if path.suffix in suffixes:
                assert shipped / kind / path.name in covered, path


@pytest.mark.parametrize("name", EXAMPLES)
def test_a_copied_example_resolves_its_sensor_data_and_prior(tmp_path, name):
    run_file = copy_example(name, tmp_path / "mine")
    assert run_file == tmp_path / "mine" / "runs" / f"{name}.toml"
    config = load_run_config(run_file)
    original = load_run_config(ROOT / "runs" / f"{name}.toml")
    assert config.design == original.design and config.prior == original.prior
    assert Path(config.sensor.source).parent == tmp_path / "mine" / "sensors"
    if original.dataset == name:  # the embedded data set, named
        assert config.dataset == name
    else:  # a data file beside the run, copied with it
        assert Path(config.dataset).parent == tmp_path / "mine" / "data"
    copied, shipped = load_dataset(config.dataset), load_dataset(original.dataset)
    for column in ("U", "F", "dC"):
        np.testing.assert_array_equal(getattr(copied, column), getattr(shipped, column))


def test_an_example_over_existing_files_is_refused_and_nothing_is_copied(tmp_path):
    run_file = copy_example("example-own-sensor", tmp_path)
    run_file.write_text("# the user's edits\n", encoding="utf-8")
    data = sorted((tmp_path / "data").iterdir())
    for path in data:
        path.unlink()
    with pytest.raises(
        UserError,
        match="already holds .*example-own-sensor.toml, .*example-50um.toml; nothing copied",
    ):
        copy_example("example-own-sensor", tmp_path)
    assert run_file.read_text(encoding="utf-8") == "# the user's edits\n"
    assert not any(path.exists() for path in data)


def test_the_example_command(tmp_path, capsys):
    assert main(["example", "paper-table1", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert f"bayes-tactile run {tmp_path / 'runs' / 'paper-table1.toml'}" in out
    assert main(["example", "no-such-example", str(tmp_path / "other")]) == 2
    assert "invalid choice: 'no-such-example'" in capsys.readouterr().err
    assert not (tmp_path / "other").exists()


def test_the_licence_file_is_the_declared_licence():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]
    assert project["license"] == "BSD-3-Clause" and project["license-files"] == ["LICENSE"]
    text = (ROOT / "LICENSE").read_text(encoding="utf-8")
    assert "Redistribution and use in source and binary forms" in text
    assert "Neither the name of the copyright holder nor the names of its" in text
