"""Tests of the run report: it builds from a small run, the page is self-contained and
well formed, the numbers shown are those of summary.json, a non-converged run says so."""

from __future__ import annotations

import base64
import csv
import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from bayes_tactile.cli.app import main
from bayes_tactile.physics.design import PAPER
from bayes_tactile.reporting import report
from bayes_tactile.rundir.read import RunDirectoryError, load_run, seal_summary

from .report_helpers import parse, small_run

FIGURES = (
    "dC_force",
    "force_read_back",
    "force_displacement",
    "dC_displacement",
    "corner",
    "prior_posterior",
    "traces",
    "tau",
    "residuals",
    "pareto_k",
)
SECTIONS = (
    "1. What the calibration says about your sensor",
    "2. Calibration curve with predictive bands",
    "3. Posterior: corner plot and prior against posterior",
    "4. What the data determine",
    "5. Sampler diagnostics",
    "6. Model checking",
    "7. Reproducibility",
)


@pytest.fixture(scope="session")
def run_dir(tmp_path_factory):
    return small_run(tmp_path_factory)


@pytest.fixture(scope="session")
def built(run_dir, tmp_path_factory):
    out = tmp_path_factory.mktemp("report") / "small"
    index = report.build_report(run_dir, out)
    text = index.read_text(encoding="utf-8")
    return index, text, parse(text), None


def _csv(path: Path) -> list[dict[str, str]]:
    with path.open(newline="", encoding="utf-8") as stream:
        return list(csv.DictReader(stream))


def test_report_builds_into_the_given_folder(built):
    # Build time is measured in benchmarks, not asserted here.
    index, _, _, _ = built
    assert index.name == "index.html" and index.is_file()


def test_page_is_well_formed_and_self_contained(built):
    index, text, page, _ = built
    assert text.startswith("<!DOCTYPE html>")
    assert page.errors == [] and page.stack == []
    assert not [tag for tag, _ in page.tags if tag in ("script", "link", "iframe", "object")]
    assert "http://" not in text and "https://" not in text
    images = [attrs["src"] for tag, attrs in page.tags if tag == "img"]
    assert len(images) == len(FIGURES)
    for src in images:
        assert src.startswith("data:image/png;base64,")
        assert base64.b64decode(src.split(",", 1)[1]).startswith(b"\x89PNG\r\n\x1a\n")
    links = [attrs["href"] for tag, attrs in page.tags if tag == "a" and "href" in attrs]
    files = [href for href in links if not href.startswith("#")]
    assert files, "the page links its PDFs and CSVs"
    for href in files:
        assert not Path(href).is_absolute() and ".." not in Path(href).parts
        assert (index.parent / href).is_file(), href


#: The figures written as PDF too (of the sensor and its posterior); the diagnostics
#: are PNG only.
PDF_FIGURES = FIGURES[:6]


def test_every_figure_is_written_as_png_and_those_of_the_sensor_as_pdf(built):
    index, _, page, _ = built
    linked = {attrs["href"] for tag, attrs in page.tags if tag == "a" and "href" in attrs}
    for stem in FIGURES:
        png = index.parent / "figures" / f"{stem}.png"
        pdf = index.parent / "figures" / f"{stem}.pdf"
        assert png.read_bytes().startswith(b"\x89PNG\r\n\x1a\n"), stem
        if stem in PDF_FIGURES:
            assert pdf.read_bytes().startswith(b"%PDF"), stem
            assert f"figures/{stem}.pdf" in linked, stem
        else:
            assert not pdf.exists() and f"figures/{stem}.pdf" not in linked, stem


def test_every_table_has_its_csv_with_the_same_rows(built):
    index, text, page, _ = built
    csv_links = [
        attrs["href"]
        for tag, attrs in page.tags
        if tag == "a" and attrs.get("href", "").endswith(".csv")
    ]
    assert len(csv_links) == len(page.tables)
    for table, href in zip(page.tables, csv_links, strict=True):
        rows = _csv(index.parent / href)
        body = table[1:]  # the first row is the header
        for row in rows:
            for value in row.values():
                assert "np." not in value, (href, value)
        if href.endswith("calibration_table.csv"):
            # The page shows whole newtons, the CSV the finer grid.
            forces = {float(r["F_N"]) for r in rows}
            assert body and {float(r[0]) for r in body} <= forces
        else:
            assert len(rows) == len(body), href


