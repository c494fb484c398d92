"""``bayes-tactile model-check``: eq. 10 against the finite-element reference (fe extra)."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip(
    "skfem", reason="model-check needs the fe extra (pip install 'bayes_tactile[fe]')"
)

from bayes_tactile.cli import app  # noqa: E402
from bayes_tactile.physics import model, paper  # noqa: E402
from bayes_tactile.physics.design import PAPER  # noqa: E402
from bayes_tactile.workflows.model_check import CSV_NAME, HEADER, model_check  # noqa: E402

SENSOR = Path(__file__).resolve().parents[1] / "sensors" / "paper-20um.toml"
C1, C2 = paper.VALUES["C1"], paper.VALUES["C2"]


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path) as stream:
        lines = [line for line in stream if not line.startswith("#")]
    return list(csv.DictReader(lines))


def test_one_depth_table_page_and_no_silent_overwrite(tmp_path):
    out = tmp_path / "check"
    result = model_check(SENSOR, C1=C1, C2=C2, depths_um=[30.0], out=out)
    rows = _rows(out / CSV_NAME)
    assert list(rows[0]) == list(HEADER)
    assert len(rows) == 1
    row = {k: float(v) for k, v in rows[0].items()}
    # eq. 10's column is the package's own model, to the CSV's six digits.
    F10 = float(model.contact_force(30e-6, C1 - C2, PAPER))
    assert row["F eq10 [N]"] == pytest.approx(F10, rel=1e-5)
    for contact in ("bonded", "frictionless"):
        assert row[f"eq10 relative error {contact} [-]"] == pytest.approx(
            F10 / row[f"F FE {contact} [N]"] - 1, rel=1e-4
        )
        assert np.isfinite(row[f"F FE {contact} mesh error [N]"])
    # The bonded punch is the stiffer bound: eq. 10 (whose kinematics have a
    # frictionless top, f'(H) = 0) lies below it; the frictionless punch below that.
    assert row["eq10 relative error bonded [-]"] < 0
    assert row["F FE frictionless [N]"] < row["F FE bonded [N]"]
    # Both bounds come from the three meshes: an extrapolated force, no two-mesh
    # fallback on the page.
    assert np.isfinite(row["F FE frictionless extrapolated [N]"])
    assert "two-mesh estimate" not in (out / "index.html").read_text()
    assert (out / "index.html").is_file() and (out / "figures" / "model_check.png").is_file()
    assert result.summary.startswith("eq. 10 is")
    with pytest.raises(ValueError, match="--force"):
        model_check(SENSOR, C1=C1, C2=C2, depths_um=[30.0], out=out)


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--C1", "140"], "--C1 and --C2"),
        (["--C1", "10", "--C2", "20"], "mu0 = C1 - C2 > 0"),
        (["--C1", "140", "--C2", "-79", "--depths", "950"], "eq. 4's domain"),
    ],
)
def test_bad_options_exit_2_with_one_line(tmp_path, capsys, argv, message):
    code = app.main(["model-check", str(SENSOR), "--out", str(tmp_path / "x"), *argv])
    err = capsys.readouterr().err
    assert code == 2
    assert message in err and len(err.strip().splitlines()) == 1


def test_a_bonded_solve_that_does_not_converge_is_one_line_and_writes_nothing(tmp_path, capsys):
    # C2 = 10 kPa > 0 (C01 < 0): Newton fails on the coarsest mesh on the way to 90 um.
    out = tmp_path / "x"
    argv = ["model-check", str(SENSOR), "--out", str(out), "--C1", "30", "--C2", "10"]
    code = app.main([*argv, "--depths", "30,90"])
    err = capsys.readouterr().err
    assert code == 2, err
    # The echo of the inputs, then the refusal on one line.
    echo, refusal = err.strip().splitlines()
    assert echo.startswith("model-check: sensor paper-20um")
    assert "error: the FE solve of the bonded punch did not converge" in refusal
    assert "C01 = -C2/2 negative" in refusal
    assert not out.exists()
