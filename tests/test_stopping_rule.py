"""The convergence rules of sampler.stop (bayes_tactile.inference.sampler.schedule)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from bayes_tactile.inference.convergence import ensemble_bulk_tail_ess
from bayes_tactile.inference.sampler import SamplerSettings
from bayes_tactile.inference.sampler.kept import MAX_KEPT_DRAWS, kept_steps
from bayes_tactile.inference.sampler.schedule import CheckSchedule, kept_ess
from bayes_tactile.io.errors import ConfigError
from bayes_tactile.workflows.config import load_run_config
from bayes_tactile.workflows.run import run

REPO = Path(__file__).resolve().parent.parent

TAU = np.full((4, 2), 10.0)


def _never() -> float:
    raise AssertionError("the ESS must not be computed before the length condition holds")


def test_ess_rule_needs_the_length_first():
    schedule = CheckSchedule(SamplerSettings(), origin=300)
    # 400 steps after the origin, 50 tau = 500: too short, and the ESS is not computed.
    assert not schedule.update(700, TAU, _never)
    assert schedule.next_check == 800  # 0.9 * 50 * 10 = 450 steps after the origin
    assert not schedule.update(800, TAU, _never)  # 500 is not > 500


def test_ess_rule_then_the_target():
    settings = SamplerSettings(ess_target=1000.0)
    schedule = CheckSchedule(settings, origin=300)
    assert not schedule.update(900, TAU, lambda: 999.0)
    assert schedule.update(1000, TAU, lambda: 1000.0)
    assert not CheckSchedule(settings, origin=300).update(900, TAU, lambda: math.nan)


def test_ess_rule_converges_at_its_first_check():
    """No stability condition: the first check that finds the length condition may stop."""
    assert CheckSchedule(SamplerSettings(), origin=0).update(600, TAU, lambda: 500.0)


def test_kept_ess_is_the_ess_of_the_kept_draws():
    rng = np.random.default_rng(7)
    K, n, W = 4, 600, 8
    chain = rng.standard_normal((K, n + 50, W, 2))  # steps beyond n are ignored
    chain[..., 1] = np.cumsum(chain[..., 1], axis=1) * 0.1 + chain[..., 1]
    tau = np.array([[1.0, 20.0]] * K)
    burn, thin = kept_steps(tau, 100, n, K, W)
    assert (burn, thin) == (140, 20)
    expected = min(
        min(ensemble_bulk_tail_ess(chain[:, burn:n, :, j].reshape(K, -1), W, thin=thin))
        for j in range(2)
    )
    assert kept_ess(chain, n, tau, 100) == expected
    # Fewer than 4 kept steps: no ESS.
    assert math.isnan(kept_ess(chain, 200, tau, 100))


def test_kept_steps_caps_the_draws():
    burn, thin = kept_steps(np.full((4, 1), 2.0), 300, 10_300, 4, 32)
    assert burn == 304
    assert len(range(burn, 10_300, thin)) * 4 * 32 <= MAX_KEPT_DRAWS


def test_the_tau_stable_rule_is_refused_naming_the_allowed_rule():
    with pytest.raises(ConfigError, match="sampler.stop = 'tau-stable'; allowed: 'ess'"):
        SamplerSettings(stop="tau-stable")
    assert SamplerSettings().to_table()["stop"] == "ess"


def _paper_run(tmp_path, **sampler):
    cfg = load_run_config(REPO / "runs" / "paper-table1.toml", {"progress": False, **sampler})
    outcome = run(cfg, out=tmp_path / "run", progress=False, command=[])
    return outcome, json.loads((tmp_path / "run" / "summary.json").read_text())


def _check_steps(summary):
    return [h["steps"] for h in summary["tau_history"]]


def test_paper_run_stops_at_the_first_long_enough_check(tmp_path):
    """The ESS of the kept draws is far above 400 once the chain is 50 tau long."""
    outcome, summary = _paper_run(tmp_path)
    result = outcome.sampling
    origin = summary["first_phase_steps"]
    assert summary["converged"]
    tau_factor = SamplerSettings().tau_factor
    history = summary["tau_history"]
    assert result.steps - origin > tau_factor * summary["tau_max"]
    # At the check before, the length condition failed (tau_max is every ensemble's).
    assert not history[-2]["steps"] - origin > tau_factor * history[-2]["tau_max"]
    sampled = summary["sampled"]
    assert (
        min(
            min(summary["parameters"][p]["ess_bulk"], summary["parameters"][p]["ess_tail"])
            for p in sampled
        )
        >= 400
    )


def test_a_higher_target_runs_on_until_it_is_met(tmp_path):
    """ess_target binds: the run goes past the first long-enough check to reach it, and
    the ESS summary.json reports for the sampled parameters is the one judged."""
    target = 5000.0
    outcome, summary = _paper_run(tmp_path, ess_target=target)
    result = outcome.sampling
    origin = summary["first_phase_steps"]
    assert summary["converged"]
    history = summary["tau_history"]
    long_enough = [h["steps"] for h in history if h["steps"] - origin > 50 * h["tau_max"]]
    assert result.steps > long_enough[0]
    reported = min(
        min(summary["parameters"][p]["ess_bulk"], summary["parameters"][p]["ess_tail"])
        for p in summary["sampled"]
    )
    chains = np.stack([c.chain for c in result.chains])
    judged = kept_ess(chains, result.steps, result.tau, origin)
    assert reported == pytest.approx(judged, rel=1e-9)
    assert judged >= target


# A run that cannot meet the rule within max_steps stops early (schedule.stop_reason).


def test_a_tau_beyond_the_budget_stops_the_run_at_the_second_check():
    settings = SamplerSettings(max_steps=10_000)
    schedule = CheckSchedule(settings, origin=0)
    long_tau = np.full((4, 2), 250.0)  # 50 tau = 12500 steps > the 10000 of the budget
    assert not schedule.update(2000, long_tau, _never)
    assert schedule.stop_reason is None  # one estimate may be a transient
    assert schedule.next_check == 2100  # confirmed at the next block, not skipped
    assert not schedule.update(2100, long_tau, _never)
    assert "50 x tau = 12500 steps" in schedule.stop_reason
    assert "step 2100 of max_steps = 10000" in schedule.stop_reason


def test_a_shortfall_that_does_not_repeat_does_not_stop():
    schedule = CheckSchedule(SamplerSettings(max_steps=10_000), origin=0)
    schedule.update(2000, np.full((4, 2), 250.0), _never)
    schedule.update(2100, np.full((4, 2), 150.0), _never)  # 7500 steps: within the budget
    schedule.update(2200, np.full((4, 2), 250.0), _never)
    assert schedule.stop_reason is None


def test_an_ess_that_projects_below_the_target_stops_the_run():
    # Length condition holds (50 x 10 < 1000); the burn-in ends at 300 + 2 x 10 = 320,
    # so ESS 100 on 980 steps projects to 100 x 3680 / 980 = 376 < 400 at max_steps.
    schedule = CheckSchedule(SamplerSettings(max_steps=4000), origin=300)
    assert not schedule.update(1300, TAU, lambda: 100.0)
    assert not schedule.update(1400, TAU, lambda: 100.0)
    assert "projects to" in schedule.stop_reason and "ess_target = 400" in schedule.stop_reason
    # Ten times the ESS projects past the target: the run goes on.
    schedule = CheckSchedule(SamplerSettings(max_steps=4000), origin=300)
    schedule.update(1300, TAU, lambda: 1000.0)
    schedule.update(1400, TAU, lambda: 1000.0)
    assert schedule.stop_reason is None


def _thin_ring(z: np.ndarray) -> np.ndarray:
    """A ring of relative width 1e-3: the stretch move crawls round it, tau grows with n."""
    r = np.hypot(z[:, 0], z[:, 1])
    return -0.5 * ((r - 1.0) / 1e-3) ** 2


def _on_ring(rng: np.random.Generator, n: int) -> np.ndarray:
    angle = rng.uniform(0.0, 2.0 * np.pi, n)
    return np.c_[np.cos(angle), np.sin(angle)]


def test_a_run_that_cannot_mix_stops_early_keeps_its_chain_and_stays_stopped(tmp_path):
    from bayes_tactile.inference.sampler import run_ensembles
    from bayes_tactile.inference.sampler.checkpoint import read_checkpoint

    settings = SamplerSettings(
        ensembles=2, walkers=8, chunk=1000, check_every=100, max_steps=10_000,
        moves="stretch", progress=False, seed=1,
    )  # fmt: skip
    checkpoint = tmp_path / "chain.h5"
    first = run_ensembles(_thin_ring, ("x", "y"), _on_ring, settings, checkpoint=checkpoint)
    assert first.status == "not_converged" and not first.converged
    assert first.steps < settings.max_steps
    assert "50 x tau" in first.stop_reason
    # The chain so far is on disk, at the step of the stop (not the last chunk's).
    kept = read_checkpoint(checkpoint, ensembles=2, walkers=8, ndim=2, fingerprint="")
    assert kept[0].steps == first.steps
    # A rerun replays the checks, stops at the same step and samples nothing.
    again = run_ensembles(_thin_ring, ("x", "y"), _on_ring, settings, checkpoint=checkpoint)
    assert again.resumed_from == again.steps == first.steps
    assert again.stop_reason == first.stop_reason


def test_a_run_stopped_early_says_why_once_and_in_summary_json(tmp_path, capsys):
    """tau_factor 1000 asks for a chain of 1000 tau, beyond the 2000 steps of the budget:
    the run stops at a check before the cap; the console says why once, summary.json too,
    and a rerun finds the finished run."""
    from bayes_tactile.cli.app import main

    from .fault_helpers import write_fault_run

    run_file = write_fault_run(
        tmp_path, max_steps=2000, chunk=500, tau_factor=1000, stop_early=True
    )
    assert main(["run", str(run_file), "--out", str(tmp_path / "run")]) == 0
    shown = capsys.readouterr()
    assert (shown.out + shown.err).count("stopped early at step") == 1
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["status"] == "not_converged" and not summary["converged"]
    assert summary["steps"] < 2000
    assert f"stopped early at step {summary['steps']}" in summary["stop_reason"]
    assert "1000 x tau" in summary["stop_reason"]
    assert (tmp_path / "run" / "chain.h5").is_file()
    # A rerun finds the finished run (it does not sample again).
    assert main(["run", str(run_file), "--out", str(tmp_path / "run")]) == 2
    assert "holds a finished run" in capsys.readouterr().err
    assert json.loads((tmp_path / "run" / "summary.json").read_text()) == summary


def test_the_report_says_why_a_run_stopped_early():
    from bayes_tactile.reporting.sections.headline import convergence_warning

    reason = "stopped early at step 800 of max_steps = 40000: the largest tau is ..."
    summary = {"converged": False, "status": "not_converged", "steps": 800, "stop_reason": reason}
    warning = convergence_warning(summary, 50.0)
    assert warning.startswith(f"The sampler {reason}.") and "NOT converged" in warning
