"""Campaigns: a grid of ordinary calibration runs, in parallel, resumable, compared.

A campaign file (TOML, see ``runs/campaign-priors.toml`` and
:mod:`~bayes_tactile.workflows.campaign.config`) declares a grid of runs; each
member is an ordinary run in its own directory (:mod:`.members`), executed on a
local process pool or a Dask cluster (:mod:`.execute`), and
the campaign writes a table, its state and a report (:mod:`.results`,
:mod:`.loo`, :mod:`.report`, :mod:`.runner`).

Each member's directory, ``<out>/members/<name>-<key>``, holds the files of
``bayes-tactile run`` (``chain.h5``, ``posterior.nc``, ``summary.json``,
``config.json``, ``config.toml``), the generated run file ``run.toml``
(``bayes-tactile run run.toml --out .`` repeats the member) and ``member.json``,
one entry per attempt. Running the campaign again skips members whose
``summary.json`` carries the same hashes, resumes interrupted ones from their
checkpoint and retries failed ones. A member that fails (also one whose worker
process is killed, or whose directory cannot be created) is recorded with its
error and the others carry on.
"""

from bayes_tactile.workflows.campaign.config import (
    Campaign,
    campaign_from_mapping,
    load_campaign,
    read_run_document,
)
from bayes_tactile.workflows.campaign.execute import (
    MemberTask,
    execute_member,
    local_pool,
    member_status,
    run_members,
)
from bayes_tactile.workflows.campaign.loo import member_loo
from bayes_tactile.workflows.campaign.members import (
    FINISHED,
    CampaignError,
    Member,
    build_member,
    finished_summary,
    input_sha256,
    member_key,
)
from bayes_tactile.workflows.campaign.report import write_campaign_report
from bayes_tactile.workflows.campaign.results import (
    campaign_table,
    compare_likelihoods,
    prior_sensitivity,
)
from bayes_tactile.workflows.campaign.runner import CampaignResult, run_campaign

__all__ = [
    "Campaign",
    "CampaignError",
    "CampaignResult",
    "FINISHED",
    "Member",
    "MemberTask",
    "build_member",
    "campaign_from_mapping",
    "campaign_table",
    "compare_likelihoods",
    "execute_member",
    "finished_summary",
    "input_sha256",
    "local_pool",
    "load_campaign",
    "member_key",
    "member_loo",
    "member_status",
    "prior_sensitivity",
    "read_run_document",
    "run_campaign",
    "run_members",
    "write_campaign_report",
]