def test_sections_come_in_the_issue_order(built):
    assert tuple(built[2].h2) == SECTIONS


def _headline(index: Path) -> tuple[list[dict[str, str]], list[dict[str, str]]]:
    """The identified quantities' rows and the prior-set ones, as the CSVs hold them."""
    tables = index.parent / "tables"
    return _csv(tables / "headline.csv"), _csv(tables / "prior_set.csv")


def test_headline_numbers_equal_summary_json(built, run_dir):
    index, _, page, _ = built
    summary = json.loads((run_dir / "summary.json").read_text())
    identified, prior = _headline(index)
    # What the reader sees first: the identified quantities, stiffness first; the
    # ridge parameters (seen by the model only through mu0 = C1 - C2) in their own table.
    assert [r["name"] for r in identified][:3] == ["mu0", "q_eps_r", "gamma"]
    assert {"C1", "C2", "C10", "C01"} <= {r["name"] for r in prior}
    assert not {"C1", "C2", "C10", "C01"} & {r["name"] for r in identified}
    names = [r["name"] for r in identified + prior]
    assert sorted(names) == sorted(summary["parameters"])
    # The page's first two tables are these two, in this order.
    for table, rows in zip(page.tables[:2], (identified, prior), strict=True):
        html_rows = table[1:]
        assert len(html_rows) == len(rows)
        for row, shown in zip(rows, html_rows, strict=True):
            p = summary["parameters"][row["name"]]
            factor = {"Pa": 1e-3, "F": 1e15, "N": 1.0, "1": 1.0}[p["unit"]]
            for column, key, cell in (("median", "q50", 2), ("q05", "q05", 3), ("q95", "q95", 4)):
                expected = p[key] * factor
                assert float(row[column]) == pytest.approx(expected, rel=1e-12, abs=0.0)
                assert shown[cell] == f"{expected:.4g}", (row["name"], column)


def test_identified_quantities_come_before_the_prior_set_ones_on_the_page(built):
    _, text, _, _ = built
    identified = text.index("What the data determine: posterior median")
    prior = text.index("Set by the prior, not by the data")
    assert identified < prior
    # Between them: the calibration curve and the read-back figure (the first screen).
    between = text[identified:prior]
    assert between.count("<img") == 2
    assert text.index("Checks: ") < identified  # the one-line verdict above them


def test_headline_shows_paper_values_and_the_baseline(built):
    rows = {r["name"]: r for r in sum(_headline(built[0]), [])}
    assert float(rows["mu0"]["paper"]) == pytest.approx(219.56)
    assert float(rows["C10"]["paper"]) == pytest.approx(70.25)
    assert float(rows["C2"]["paper"]) == pytest.approx(-79.06)
    assert float(rows["q"]["paper"]) == pytest.approx(0.2469)
    assert float(rows["q_eps_r"]["paper"]) == pytest.approx(0.2469 * PAPER.eps_r)
    assert float(rows["gamma"]["least_squares"]) == pytest.approx(-0.2695, abs=5e-4)
    assert rows["C1"]["least_squares"] == ""  # not identifiable by least squares
    assert "prior" in rows["C1"]["set_by"] and rows["mu0"]["set_by"] == "the data"


def test_non_converged_run_carries_the_banner_at_the_top(built, run_dir):
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["converged"] is False  # 1000 steps, tau near 20: by construction
    _, text, page, _ = built
    assert "NOT CONVERGED" in page.top_banners
    assert text.index("NOT CONVERGED") < text.index("<section")


def test_convergence_warning_follows_the_summary_flag(run_dir):
    summary = json.loads((run_dir / "summary.json").read_text())
    assert report.convergence_warning({**summary, "converged": True}) is None
    message = report.convergence_warning({**summary, "converged": False})
    assert message is not None and str(summary["steps"]) in message
    assert report.convergence_warning({"steps": 10}) is not None  # no flag: not converged


