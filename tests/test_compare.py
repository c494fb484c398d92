"""Design comparison: metrics against hand computations, modes, synthetic recovery, refusals."""

from __future__ import annotations

import dataclasses
import html
import json

import numpy as np
import pytest

from bayes_tactile.cli.app import main
from bayes_tactile.io.errors import ConfigError
from bayes_tactile.physics import model
from bayes_tactile.physics.design import PAPER
from bayes_tactile.rundir import RunDirectoryError
from bayes_tactile.workflows.compare.config import load_compare_config
from bayes_tactile.workflows.compare.core import compare
from bayes_tactile.workflows.compare.metrics import MetricSettings, design_metrics
from bayes_tactile.workflows.run import ResultExistsError, run

from .calib_helpers import write_csv, write_run

POINT = {"mu0": np.array([220e3]), "q": np.array([0.25]), "gamma": np.array([-0.27])}


def test_sensitivity_equals_finite_difference_of_the_model():
    settings = MetricSettings(U_points=4000)
    m = design_metrics(POINT, PAPER, settings)

    # Independent check: invert F(U) = F0 by bisection, then difference |dC| in F.
    def U_at(F0):
        lo, hi = 1e-9, 0.8 * PAPER.H
        for _ in range(200):
            mid = 0.5 * (lo + hi)
            if model.contact_force(mid, 220e3, PAPER) < F0:
                lo = mid
            else:
                hi = mid
        return 0.5 * (lo + hi)

    def mag(F0):
        return -model.capacitance_change(U_at(F0), 0.25, -0.27, PAPER)

    h = 1e-3
    S = (mag(0.5 + h) - mag(0.5 - h)) / (2 * h)
    # The grid's centred differences have relative error O((dU/U)^2) ~ 1e-5 here.
    assert m.sensitivity_low[0] == pytest.approx(S, rel=1e-3)
    a, b = settings.force_range
    assert m.sensitivity_mean[0] == pytest.approx((mag(b) - mag(a)) / (b - a), rel=1e-4)
    assert m.dC_at_force[0] == pytest.approx(mag(2.0), rel=1e-4)
    S_at = (mag(2.0 + h) - mag(2.0 - h)) / (2 * h)
    assert m.force_resolution[0] == pytest.approx(settings.capacitance_noise / S_at, rel=1e-3)


def test_gap_only_rescales_the_curve_in_transfer_mode():
    """dC scales as D_e^-(1 + gamma) for fixed q, gamma: sensitivities scale, the dynamic range does not."""
    s = MetricSettings()
    m20 = design_metrics(POINT, PAPER, s)
    m50 = design_metrics(POINT, dataclasses.replace(PAPER, D_e=50e-6), s)
    ratio = (50 / 20) ** (-(1 - 0.27))
    assert m50.sensitivity_mean[0] / m20.sensitivity_mean[0] == pytest.approx(ratio, rel=1e-6)
    assert m50.dynamic_range_force[0] == pytest.approx(m20.dynamic_range_force[0], rel=1e-9)


def test_force_range_beyond_the_domain_is_refused():
    with pytest.raises(ValueError, match="beyond the model's domain"):
        design_metrics(POINT, PAPER, MetricSettings(force_range=(0.5, 400.0)))
    with pytest.raises(ValueError, match=r"F\(0\+\) > 0"):
        design_metrics(POINT, PAPER, MetricSettings(low_force=0.05))


def _write_compare(path, body):
    path.write_text(body)
    return path


def test_nonphysical_design_and_bad_keys_are_refused(tmp_path):
    # A non-physical design is refused once the run's sensor is known
    # (tests/test_designs_from_run_sensor.py); a key or unit error at once.
    bad = _write_compare(
        tmp_path / "c.toml",
        'name = "c"\nmode = "transfer"\n[calibration]\nrun = "x"\n[[designs]]\nS_b = 950\n',
    )
    with pytest.raises(ConfigError, match=r"units is missing"):
        load_compare_config(bad)
    bad = _write_compare(
        tmp_path / "d.toml", 'name = "d"\nmode = "sideways"\n[[designs]]\nunits = "m"\nD_e = 2e-5\n'
    )
    with pytest.raises(ConfigError, match="allowed: \\['transfer', 'separate', 'joint'\\]"):
        load_compare_config(bad)
    bad = _write_compare(
        tmp_path / "e.toml", 'name = "e"\nmode = "separate"\n[[designs]]\nunits = "m"\nD_e = 2e-5\n'
    )
    with pytest.raises(ConfigError, match="needs 'run'"):
        load_compare_config(bad)
    bad = _write_compare(
        tmp_path / "f.toml",
        'name = "f"\nmode = "joint"\n[[designs]]\nunits = "m"\nD_e = 2e-5\ndata = "x.csv"\n[sweep]\nfield = "D_e"\nvalues = [1e-5, 2e-5]\n',
    )
    with pytest.raises(ConfigError, match="needs mode 'transfer'"):
        load_compare_config(bad)
    # Farads written where [metrics] capacitance_noise is in fF.
    bad = _write_compare(
        tmp_path / "g.toml",
        'name = "g"\nmode = "transfer"\n[calibration]\nrun = "x"\n[[designs]]\nunits = "um"\n'
        "D_e = 20\n[metrics]\ncapacitance_noise = 5e-17\n",
    )
    with pytest.raises(ConfigError, match=r"metrics.capacitance_noise = 5e-17 fF: must lie in"):
        load_compare_config(bad)


