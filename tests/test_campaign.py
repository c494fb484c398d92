"""Campaigns: grid files, the local pool and a real Dask cluster, resuming, failures, the table.

The members are small force-only runs (C1 sampled, C2, q and gamma fixed by the
prior, the force noise fixed by the likelihood), so each fit takes about a second
and the statistics of a run are not what these tests check; the campaign machinery
is. Exact equalities (same summaries from two executors, from an interrupted and an
uninterrupted campaign) need no tolerance: the runs are deterministic given their
seeds, and a resumed run continues the same random stream (runner docstring).
"""

from __future__ import annotations

import copy
import csv
import json
import os
import textwrap
from pathlib import Path

import pytest

from bayes_tactile.cli.app import main
from bayes_tactile.io.errors import ConfigError
from bayes_tactile.workflows.campaign.config import load_campaign
from bayes_tactile.workflows.campaign.execute import local_pool, member_status
from bayes_tactile.workflows.campaign.members import FINISHED, finished_summary
from bayes_tactile.workflows.campaign.runner import run_campaign

from .calib_helpers import FIXED_C2_Q_GAMMA

SAMPLER = {
    "ensembles": 2,
    "walkers": 8,
    "chunk": 100,
    "check_every": 100,
    "max_steps": 300,
    "stop_early": False,
    "prior_draws": 100,
    "progress": False,
}


def _prior(path: Path, mu_kPa: float, sigma_kPa: float) -> Path:
    path.write_text(
        textwrap.dedent(
            f"""
            [C1]
            distribution = "normal"
            mu = {mu_kPa}
            sigma = {sigma_kPa}
            unit = "kPa"
{FIXED_C2_Q_GAMMA}
            """
        )
    )
    return path


def _campaign_file(
    directory: Path,
    priors: list[str],
    *,
    likelihoods: tuple[str, ...] = ("normal", "student_t"),
    name: str = "small",
) -> Path:
    directory.mkdir(parents=True, exist_ok=True)
    lines = [
        f'name = "{name}"',
        'datasets = ["paper-table1"]',
        "priors = [" + ", ".join(f'"{p}"' for p in priors) + "]",
        "seeds = [11]",
    ]
    for label in likelihoods:
        nu = ", nu = 4" if label == "student_t" else ""
        lines += [
            f"[likelihoods.{label}]",
            'observables = ["F"]',
            f'F = {{ family = "{label}", sigma = 0.3, sigma_unit = "N"{nu} }}',
        ]
    lines.append("[sampler]")
    lines += [f"{k} = {json.dumps(v)}" for k, v in SAMPLER.items()]
    path = directory / f"{name}.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.fixture(scope="module")
def inputs(tmp_path_factory) -> Path:
    """Two prior files beside the campaign files."""
    folder = tmp_path_factory.mktemp("campaign-inputs")
    _prior(folder / "narrow.toml", 140.0, 30.0)
    _prior(folder / "wide.toml", 140.0, 300.0)
    return folder


@pytest.fixture(scope="module")
def local_result(inputs, tmp_path_factory):
    """The 2 priors x 2 likelihoods campaign on the local pool, with its report."""
    config = _campaign_file(inputs, ["narrow.toml", "wide.toml"])
    out = tmp_path_factory.mktemp("local") / "out"
    with local_pool(2) as executor:
        return run_campaign(load_campaign(config, out=out), executor=executor, progress=False)


def _summaries(campaign) -> dict[str, dict]:
    """Every member's summary.json without its integrity hashes (they cover posterior.nc,
    whose attributes hold the time it was written, so two equal runs differ there)."""
    summaries = {
        m.name: json.loads((m.directory / "summary.json").read_text()) for m in campaign.members
    }
    for summary in summaries.values():
        summary.pop("integrity")
    return summaries


def _attempts(member) -> list[dict]:
    return json.loads((member.directory / "member.json").read_text())["attempts"]