def test_converged_run_has_no_banner(run_dir, tmp_path):
    copy = tmp_path / "run"
    shutil.copytree(run_dir, copy)
    path = copy / "summary.json"
    summary = json.loads(path.read_text())
    # Sealed again as the run seals it: an edit the run did not make is refused.
    edited = seal_summary({**summary, "converged": True, "status": "converged"}, copy)
    path.write_text(json.dumps(edited))
    index = report.build_report(copy, tmp_path / "out", max_draws=300)
    page = parse(index.read_text(encoding="utf-8"))
    assert "NOT CONVERGED" not in page.top_banners
    assert "NOT CONVERGED" not in index.read_text(encoding="utf-8")


def test_suspicious_force_is_flagged(built):
    index, text, page, _ = built
    assert "SUSPICIOUS DATA POINT" in [t for t, _ in page.banner_titles]
    data = _csv(index.parent / "tables" / "data.csv")
    flagged = [float(r["U_um"]) for r in data if r["flag"]]
    assert flagged == [pytest.approx(90.0)]


def test_model_discrepancies_are_stated(built):
    text = built[1]
    assert "g(H)/H = 0.9776" in text
    assert "224.02 kPa" in text and "219.56 kPa" in text
    assert "≈ 0.195 N" in text


def test_observation_checks_and_loo(built):
    index = built[0]
    checks = _csv(index.parent / "tables" / "observation_checks.csv")
    assert len(checks) == 10
    for row in checks:
        assert 0.0 <= float(row["tail_probability"]) <= 1.0
        assert float(row["new_q05"]) <= float(row["new_q95"])
        assert math.isfinite(float(row["pareto_k"]))
    loo = {r["observations"]: r for r in _csv(index.parent / "tables" / "loo.csv")}
    assert set(loo) == {"F", "dC", "joint"}
    # The joint LOO leaves out one displacement (its F and its dC) at a time: as many
    # points as displacements, not the 2n values of both observables.
    assert int(loo["joint"]["n"]) == int(loo["F"]["n"]) == len(checks) // 2
    assert math.isfinite(float(loo["joint"]["se"]))


def test_diagnostics_state_thresholds_and_marks(built):
    index, text, page, _ = built
    header = next(t[0] for t in page.tables if t[0][0] == "quantity" and "R-hat" in t[0][1])
    assert header[1] == "R-hat (< 1.01)" and "400" in header[2] and "400" in header[3]
    rows = _csv(index.parent / "tables" / "diagnostics.csv")
    assert rows and all(r["r_hat_pass"] in ("True", "False") for r in rows)
    assert "PASS" in text or "FAIL" in text
    acceptance = _csv(index.parent / "tables" / "acceptance.csv")
    assert len(acceptance) == 4


def test_tau_table_is_computed_from_the_chain(built, run_dir):
    index = built[0]
    rows = _csv(index.parent / "tables" / "tau_against_length.csv")
    lengths = [int(r["N"]) for r in rows]
    run = load_run(run_dir)
    chains, names = run.chains()
    # The chain after the adaptive moves' first phase, as the run's checks judge it.
    start = json.loads((run_dir / "summary.json").read_text())["first_phase_steps"]
    assert start == 300
    assert lengths == sorted(set(lengths)) and lengths[-1] == chains[0].shape[0] - start
    from bayes_tactile.inference.autocorr import integrated_time

    expected = np.max([integrated_time(c[start:]) for c in chains], axis=0)
    np.testing.assert_allclose([float(rows[-1][n]) for n in names], expected, rtol=1e-12)


def test_reproducibility_table_carries_the_hashes(built, run_dir):
    index = built[0]
    summary = json.loads((run_dir / "summary.json").read_text())
    rows = {r["item"]: r["value"] for r in _csv(index.parent / "tables" / "reproducibility.csv")}
    assert rows["seed"] == str(summary["seed"])
    assert rows["data sha256"] == summary["data_sha256"]
    assert rows["config hash (sha256 of the resolved config)"] == summary["config_hash"]
    assert rows["command"] == "pytest"
    versions = {r["package"]: r["version"] for r in _csv(index.parent / "tables" / "versions.csv")}
    assert versions == summary["versions"]