TRUTH = {"mu0": 230e3, "sigma_F": 0.08, "sigma_dC": 0.05e-15}
GAPS = {20: (0.60, -0.27), 50: (0.75, -0.07), 100: (0.42, 0.13)}  # (q, gamma) per gap, um


def _synthetic(tmp_path, gap, rng):
    design = dataclasses.replace(PAPER, D_e=gap * 1e-6)
    U = np.linspace(20e-6, 200e-6, 8)
    q, gamma = GAPS[gap]
    F = model.contact_force(U, TRUTH["mu0"], design) + rng.normal(0, TRUTH["sigma_F"], U.size)
    dC = model.capacitance_change(U, q, gamma, design) + rng.normal(0, TRUTH["sigma_dC"], U.size)
    return write_csv(tmp_path, f"gap{gap}", U * 1e6, F, dC * 1e15)


def _true_ranking(settings):
    means = {}
    for gap, (q, gamma) in GAPS.items():
        design = dataclasses.replace(PAPER, D_e=gap * 1e-6)
        m = design_metrics(
            {"mu0": np.array([TRUTH["mu0"]]), "q": np.array([q]), "gamma": np.array([gamma])},
            design,
            settings,
        )
        means[f"D_e = {gap} um"] = m.sensitivity_mean[0]
    return sorted(means, key=lambda k: -means[k]), means


@pytest.fixture(scope="module")
def synthetic_runs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("gaps")
    rng = np.random.default_rng(2018)
    data = {gap: _synthetic(tmp, gap, rng) for gap in GAPS}
    runs = {}
    # Noise scales fixed at the truth (a user who knows the instrument): 4 sampled
    # parameters per design, 8 in the joint fit, so the chains converge quickly.
    lik = {
        "F": {"family": "normal", "sigma": 0.08, "sigma_unit": "N"},
        "dC": {"family": "normal", "sigma": 0.05, "sigma_unit": "fF"},
    }
    for gap, path in data.items():
        cfg = write_run(
            tmp,
            name=f"run{gap}",
            dataset=str(path),
            likelihood=lik,
            design={"units": "um", "D_e": gap},
        )
        runs[gap] = run(cfg)
    return tmp, data, runs


def _designs(key, values):
    return "".join(
        f'[[designs]]\nlabel = "D_e = {gap} um"\nunits = "um"\nD_e = {gap}\n{key} = "{values[gap]}"\n'
        for gap in GAPS
    )


METRICS = "[metrics]\nlow_force = 0.5\nforce_range = [0.5, 3.0]\nforce_at = 2.0\n"


def test_separate_and_joint_recover_ranking_and_joint_is_more_precise(synthetic_runs):
    tmp, data, runs = synthetic_runs
    order, _ = _true_ranking(MetricSettings(force_range=(0.5, 3.0)))
    sep_cfg = _write_compare(
        tmp / "sep.toml",
        'name = "sep"\nmode = "separate"\n'
        + METRICS
        + _designs("run", {g: r.directory for g, r in runs.items()}),
    )
    sep = compare(sep_cfg)
    assert [row["design"] for row in sep.summary["ranking"]] == order
    assert any("separate mode" in m for m in sep.messages)
    joint_cfg = _write_compare(
        tmp / "joint.toml",
        'name = "joint"\nmode = "joint"\n'
        + METRICS
        + _designs("data", data)
        + '[joint]\nprior = "weakly-informative"\npooling = "none"\n'
        + '[joint.likelihood.F]\nfamily = "normal"\nsigma = 0.08\nsigma_unit = "N"\n'
        + '[joint.likelihood.dC]\nfamily = "normal"\nsigma = 0.05\nsigma_unit = "fF"\n'
        + "[joint.sampler]\nensembles = 4\nwalkers = 24\nchunk = 500\ncheck_every = 100\nmax_steps = 12000\nprogress = false\n",
    )
    joint = compare(joint_cfg)
    assert [row["design"] for row in joint.summary["ranking"]] == order
    info = joint.summary["provenance"]["joint"]
    assert info["converged"]
    # Known parameters recovered: truth inside the central 99.8% (about 3 sd).
    for d, (_gap, (q, gamma)) in enumerate(GAPS.items()):
        for name, value in ((f"q[{d}]", q), (f"gamma[{d}]", gamma)):
            p = info["parameters"][name]
            assert abs(p["q50"] - value) < 3.1 * p["sd"], (name, p, value)
    # Joint fit uses all three force data sets: at least as precise on C1 - C2 as
    # any separate fit (sd estimates carry ~2-3% Monte-Carlo error; allow 5%).
    separate_sd = [r.summary["parameters"]["mu0"]["sd"] for r in runs.values()]
    assert info["mu0_sd"] <= 1.05 * min(separate_sd)
    assert abs(
        np.median([r.summary["parameters"]["mu0"]["q50"] for r in runs.values()]) - TRUTH["mu0"]
    ) < 3 * max(separate_sd)


