"""Tests of ``bayes-tactile fit``, the deterministic baseline on the command line."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from bayes_tactile.cli.app import main
from bayes_tactile.physics import model
from bayes_tactile.physics.design import PAPER

from .fault_helpers import one_line

REQUIRED_KEYS = {"mu0_Pa", "q_eps_r", "gamma", "mu0_Pa_se", "q_eps_r_se", "gamma_se"}
TABLE1_U = np.array([30.0, 60.0, 90.0, 120.0, 150.0]) * 1e-6
TABLE1_F = np.array([0.9021, 1.7351, 1.5792, 3.4213, 4.2637])
TABLE1_DC = -np.array([1.3710, 2.5004, 3.0618, 3.8438, 4.6920]) * 1e-15  # C - C0


def _fit_json(capsys, *extra: str) -> dict:
    assert main(["fit", "--json", *extra]) == 0
    out = capsys.readouterr().out
    return json.loads(out)


def _reference(design=PAPER):
    """mu0 and its standard error in closed form, from eq. 10 evaluated here."""
    K = model.contact_force(TABLE1_U, 1.0, design)
    mu0 = float(K @ TABLE1_F / (K @ K))
    r = TABLE1_F - mu0 * K
    mu0_se = float(np.sqrt(r @ r / (TABLE1_U.size - 1) / (K @ K)))
    return mu0, mu0_se, K


def _capacitance_se(p, gamma, design=PAPER):
    def residual(theta):
        dC = model.capacitance_change(TABLE1_U, theta[0] / design.eps_r, theta[1], design)
        return dC - TABLE1_DC

    theta = np.array([p, gamma])
    J = np.column_stack(
        [
            (residual(theta + dt) - residual(theta - dt)) / (2 * dt.sum())
            for dt in (np.array([1e-6 * abs(p), 0.0]), np.array([0.0, 1e-6]))
        ]
    )
    r0 = residual(theta)
    cov = float(r0 @ r0) / (TABLE1_U.size - 2) * np.linalg.inv(J.T @ J)
    return np.sqrt(np.diag(cov))


def _check_values(result: dict, design=PAPER) -> None:
    assert REQUIRED_KEYS <= set(result)
    assert all(isinstance(result[k], float) for k in REQUIRED_KEYS)
    mu0, mu0_se, _ = _reference(design)
    # Same closed form, evaluated independently: rounding of 5-term sums, 1e-12.
    assert result["mu0_Pa"] == pytest.approx(mu0, rel=1e-12)
    assert result["mu0_Pa_se"] == pytest.approx(mu0_se, rel=1e-12)
    se = _capacitance_se(result["q_eps_r"], result["gamma"], design)
    # MINPACK forward-difference Jacobian (~1e-8) against central differences (~2e-10).
    assert result["q_eps_r_se"] == pytest.approx(se[0], rel=1e-6)
    assert result["gamma_se"] == pytest.approx(se[1], rel=1e-6)
    # The paper's q = 0.2469 (eps_r = 2.48), gamma = -0.2720, to 2% (see test_baseline).
    assert result["q_eps_r"] / 2.48 == pytest.approx(0.2469, rel=0.02)
    assert result["gamma"] == pytest.approx(-0.2720, rel=0.02)


def test_fit_json_in_process(capsys):
    result = _fit_json(capsys)
    _check_values(result)
    # The stated mu0 = 224.02 kPa, to 0.5% (see test_baseline).
    assert result["mu0_Pa"] == pytest.approx(224.02e3, rel=0.005)
    assert capsys.readouterr().err == ""


def test_fit_json_explicit_data_and_design(capsys, tmp_path):
    design_file = tmp_path / "sensor.toml"
    design_file.write_text('[design]\nunits = "um"\nD_e = 20\n', encoding="utf-8")
    result = _fit_json(capsys, "--data", "paper-table1", "--design", str(design_file))
    _check_values(result)


def test_fit_json_design_changes_the_answer(capsys, tmp_path):
    design_file = tmp_path / "sensor.toml"
    design_file.write_text("[design]\neps_r = 2.8\n", encoding="utf-8")
    result = _fit_json(capsys, "--design", str(design_file))
    # q eps_r is what the data determine (docs/paper.md §5): unchanged to the optimiser's
    # conditioning (1e-8); q alone moves as 1/eps_r.
    baseline = _fit_json(capsys)
    assert result["q_eps_r"] == pytest.approx(baseline["q_eps_r"], rel=1e-8)
    assert result["q"] == pytest.approx(baseline["q_eps_r"] / 2.8, rel=1e-8)
    assert result["eps_r"] == 2.8


def test_fit_table_output(capsys):
    assert main(["fit"]) == 0
    out = capsys.readouterr().out
    assert "paper-table1 (5 points, all used)" in out
    for label in ("mu0 = C1 - C2", "q * eps_r", "gamma", "219.56 (eq. 18)", "-0.2720"):
        assert label in out
    # Table 1's 90 um force lies below its 60 um force (docs/paper.md §8): named, once.
    notes = [line for line in out.splitlines() if line.startswith("note:")]
    assert notes == [
        "note: the 90 um force (1.5792 N) lies below the 60 um force (1.7351 N), although "
        "force grows with depth (eq. 10); the fit uses it as measured; see the data file's note"
    ]
    assert "WARNING" not in out


def _write(path: Path, header: str, rows: list[str], *, name: str, source: str = "") -> str:
    lines = [f"# name: {name}", "# dC_convention: C0 - C"]
    lines += [f"# source: {source}"] if source else []
    path.write_text("\n".join([*lines, header, *rows]) + "\n", encoding="utf-8")
    return str(path)


#: Table 1 with its 90 um force on the trend (2.5792 N): forces increase with depth.
MONOTONE_ROWS = [
    "30,0.9021,1.3710",
    "60,1.7351,2.5004",
    "90,2.5792,3.0618",
    "120,3.4213,3.8438",
    "150,4.2637,4.6920",
]


def _table_header(out: str) -> list[str]:
    return next(line for line in out.splitlines() if line.startswith("parameter")).split()


def test_fit_names_every_force_that_does_not_grow_in_the_files_units(capsys, tmp_path):
    rows = ["0.03,900,1.3710", "0.06,1700,2.5004", "0.09,1600,3.0618", "0.12,3400,3.8438"]
    rows.append("0.15,3400,4.6920")
    data = _write(tmp_path / "mm.csv", "U [mm],F [mN],dC [fF]", rows, name="in-mm")
    assert main(["fit", "--data", data]) == 0
    out = capsys.readouterr().out
    notes = [line for line in out.splitlines() if line.startswith("note:")]
    assert notes == [
        "note: the 0.09 mm force (1600 mN) lies below the 0.06 mm force (1700 mN), although "
        "force grows with depth (eq. 10); the fit uses it as measured",
        "note: the 0.15 mm force (3400 mN) equals the 0.12 mm force (3400 mN), although "
        "force grows with depth (eq. 10); the fit uses it as measured",
    ]


def test_fit_says_nothing_about_forces_that_grow(capsys, tmp_path):
    data = _write(tmp_path / "ok.csv", "U [um],F [N],dC [fF]", MONOTONE_ROWS, name="on-trend")
    assert main(["fit", "--data", data]) == 0
    out = capsys.readouterr().out
    assert "note:" not in out and "WARNING" not in out
    assert "on-trend (5 points, all used)" in out


def test_the_paper_column_only_for_the_papers_table1(capsys, tmp_path):
    paper_columns = ["parameter", "estimate", "std.", "error", "unit", "paper"]
    assert main(["fit"]) == 0
    assert _table_header(capsys.readouterr().out) == paper_columns
    # Someone else's data: no column of the paper's numbers to mistake for a check.
    data = _write(tmp_path / "ok.csv", "U [um],F [N],dC [fF]", MONOTONE_ROWS, name="on-trend")
    assert main(["fit", "--data", data]) == 0
    out = capsys.readouterr().out
    assert _table_header(out) == paper_columns[:-1]
    assert "(eq. 18)" not in out
    # A file of another name that declares the paper's Table 1 as its source.
    copy = _write(
        tmp_path / "copy.csv",
        "U [um],F [N],dC [fF]",
        MONOTONE_ROWS,
        name="my-copy",
        source="Kalayeh & Charalambides, Sensors 2018, 18, 1430; Table 1",
    )
    assert main(["fit", "--data", copy]) == 0
    out = capsys.readouterr().out
    assert _table_header(out) == paper_columns
    assert "219.56 (eq. 18)" in out


def test_a_non_positive_q_is_said_loudly(capsys, tmp_path):
    # Three tiny decreases and two large increases of the capacitance (the majority of
    # the right sign): the least-squares q * eps_r comes out negative, about -0.007.
    rows = ["30,0.9021,0.001", "60,1.7351,0.001", "90,2.5792,0.001"]
    rows += ["120,3.4213,-3.8438", "150,4.2637,-4.6920"]
    data = _write(tmp_path / "mixed.csv", "U [um],F [N],dC [fF]", rows, name="mixed")
    assert main(["fit", "--data", data]) == 0
    out = capsys.readouterr().out
    warning = [line for line in out.splitlines() if line.startswith("WARNING")]
    assert len(warning) == 1
    assert "q * eps_r = -0.00" in warning[0] and "is not positive" in warning[0]
    assert data in warning[0]
    # With --json the warning goes to stderr, the JSON stays one object on stdout.
    assert main(["fit", "--json", "--quiet", "--data", data]) == 0
    captured = capsys.readouterr()
    assert json.loads(captured.out)["q_eps_r"] < 0
    assert one_line(captured.err) == warning[0]


@pytest.mark.parametrize(
    ("args", "fragment"),
    [
        (["--data", "{tmp}/absent.csv"], "{tmp}/absent.csv: data file not found"),
        (
            ["--design", "{tmp}/bad.toml"],
            "{tmp}/bad.toml [design]: unknown design key(s) ['D_gap']",
        ),
        (["--data", "{tmp}/force.csv"], "the baseline needs both F and dC"),
    ],
)
def test_fit_errors_one_line_exit_2(capsys, tmp_path, args, fragment):
    (tmp_path / "bad.toml").write_text("[design]\nD_gap = 1\n", encoding="utf-8")
    (tmp_path / "force.csv").write_text("U [um],F [N]\n30,0.9\n60,1.7\n", encoding="utf-8")
    argv = ["fit", "--json", *(a.format(tmp=tmp_path) for a in args)]
    assert main(argv) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    lines = captured.err.splitlines()
    assert len(lines) == 1
    assert lines[0].startswith("bayes-tactile fit: error: ")
    assert fragment.format(tmp=tmp_path) in lines[0]


def test_fit_json_console_script(tmp_path):
    script = Path(sys.executable).with_name("bayes-tactile")
    assert script.exists(), f"console script not installed beside {sys.executable}"
    env = {**os.environ, "PYTHONDONTWRITEBYTECODE": "1"}
    proc = subprocess.run(
        [str(script), "fit", "--json"],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    _check_values(json.loads(proc.stdout))
    assert list(tmp_path.iterdir()) == []  # wrote nothing