def test_campaign_file_builds_the_grid_inside_its_folder(inputs, tmp_path):
    config = _campaign_file(inputs, ["narrow.toml", "wide.toml"], name="grid")
    campaign = load_campaign(config, out=tmp_path / "out")
    assert len(campaign.members) == 4
    assert [m.settings["prior"] for m in campaign.members] == ["narrow", "narrow", "wide", "wide"]
    assert [m.settings["likelihood"] for m in campaign.members] == ["normal", "student_t"] * 2
    root = (tmp_path / "out" / "members").resolve()
    for m in campaign.members:
        assert m.directory.parent == root
        assert m.directory.name == f"{m.name}-{m.key[:12]}"
        assert m.config.sampler.seed == 11 and m.config.likelihood.names() == ("F",)
    assert len({m.key for m in campaign.members}) == 4

    # A changed input never reuses a stale result: new prior bytes, new key and directory.
    changed = tmp_path / "inputs"
    changed.mkdir()
    _prior(changed / "narrow.toml", 140.0, 31.0)
    _prior(changed / "wide.toml", 140.0, 300.0)
    moved = load_campaign(
        _campaign_file(changed, ["narrow.toml", "wide.toml"], name="grid"), out=tmp_path / "out"
    )
    keys = {m.name: m.key for m in campaign.members}
    assert len(moved.members) == 4
    assert all(m.key != keys[m.name] for m in moved.members)


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        ('colour = "red"', "unknown key(s) ['colour']"),
        ('[likelihoods."../x"]\nobservables = ["F"]', "a label is 1-40 letters"),
        ("seeds = [1, 1]", "seeds = [1, 1]"),
    ],
)
def test_campaign_file_refuses_bad_keys(tmp_path, extra, message):
    path = tmp_path / "bad.toml"
    path.write_text(f'name = "bad"\ndatasets = ["paper-table1"]\npriors = ["paper-fe"]\n{extra}\n')
    with pytest.raises(
        ConfigError, match=message.replace("[", r"\[").replace("(", r"\(").replace(")", r"\)")
    ):
        load_campaign(path)


def test_local_pool_runs_every_member_and_the_table_equals_the_summaries(local_result):
    campaign = local_result.campaign
    assert set(local_result.statuses.values()) <= set(FINISHED)
    assert len(local_result.records) == 4
    with open(local_result.table, newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["member"] for r in rows] == [m.name for m in campaign.members]
    for row, member in zip(rows, campaign.members, strict=True):
        summary = finished_summary(member)
        mu0 = summary["parameters"]["mu0"]
        # Full precision in the CSV: the numbers are the summary's, not approximations.
        assert float(row["mu0_q50 [Pa]"]) == mu0["q50"]
        assert float(row["mu0_q05 [Pa]"]) == mu0["q05"]
        assert float(row["C1_r_hat"]) == summary["parameters"]["C1"]["r_hat"]
        assert float(row["C1_ess_bulk"]) == summary["parameters"]["C1"]["ess_bulk"]
        assert row["status"] == summary["status"] and row["prior"] == member.settings["prior"]
        assert float(row["wall_time_s [s]"]) > 0
        assert row["elpd_loo"] != "" and float(row["elpd_loo_se"]) > 0
        # Every member is an ordinary run directory, plus its run file and attempt log.
        for name in (
            "summary.json",
            "posterior.nc",
            "chain.h5",
            "config.json",
            "config.toml",
            "run.toml",
        ):
            assert (member.directory / name).is_file()
        assert (member.directory / "config.toml").read_text() == member.run_file
    page = local_result.report.read_text(encoding="utf-8")
    for heading in (
        "Each parameter across members",
        "LOO comparison of the likelihood choices",
        "Prior sensitivity",
        "reference prior: narrow",
    ):
        assert heading in page
    assert (local_result.report.parent / "forest.png").is_file()
    state = json.loads((campaign.out / "campaign.json").read_text())
    assert [m["status"] for m in state["members"]] == [
        local_result.statuses[m.name] for m in campaign.members
    ]


