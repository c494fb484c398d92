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
