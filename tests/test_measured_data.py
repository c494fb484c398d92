"""Data as a lab records them, sensor files, the echo, and the silent mistakes a lab's files made.

Each silent mistake that this part of the package owns
is a test here: repeats refused (now accepted), a ``[design]`` without ``units``
read as metres (now refused), the opposite ``dC_convention`` "converging" (now
refused), ``observables = []`` fitting the prior (now refused, tests/test_likelihood.py),
and messages quoting SI floats with rounding noise (now the value as written).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from bayes_tactile.cli.app import main
from bayes_tactile.data.csv_reader import load_dataset
from bayes_tactile.data.design_checks import check_against_design
from bayes_tactile.data.measurements import DataError
from bayes_tactile.inference.priors.files import load_prior
from bayes_tactile.physics import model
from bayes_tactile.physics.design import PAPER, DesignError, load_sensor
from bayes_tactile.reporting.sections.common import eps_r_statement
from bayes_tactile.workflows.config import load_run_config
from bayes_tactile.workflows.echo import echo_lines, understood

ROOT = Path(__file__).resolve().parents[1]
ULP = np.finfo(float).eps


def _write(tmp_path, text: str, name: str = "data.csv") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


# ---------------------------------------------------------------------------
# Repeats, tests, loading and unloading
# ---------------------------------------------------------------------------


def test_repeated_depths_are_independent_observations(tmp_path):
    # "displacements must be strictly increasing" refused two readings at one depth.
    path = _write(tmp_path, "U [um],F [N]\n30,0.90\n30,0.92\n60,1.70\n60,1.74\n")
    ds = load_dataset(path)
    assert ds.n == 4  # never averaged
    np.testing.assert_array_equal(ds.F, [0.90, 0.92, 1.70, 1.74])
    assert ds.lines == (2, 3, 4, 5)


def test_tests_repeats_and_unloading(tmp_path):
    text = (
        "# dC_convention: C0 - C\n"
        "test,repeat,direction,U [um],F [N],dC [fF]\n"
        "1,1,loading,30,0.9,1.3\n"
        "1,1,loading,60,1.7,2.5\n"
        "1,1,unloading,30,0.8,1.2\n"
        "1,2,loading,30,0.91,1.31\n"
        "1,2,loading,60,1.72,2.49\n"
        "2,1,loading,30,0.88,1.29\n"
    )
    ds = load_dataset(_write(tmp_path, text))
    assert ds.n == 5 and ds.n_tests == 2
    np.testing.assert_array_equal(ds.test, [1, 1, 1, 1, 2])
    np.testing.assert_array_equal(ds.repeat, [1, 1, 2, 2, 1])
    assert ds.lines == (3, 4, 6, 7, 8)
    # The unloading row is kept for the report, not fitted.
    assert ds.unloading is not None and ds.unloading.n == 1
    assert ds.unloading.F[0] == 0.8 and ds.unloading.lines == (5,)
    np.testing.assert_allclose(ds.unloading.dC, [-1.2e-15], rtol=ULP)


def test_absolute_capacitance_subtracts_each_tests_zero_reading(tmp_path):
    text = (
        "test,U [um],C [pF]\n"
        "1,0,1.81000\n"
        "1,30,1.80900\n"
        "2,0,1.79000\n"
        "2,0,1.79002\n"  # two zero readings: their mean is the baseline
        "2,30,1.78895\n"
    )
    ds = load_dataset(_write(tmp_path, text))
    assert ds.capacitance == "C" and ds.n == 2  # zero rows are not fitted
    assert ds.baseline[1] == pytest.approx(1.81e-12, rel=1e-15)
    assert ds.baseline[2] == pytest.approx(1.79001e-12, rel=1e-15)
    # C - C0 in farads: -1 fF and -1.06 fF; the pF -> F products differ from the
    # decimal by an ulp of 1.8e-12, so compare within 1e-27 F.
    np.testing.assert_allclose(ds.dC, [-1.0e-15, -1.06e-15], rtol=0, atol=1e-27)
    assert ds.quote("dC", 1.81e-12) == "1.81 pF"


def test_absolute_capacitance_without_zero_reading_is_refused(tmp_path):
    path = _write(tmp_path, "test,U [um],C [pF]\n1,0,1.81\n1,30,1.809\n2,30,1.789\n")
    with pytest.raises(DataError, match=r"test 2 has no zero-displacement reading"):
        load_dataset(path)
    path = _write(tmp_path, "U [um],C [pF]\n30,1.809\n")
    with pytest.raises(DataError, match=r": the file has no zero-displacement reading"):
        load_dataset(path)
    path = _write(tmp_path, "# dC_convention: C0 - C\nU [um],C [pF]\n0,1.81\n30,1.809\n")
    with pytest.raises(DataError, match=r"line 1: dC_convention is for a dC column"):
        load_dataset(path)


def test_unmarked_unloading_is_refused_with_the_hint(tmp_path):
    path = _write(tmp_path, "U [um],F [N]\n30,0.9\n60,1.7\n30,0.8\n")
    with pytest.raises(DataError) as info:
        load_dataset(path)
    message = str(info.value)
    assert message.startswith(f"{path}: line 4: U = 30 um is below the previous 60 um")
    assert "'direction' column" in message and "'repeat' column" in message


def test_only_unloading_rows_is_refused(tmp_path):
    path = _write(tmp_path, "direction,U [um],F [N]\nunloading,60,1.7\nunloading,30,0.8\n")
    with pytest.raises(DataError, match="no loading rows with U > 0"):
        load_dataset(path)


def test_simulated_data_may_have_negative_forces_and_either_sign(tmp_path):
    text = "# simulated: true\n# dC_convention: C - C0\nU [um],F [N],dC [fF]\n30,-0.2,0.1\n60,0.5,0.2\n"
    ds = load_dataset(_write(tmp_path, text))
    check_against_design(ds, PAPER)  # noise around a small mean: not a sign mistake
    assert ds.F[0] == -0.2
    with pytest.raises(DataError, match="F = -0.2 N; a contact force is not negative"):
        load_dataset(_write(tmp_path, text.replace("# simulated: true\n", "")))


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="needs a FIFO")
def test_devices_and_fifos_are_refused_without_reading(tmp_path):
    # /dev/zero read until MemoryError; a FIFO blocked for ever.
    with pytest.raises(DataError, match=r"^/dev/zero: not a regular file"):
        load_dataset("/dev/zero")
    fifo = tmp_path / "pipe.csv"
    os.mkfifo(fifo)
    with pytest.raises(DataError, match="not a regular file"):
        load_dataset(fifo)


# ---------------------------------------------------------------------------
# Sign of the capacitance change
# ---------------------------------------------------------------------------


def test_wrong_sign_convention_is_refused_naming_the_line(tmp_path):
    # the opposite convention "converged" to q * eps_r = 0.083, exit 0.
    text = (
        "# name: flipped\n# dC_convention: C - C0\nU [um],F [N],dC [fF]\n"
        "30,0.9021,1.3710\n60,1.7351,2.5004\n90,1.5792,3.0618\n"
    )
    ds = load_dataset(_write(tmp_path, text))
    with pytest.raises(DataError) as info:
        check_against_design(ds, PAPER)
    message = str(info.value)
    assert "line 2: '# dC_convention: C - C0' makes C - C0 positive at 3 of 3 points" in message
    assert "write '# dC_convention: C0 - C'" in message


def test_a_rising_absolute_capacitance_is_refused(tmp_path):
    ds = load_dataset(_write(tmp_path, "U [um],C [pF]\n0,1.8100\n30,1.8102\n60,1.8104\n"))
    with pytest.raises(DataError, match=r"C - C0 .* is positive at 2 of 2 points"):
        check_against_design(ds, PAPER)


def test_the_model_sign_is_accepted_and_one_noisy_point_is_not_a_refusal():
    ds = load_dataset("paper-table1")
    check_against_design(ds, PAPER)
    U = np.array([30e-6, 60e-6, 90e-6])
    dC = model.capacitance_change(U, 0.25, -0.27, PAPER)
    dC[0] = -dC[0]  # noise may flip a small reading: the majority decides
    from bayes_tactile.data.measurements import dataset_from_arrays

    check_against_design(dataset_from_arrays(U, dC=dC), PAPER)


def test_domain_message_in_the_files_unit(tmp_path):
    path = _write(tmp_path, "U [mm],F [N]\n0.03,0.9\n2,1.7\n")
    with pytest.raises(DataError) as info:
        check_against_design(load_dataset(path), PAPER)
    message = str(info.value)
    assert message.startswith(f"{path}: line 3: U = 2 mm is outside the model's domain")
    assert "0.8893 H = 0.889324 mm of this sensor" in message


# ---------------------------------------------------------------------------
# Run files and sensor files
# ---------------------------------------------------------------------------


def _run_file(tmp_path, body: str) -> Path:
    return _write(
        tmp_path,
        'name = "mine"\n[data]\ndataset = "paper-table1"\n[prior]\nfile = "weakly-informative"\n'
        + body,
        "run.toml",
    )


def test_inline_design_without_units_is_refused(tmp_path, capsys):
    # a [design] without units read metres: a 1.2 km sensor, "converged", exit 0.
    path = _run_file(tmp_path, "[design]\nH = 1200\nD_e = 50\n")
    assert main(["run", str(path)]) == 2
    err = capsys.readouterr().err
    assert "design.units is missing" in err and err.count("\n") == 1
    assert not (tmp_path / "mine").exists()


def test_inline_design_in_metres_that_means_micrometres_is_refused(tmp_path, capsys):
    path = _run_file(tmp_path, '[design]\nunits = "m"\nH = 1200\nS_b = 700\n')
    assert main(["run", str(path)]) == 2
    assert "H = 1200 m: outside the plausible 1 um to 10 cm" in capsys.readouterr().err


def test_run_file_points_at_a_sensor_file(tmp_path):
    sensor = (ROOT / "sensors" / "example-50um.toml").read_text(encoding="utf-8")
    (tmp_path / "sensors").mkdir()
    _write(tmp_path / "sensors", sensor, "mine.toml")
    cfg = load_run_config(_run_file(tmp_path, '[sensor]\nfile = "sensors/mine.toml"\n'))
    assert cfg.sensor.name == "example-50um" and cfg.design.D_e == 50 / 1e6
    assert cfg.design == load_sensor(ROOT / "sensors" / "example-50um.toml").design
    both = _run_file(tmp_path, '[sensor]\nfile = "sensors/mine.toml"\n[design]\nunits = "um"\n')
    with pytest.raises(DesignError.__mro__[1], match=r"both \[sensor\] and \[design\]"):
        load_run_config(both)
    missing = _run_file(tmp_path, '[sensor]\nfile = "sensors/absent.toml"\n')
    with pytest.raises(DesignError, match="sensor file not found"):
        load_run_config(missing)


def test_paper_run_file_uses_the_shipped_sensor_file_and_keeps_its_hash():
    cfg = load_run_config(ROOT / "runs" / "paper-table1.toml")
    assert cfg.design == PAPER and cfg.sensor.name == "paper-20um"
    # The resolved configuration (what config.json and the fingerprint hold) is that of
    # the run file before it pointed at sensors/paper-20um.toml, with 0.8.0's sampler
    # defaults (stop = "ess", ess_target = 400, stop_early = true, and no tau_rtol /
    # tau_stability, which that rule does not read; 0.7.0, before stop_early:
    # f294cd67..., 0.6.0: 83fbabe9..., before: 65df8d40...).
    assert cfg.config_hash() == "aa6f9709c93329842734084bf2bd6c5eda274adeba3d8dac07e5aeb5ecef1c97"


# ---------------------------------------------------------------------------
# The echo
# ---------------------------------------------------------------------------


def test_echo_of_the_paper_run():
    cfg = load_run_config(ROOT / "runs" / "paper-table1.toml")
    text = "\n".join(echo_lines(understood(cfg, load_dataset(cfg.dataset), load_prior(cfg.prior))))
    assert text.startswith("This is what I understood:")
    for fragment in (
        "H 1000, L_p 1500, w_p 3000, T_e 100, T_p 300, S_b 600, D_e 20, D_p 1000, w_e 1000 um",
        "eps_r        2.48 (not given in the paper",
        "5 loading points in 1 test(s)",
        "U 30 to 150 um",
        "F 0.9021 to 4.2637 N",
        "dC 1.371 to 4.692 fF as written (C0 - C)",
        "F: Student-t (nu = 4), absolute noise, sigma sampled; dC: Gaussian",
        "weakly-informative; sampled: C1, C2, q, gamma, sigma_F, sigma_dC",
    ):
        assert fragment in text, fragment


def test_echo_of_the_example_as_a_dict():
    cfg = load_run_config(ROOT / "runs" / "example-own-sensor.toml")
    info = understood(cfg, load_dataset(cfg.dataset))
    assert info["geometry"].endswith("D_e 50, D_p 1200, w_e 1500 um")
    assert info["points"].startswith("32 loading points in 2 test(s) at 8 depths")
    assert "28 unloading points kept for the report" in info["points"]
    assert info["capacitance"].startswith("C 1.79") and info["capacitance"].count("pF") == 1
    assert "test 1: 1.8123" in info["dC sign"] and "pF" in info["dC sign"]
    assert echo_lines(info)[0] == "This is what I understood:"


def test_a_configuration_without_eps_r_source_says_no_source_stated():
    cfg = load_run_config(ROOT / "runs" / "example-own-sensor.toml")
    resolved = cfg.to_dict()
    del resolved["sensor"]  # a config.json written before the sensor was recorded
    statement = eps_r_statement(resolved, cfg.design.eps_r, paper_data=False)
    assert statement.endswith("(no source stated)")