def test_default_out_dir_is_reports_under_the_working_directory(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert report.default_out_dir("paper-table1") == tmp_path / "reports" / "paper-table1"


def test_cli_report_prints_the_path(run_dir, tmp_path, monkeypatch, capsys):
    calls = []

    def fake(run_dir_arg, out_arg):
        calls.append((run_dir_arg, out_arg))
        return Path(out_arg) / "index.html"

    monkeypatch.setattr(report, "build_report", fake)
    assert main(["report", str(run_dir), "--out", str(tmp_path / "r")]) == 0
    out = capsys.readouterr().out
    assert calls == [(str(run_dir), str(tmp_path / "r"))]
    assert f"report: {tmp_path / 'r' / 'index.html'}" in out
    assert "did NOT converge" in out


def test_cli_report_refuses_an_unfinished_run(tmp_path, capsys):
    (tmp_path / "config.json").write_text("{}")
    assert main(["report", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "summary.json" in err and "resume" in err
    assert main(["report", str(tmp_path / "missing")]) == 2


def test_load_run_checks_the_chain_against_the_posterior(run_dir, tmp_path):
    copy = tmp_path / "run"
    shutil.copytree(run_dir, copy)
    run = load_run(copy)
    chains, names = run.chains()
    assert names == tuple(run.summary["sampled"])
    assert len(chains) == 4 and chains[0].shape == (1000, 16, len(names))
    # The natural scale: q is positive although the sampler stores log q.
    assert np.all(chains[0][..., names.index("q")] > 0)
    (copy / "chain.h5").unlink()
    with pytest.raises(RunDirectoryError, match="chain"):
        load_run(copy).chains()


def test_headline_rows_by_hand():
    summary = {
        "parameters": {
            "mu0": {
                "q50": 2.0e5,
                "q05": 1.8e5,
                "q95": 2.2e5,
                "sd": 1e4,
                "unit": "Pa",
                "fixed": False,
                "prior": {"sd": 1e6},
            },
            "sigma_dC": {
                "q50": 1e-16,
                "q05": 5e-17,
                "q95": 3e-16,
                "sd": 5e-17,
                "unit": "F",
                "fixed": False,
                "prior": {"sd": 5e-17},
            },
        },
        "likelihood": {"dC": {"family": "normal"}},
    }
    rows = {r["name"]: r for r in report.headline_rows(summary, 2.48, None)}
    assert rows["mu0"]["median"] == pytest.approx(200.0) and rows["mu0"]["unit"] == "kPa"
    assert rows["mu0"]["contraction"] == pytest.approx(1 - 1e-4)
    assert rows["mu0"]["set_by"] == "the data"
    assert rows["sigma_dC"]["median"] == pytest.approx(0.1) and rows["sigma_dC"]["unit"] == "fF"
    assert rows["sigma_dC"]["contraction"] == pytest.approx(0.0)
    assert rows["sigma_dC"]["set_by"] == "the prior"


def test_number_cells_and_file_links(tmp_path):
    from bayes_tactile.reporting.html import Number, Report, write_table_csv

    page = Report("t")
    section = page.section("s")
    section.table([[Number(1234.5678), Number(0.99998, 3, "f"), Number(float("nan"))]])
    csv_path = write_table_csv(
        [[Number(1234.5678), np.float64(0.25)]], ["a", "b"], tmp_path / "t.csv"
    )
    section.link(csv_path, "table as CSV")
    text = page.render(tmp_path)
    assert '<td class="num">1235</td>' in text and '<td class="num">1.000</td>' in text
    assert '<td class="num">–</td>' in text
    assert '<a href="t.csv">table as CSV</a>' in text
    assert csv_path.read_text().splitlines()[1] == "1234.5678,0.25"
    csv_path.unlink()
    with pytest.raises(FileNotFoundError, match="t.csv"):
        page.render(tmp_path)
