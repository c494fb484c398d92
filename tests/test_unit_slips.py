"""Unit slips and too little data caught before sampling.

Each slip of the issue is made here by rescaling one column of the shipped example
(data/example-own-sensor.csv, generated for sensors/example-50um.toml with q = 0.3,
gamma = -0.15, mu0 = 210 kPa) and writing it to a temporary file: fF values under
'C [pF]', pF values under 'C [fF]', depths in mm under 'U [um]'. Before this
change each of them was fitted without a word (q = 450.8, q = 0.00045,
mu0 = 1,856 kPa and q = 236, all "converged"); a 2-point file sampled for 12
minutes to NOT CONVERGED; a tared load cell's negative force at U = 0 refused the
whole file.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from bayes_tactile.cli.app import main
from bayes_tactile.data.csv_reader import load_dataset
from bayes_tactile.data.design_checks import check_against_design, fitted_warnings, scale_warnings
from bayes_tactile.data.measurements import DataError
from bayes_tactile.physics.design import load_sensor

from .fault_helpers import FAULT_SAMPLER

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "data" / "example-own-sensor.csv"
SENSOR = ROOT / "sensors" / "example-50um.toml"


def _rescaled(tmp_path: Path, column: str, factor: float, name: str = "data.csv") -> Path:
    """The example's data with every value of ``column`` times ``factor``, header unchanged."""
    lines = EXAMPLE.read_text(encoding="utf-8").splitlines()
    header = next(i for i, line in enumerate(lines) if not line.startswith("#"))
    j = lines[header].split(",").index(column)
    out = lines[: header + 1]
    for line in lines[header + 1 :]:
        cells = line.split(",")
        cells[j] = f"{float(cells[j]) * factor:.10g}"
        out.append(",".join(cells))
    path = tmp_path / name
    path.write_text("\n".join(out) + "\n", encoding="utf-8")
    return path


def _warnings(path: Path) -> list[str]:
    design = load_sensor(SENSOR).design
    dataset = load_dataset(path)
    check_against_design(dataset, design)  # none of the slips is refused outright
    return scale_warnings(dataset, design)


def _run_file(tmp_path: Path, data: Path, likelihood: str = "", sampler: dict | None = None):
    settings = {**FAULT_SAMPLER, **(sampler or {})}
    text = (
        'name = "slip"\n'
        f'[data]\ndataset = "{data.name}"\n'
        f'[sensor]\nfile = "{SENSOR}"\n'
        '[prior]\nfile = "weakly-informative"\n'
        + (likelihood or '[likelihood.F]\nfamily = "normal"\n[likelihood.dC]\nfamily = "normal"\n')
        + "[sampler]\n"
        + "".join(
            f"{k} = {json.dumps(v) if isinstance(v, str) else str(v).lower()}\n"
            for k, v in settings.items()
        )
    )
    path = tmp_path / "run.toml"
    path.write_text(text, encoding="utf-8")
    return path


def test_the_shipped_data_raise_no_scale_warning():
    assert _warnings(EXAMPLE) == []
    from bayes_tactile.physics.design import PAPER

    assert scale_warnings(load_dataset("paper-table1"), PAPER) == []


def test_femtofarads_under_a_picofarad_header_are_warned_about(tmp_path):
    path = _rescaled(tmp_path, "C [pF]", 1000.0)
    (line,) = _warnings(path)
    assert line.startswith(f"{path}: the capacitance changes in the 'C [pF]' column imply q = 300 ")
    assert "above the plausible 100 for this sensor's eq. 12 (q from 0.01 to 100)" in line
    # The value as written, and what eq. 12 gives there for a plausible q.
    assert "at line 32, U = 200 um, C - C0 = -5.460185 pF" in line
    assert "where eq. 12 gives -0.000181798 pF to -1.81798 pF" in line
    assert "fF under 'C [pF]'" in line
    assert line.endswith("check the units in the C and U columns' headers")


def test_picofarads_under_a_femtofarad_header_are_warned_about(tmp_path):
    path = _rescaled(tmp_path, "C [pF]", 1.0)
    text = path.read_text(encoding="utf-8").replace("C [pF]", "C [fF]")
    path.write_text(text, encoding="utf-8")
    (line,) = _warnings(path)
    assert line.startswith(
        f"{path}: the capacitance changes in the 'C [fF]' column imply q = 0.0003 "
    )
    assert "below the plausible 0.01 for this sensor's eq. 12" in line
    assert "C - C0 = -0.005460185 fF" in line
    assert "pF under 'C [fF]'" in line
    assert line.endswith("check the unit in the C column's header")


def test_millimetres_under_a_micrometre_header_are_warned_about(tmp_path):
    path = _rescaled(tmp_path, "U [um]", 1e-3)
    depth, capacitance = _warnings(path)
    assert depth == (
        f"{path}: line 15: the deepest displacement in the 'U [um]' column is U = 0.2 um, "
        "below 0.001 H = 1.2 um of this sensor (H = 1200 um); depths in mm under a 'U [um]' "
        "header read 1000 times too shallow, below 0.0008893 H for any depth the model "
        "covers: check the unit in the U column's header"
    )
    # The capacitance the model gives at such shallow depths is far smaller still.
    assert "imply q = 107 " in capacitance and "depths in mm under 'U [um]'" in capacitance


def test_micrometres_under_a_millimetre_header_are_refused(tmp_path):
    path = _rescaled(tmp_path, "U [um]", 1.0)
    path.write_text(path.read_text(encoding="utf-8").replace("U [um]", "U [mm]"))
    with pytest.raises(
        DataError,
        match=r"line 8: U = 25 mm is outside the model.s domain 0 < U < 0.8893 H = 1.06719 mm",
    ):
        check_against_design(load_dataset(path), load_sensor(SENSOR).design)


