"""Campaigns: a grid of ordinary calibration runs, in parallel, resumable, compared.

A campaign file (TOML, see ``runs/campaign-priors.toml`` and :mod:`.config`)
declares a grid of runs; each member is an ordinary run in ``<out>/members/<name>-<key>``
holding the files of ``bayes-tactile run``, its run file ``run.toml``
(``bayes-tactile run run.toml --out .`` repeats it) and ``member.json``, one entry
per attempt. Members run on a local process pool or a Dask cluster (:mod:`.execute`);
running the campaign again skips finished members, resumes interrupted ones and
retries failed ones. The table, state and report: :mod:`.results`, :mod:`.report`,
:mod:`.runner`.
"""