def test_transfer_mode_outputs_and_no_silent_overwrite(synthetic_runs):
    tmp, data, runs = synthetic_runs
    cfg = _write_compare(
        tmp / "tr.toml",
        f'name = "tr"\nmode = "transfer"\n[calibration]\nrun = "{runs[20].directory}"\n'
        + METRICS
        + '[[designs]]\nlabel = "a"\nunits = "um"\nD_e = 20\n[[designs]]\nlabel = "b"\nunits = "um"\nD_e = 60\n'
        + '[sweep]\nfield = "D_e"\nunits = "um"\nvalues = [10, 20, 40]\n',
    )
    result = compare(cfg)
    out = result.directory
    for name in (
        "index.html",
        "metrics.csv",
        "pairwise.csv",
        "ranking.csv",
        "sweep.csv",
        "figures/sweep.png",
        "figures/sweep.pdf",
    ):
        assert (out / name).exists(), name
    html = (out / "index.html").read_text()
    assert "ASSUMPTION (transfer mode)" in html and "mode: transfer" in html
    summary = json.loads((out / "comparison.json").read_text())
    # Same posterior draws: the narrower gap is more sensitive in every draw.
    assert summary["pairwise"]["a"]["b"] == 1.0
    with pytest.raises(ResultExistsError):
        compare(cfg)
    compare(cfg, force=True)
    assert list(out.glob("replaced-*/comparison.json"))


def test_a_length_sweep_needs_units_and_a_missing_run_names_its_key(tmp_path):
    body = 'name = "s"\n[calibration]\nrun = "{run}"\n[[designs]]\nunits = "um"\nD_e = 20\n'
    bad = _write_compare(
        tmp_path / "s.toml", body.format(run="x") + '[sweep]\nfield = "D_e"\nvalues = [10, 20]\n'
    )
    with pytest.raises(ConfigError, match=r"s\.toml: sweep\.units is missing"):
        load_compare_config(bad)
    missing = _write_compare(tmp_path / "m.toml", body.format(run="absent"))
    with pytest.raises(RunDirectoryError, match=r"m\.toml: calibration\.run: .*absent: no such"):
        compare(missing)


def test_cli_echoes_designs_runs_and_metrics_before_it_computes(synthetic_runs, capsys):
    tmp, _data, runs = synthetic_runs
    cfg = _write_compare(
        tmp / "echo.toml",
        f'name = "echo"\n[calibration]\nrun = "{runs[20].directory}"\n'
        + METRICS
        + '[[designs]]\nlabel = "wide"\nunits = "mm"\nD_e = 0.06\n',
    )
    assert main(["compare", str(cfg)]) == 0
    captured = capsys.readouterr()
    # The echo on stderr; the results, the transfer assumption first, on stdout.
    assert "This is what I understood:" not in captured.out
    assert captured.out.startswith("ASSUMPTION")
    echo = captured.err[captured.err.index("This is what I understood:") :]
    assert "'wide': H 1000," in echo and "D_e 60," in echo  # the file's mm shown in um
    assert f"run run20 ({runs[20].directory})" in echo
    assert "mean over 0.5-3 N" in echo and "at 2 N" in echo
    # What the page flags at its top (READ FIRST) the console prints, in the same words.
    summary = json.loads((tmp / "echo" / "comparison.json").read_text())
    page = (tmp / "echo" / "index.html").read_text()
    flagged = [m for m in summary["messages"] if m.startswith(("ASSUMPTION", "EXTRAPOLATED"))]
    assert flagged  # the transfer assumption at least
    for message in flagged:
        assert message in captured.out and html.escape(message) in page


def test_joint_posterior_refusals_are_user_errors_not_bugs():
    # A prior that fixes q, one design only, an unknown pooling: the user's input, so a
    # ConfigError (one line, exit 2), not a ValueError shown as an internal error.
    from bayes_tactile.data.csv_reader import load_dataset
    from bayes_tactile.inference.likelihood import DEFAULT_LIKELIHOOD
    from bayes_tactile.inference.multi_design import JointLogPosterior
    from bayes_tactile.inference.priors.files import load_prior
    from bayes_tactile.io.errors import UserError

    data = load_dataset("paper-table1")
    prior = load_prior("weakly-informative")
    members = [(data, PAPER), (data, dataclasses.replace(PAPER, D_e=50e-6))]
    with pytest.raises(ConfigError, match="at least two designs") as info:
        JointLogPosterior(members[:1], prior, DEFAULT_LIKELIHOOD)
    assert isinstance(info.value, UserError)
    with pytest.raises(ConfigError, match="joint.pooling = 'full'"):
        JointLogPosterior(members, prior, DEFAULT_LIKELIHOOD, pooling="full")