def test_dask_cluster_gives_the_same_results_as_the_local_pool(local_result, inputs, tmp_path):
    from distributed import Client, LocalCluster

    config = _campaign_file(inputs, ["narrow.toml", "wide.toml"])
    campaign = load_campaign(config, out=tmp_path / "dask")
    with LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address="127.0.0.1:0",
    ) as cluster:  # the dashboard on a free loopback port: 8787 may be taken
        result = run_campaign(
            campaign, scheduler=cluster.scheduler_address, progress=False, report=False
        )
        with Client(cluster.scheduler_address) as client:
            worker_pids = set(client.run(os.getpid).values())
    assert result.statuses == local_result.statuses
    state = json.loads((campaign.out / "campaign.json").read_text())
    assert state["executor"] == f"dask.distributed cluster at {cluster.scheduler_address}"
    # Every member ran in a Dask worker process, not here and not in a local pool.
    assert {_attempts(m)[0]["pid"] for m in campaign.members} <= worker_pids
    assert _summaries(campaign) == _summaries(local_result.campaign)


def test_interrupted_campaign_completes_with_every_member_run_once(local_result, inputs, tmp_path):
    config = _campaign_file(inputs, ["narrow.toml", "wide.toml"])
    campaign = load_campaign(config, out=tmp_path / "resumed")
    with local_pool(2) as executor:  # one pool for the three calls
        # Half of the members start, and each is stopped after its first chunk.
        first = run_campaign(
            campaign,
            executor=executor,
            progress=False,
            report=False,
            loo=False,
            max_members=2,
            stop_after_chunks=1,
        )
        assert sorted(first.statuses.values()) == [
            "interrupted",
            "interrupted",
            "pending",
            "pending",
        ]
        second = run_campaign(campaign, executor=executor, progress=False, report=False, loo=False)
        third = run_campaign(campaign, executor=executor, progress=False, report=False, loo=False)
    assert set(second.statuses.values()) <= set(FINISHED)
    assert len(second.records) == 4 and third.records == {}  # the third call ran nothing
    interrupted = {name for name, status in first.statuses.items() if status == "interrupted"}
    for member in campaign.members:
        attempts = _attempts(member)
        finished = [a for a in attempts if a["status"] in FINISHED]
        assert len(finished) == 1, member.name
        if member.name in interrupted:
            assert [a["status"] for a in attempts][0] == "interrupted"
            assert "resumed from the checkpoint at step 100" in finished[0]["message"]
        else:
            assert len(attempts) == 1
        assert member_status(member)[3] == len(attempts)
    # Resuming continues the same random stream: the results are the uninterrupted ones.
    reference = _summaries(local_result.campaign)
    for name, summary in _summaries(campaign).items():
        expected = copy.deepcopy(reference[name])
        expected["messages"] = summary["messages"]
        assert summary == expected


def test_a_failing_member_is_reported_and_the_others_finish(inputs, tmp_path, capsys):
    broken = tmp_path / "broken.toml"
    broken.write_text('[C1]\ndistribution = "normal"\nmu = "a lot"\nunit = "kPa"\n')
    config = _campaign_file(
        tmp_path,
        [str(inputs / "narrow.toml"), "broken.toml"],
        likelihoods=("normal",),
        name="failing",
    )
    status = main(["campaign", str(config), "--workers", "2", "--no-progress"])
    assert status == 1
    err = capsys.readouterr().err
    assert "FAILED paper-table1.paper.broken.normal.s11" in err and str(broken) in err
    campaign = load_campaign(config)
    by_prior = {m.settings["prior"]: m for m in campaign.members}
    assert member_status(by_prior["narrow"])[0] in FINISHED
    state, message, _, attempts = member_status(by_prior["broken"])
    assert state == "failed" and "PriorError" in message and attempts == 1
    with open(campaign.out / "campaign.csv", newline="", encoding="utf-8") as fh:
        rows = {r["prior"]: r for r in csv.DictReader(fh)}
    assert rows["broken"]["status"] == "failed" and str(broken) in rows["broken"]["message"]
    assert rows["narrow"]["mu0_q50 [Pa]"] != ""
    assert "FAILED MEMBERS" in (campaign.out / "report" / "index.html").read_text(encoding="utf-8")
