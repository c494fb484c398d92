"""The model-discrepancy term of the likelihood: ``[likelihood] discrepancy``."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from bayes_tactile.data.csv_reader import load_dataset
from bayes_tactile.inference.likelihood import LikelihoodError, likelihood_from_mapping
from bayes_tactile.inference.posterior import LogPosterior
from bayes_tactile.inference.priors.files import load_prior
from bayes_tactile.physics.design import PAPER

TABLE1 = load_dataset("paper-table1")
PRIOR = load_prior("weakly-informative")


def _posterior(discrepancy):
    table = {"observables": ["F", "dC"], "discrepancy": discrepancy}
    return LogPosterior(TABLE1, PAPER, PRIOR, likelihood_from_mapping(table, source="t.toml"))


def test_off_by_default_and_sampled_when_declared():
    assert likelihood_from_mapping({}, source="t").discrepancy == ()
    lp = _posterior(["dC", "F"])
    assert lp.names[-2:] == ("delta_F", "delta_dC")


def test_delta_scales_the_model_exactly():
    # F = mu0 K(U) (1 + delta_F) and dC = q eps_r basis (1 + delta_dC): a discrepancy
    # delta is the same likelihood as the model's linear factor scaled by 1 + delta.
    with_term = _posterior(["F", "dC"])
    without = _posterior([])
    rng = np.random.default_rng(0)
    values = {
        "C1": 150e3,
        "C2": -70e3,
        "q": 0.25,
        "gamma": -0.27,
        "sigma_F": 0.3,
        "sigma_dC": 0.2e-15,
    }
    for delta_F, delta_dC in rng.normal(0.0, 0.2, size=(5, 2)):
        theta = with_term.pack({**values, "delta_F": delta_F, "delta_dC": delta_dC})
        scaled = dict(
            values,
            C1=values["C1"] * (1 + delta_F),
            C2=values["C2"] * (1 + delta_F),
            q=values["q"] * (1 + delta_dC),
        )
        expected = without.log_likelihood(without.pack(scaled))
        # The same numbers through one more multiplication: round-off only.
        np.testing.assert_allclose(with_term.log_likelihood(theta), expected, rtol=1e-12)


@pytest.mark.parametrize(
    "table, message",
    [
        ({"discrepancy": "F"}, "a list without repeats"),
        ({"discrepancy": ["F", "F"]}, "a list without repeats"),
        ({"discrepancy": ["T"]}, "a list without repeats"),
        ({"observables": ["F"], "discrepancy": ["dC"]}, "does not use"),
    ],
)
def test_bad_declarations_are_refused(table, message):
    with pytest.raises(LikelihoodError, match=message):
        likelihood_from_mapping(table, source="t.toml")


def test_discrepancy_and_baseline_are_part_of_the_configuration(tmp_path):
    # config.json's likelihood (and so the configuration hash) carries the discrepancy
    # term and a baseline treatment other than the default, a loaded run reads them
    # back, and a campaign member's run file states them.
    from bayes_tactile.inference.likelihood import LikelihoodConfig
    from bayes_tactile.workflows.campaign.members import _likelihood_table
    from bayes_tactile.workflows.config import load_run_config

    runs = Path(__file__).resolve().parents[1] / "runs"
    text = (runs / "paper-table1.toml").read_text().replace("../sensors/", f"{runs}/../sensors/")

    def variant(name: str, line: str):
        path = tmp_path / f"{name}.toml"
        path.write_text(
            text.replace('observables = ["F", "dC"]', f'observables = ["F", "dC"]\n{line}')
        )
        return load_run_config(path)

    plain = variant("plain", "")
    with_delta = variant("delta", 'discrepancy = ["F"]')
    drifting = variant("drift", "baseline = { drift = true }")
    hashes = {plain.config_hash(), with_delta.config_hash(), drifting.config_hash()}
    assert len(hashes) == 3
    for cfg in (plain, with_delta, drifting):
        table = cfg.likelihood.to_dict()
        assert LikelihoodConfig.from_dict(table) == cfg.likelihood
        again = likelihood_from_mapping(_likelihood_table(cfg), source="member")
        assert again == cfg.likelihood
    assert "discrepancy" not in plain.likelihood.to_dict()