def test_a_run_prints_and_keeps_the_warning_before_sampling(tmp_path, capsys):
    data = _rescaled(tmp_path, "C [pF]", 1000.0)
    run_file = _run_file(tmp_path, data, sampler={"walkers": 16})
    assert main(["run", str(run_file), "--no-progress"]) == 0
    # The run's messages and its echo go to stderr, the results to stdout.
    out = capsys.readouterr().err
    warning = out.index("WARNING: " + str(data) + ": the capacitance changes")
    assert warning < out.index("This is what I understood")  # before the sampler starts
    # The fit itself comes out far outside the plausible q: said in the output, in
    # summary.json's messages and as a banner of the report.
    assert "WARNING: the fitted q = " in out
    summary = json.loads((tmp_path / "slip" / "summary.json").read_text(encoding="utf-8"))
    fitted = [m for m in summary["messages"] if m.startswith("WARNING: the fitted q = ")]
    assert len(fitted) == 1 and "lies above the plausible 0.01 to 100" in fitted[0]
    assert any(m.startswith(f"WARNING: {data}: the capacitance") for m in summary["messages"])
    from bayes_tactile.reporting.sections.common import make_context
    from bayes_tactile.reporting.sections.headline import banners
    from bayes_tactile.rundir.read import load_run

    ctx = make_context(load_run(tmp_path / "slip"), tmp_path / "report", max_draws=100)
    loud = [text for text, title, level in banners(ctx) if (title, level) == ("WARNING", "danger")]
    assert fitted[0].removeprefix("WARNING: ") in loud


def test_fitted_values_outside_the_plausible_ranges_are_named():
    def p(median, low, high):
        return {"q05": low, "q50": median, "q95": high}

    ok = {"q": p(0.3, 0.28, 0.32), "mu0": p(210e3, 200e3, 220e3)}
    assert fitted_warnings(ok, "d.csv") == []
    q_line, mu0_line = fitted_warnings(
        {"q": p(450.8, 440.0, 460.0), "mu0": p(210e9, 200e9, 220e9)}, "d.csv"
    )
    assert q_line.startswith(
        "the fitted q = 450.8 (posterior median; 90% interval 440 to 460) lies above the "
        "plausible 0.01 to 100 of the correction factor of eq. 12"
    )
    assert q_line.endswith(
        "check the C (or dC) and U columns' headers in d.csv before using this calibration"
    )
    assert mu0_line.startswith("the fitted mu0 = C1 - C2 = 2.1e+08 kPa")
    assert (
        "lies above the plausible 1 to 50000 kPa of elastomers' and gels' shear moduli" in mu0_line
    )
    (low,) = fitted_warnings({"q": p(0.00045, 0.0004, 0.0005)}, "d.csv")
    assert "lies below the plausible 0.01 to 100" in low


# --------------------------------------------------------------------------------------
# Too little data, refused before sampling; a tared load cell accepted
# --------------------------------------------------------------------------------------


def test_a_two_point_file_is_refused_with_the_reason(tmp_path, capsys):
    data = tmp_path / "data.csv"
    data.write_text("U [um],F [N],C [pF]\n0,0,1.8123\n100,4.04,1.80926\n200,7.99,1.80686\n")
    run_file = _run_file(tmp_path, data)
    assert main(["run", str(run_file), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert (
        f"{data}: 2 loading point(s) (U > 0) at 2 distinct depth(s) cannot identify the 3 "
        "parameters the dC likelihood fits (q, gamma, sigma_dC): it needs at least 3 loading "
        "points (U > 0)"
    ) in err
    assert not (tmp_path / "slip").exists()  # refused before anything was written


def test_one_depth_cannot_give_gamma(tmp_path, capsys):
    data = tmp_path / "data.csv"
    data.write_text(
        "repeat,U [um],F [N],C [pF]\n"
        + "".join(f"{r},0,0,1.8123\n{r},100,4.0{r},1.8092{r}\n" for r in range(1, 6))
    )
    run_file = _run_file(tmp_path, data)
    assert main(["run", str(run_file), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "5 loading point(s) (U > 0) at 1 distinct depth(s)" in err
    assert "at least 2 distinct depths: at one depth (U/D_e)^gamma is a constant" in err
    # With gamma not sampled (fixed by the prior) one depth is enough for q.
    from bayes_tactile.inference.data_requirements import check_enough_data
    from bayes_tactile.inference.likelihood import DEFAULT_LIKELIHOOD

    check_enough_data(
        load_dataset(data), ("C1", "C2", "q", "sigma_F", "sigma_dC"), DEFAULT_LIKELIHOOD
    )


def test_a_negative_force_at_zero_depth_is_accepted_with_a_note(tmp_path):
    text = EXAMPLE.read_text(encoding="utf-8").replace(
        "1,1,loading,0,0.0000,1.81229461", "1,1,loading,0,-0.0031,1.81229461"
    )
    path = tmp_path / "tared.csv"
    path.write_text(text, encoding="utf-8")
    dataset = load_dataset(path)
    assert dataset.notes == (
        f"{path}: line 7: F = -0.0031 N at U = 0 um accepted: a row at U = 0 is a baseline "
        "reading, not fitted (a tared load cell may read slightly below zero there)",
    )
    assert dataset.n == load_dataset(EXAMPLE).n and (dataset.F > 0).all()
    # Below zero where the force is fitted stays a refusal.
    bad = tmp_path / "bad.csv"
    bad.write_text(text.replace("1,1,loading,25,1.2847,", "1,1,loading,25,-1.2847,"))
    with pytest.raises(DataError, match=r"line 8: F = -1.2847 N; a contact force is not negative"):
        load_dataset(bad)
