"""Simulation-based calibration (SBC) of the whole calibration pipeline.

Talts, Betancourt, Simpson, Vehtari & Gelman (2018), "Validating Bayesian inference
algorithms with simulation-based calibration", arXiv:1804.06788. For replicate
``n = 1..N``:

1. draw ``theta_n`` from the prior of the run file under test;
2. simulate a dataset at the configured displacements with the likelihood's noise
   model (:mod:`.simulate`);
3. fit it with the full pipeline, :func:`bayes_tactile.workflows.run.run` (MAP start, K
   ensembles, run until 50 tau, burn-in and thinning by tau, so ``posterior.nc``
   holds near-independent draws);
4. thin the draws further to ``L`` evenly spaced ones and record the rank of each
   true value among them, ``r = #{draws < truth}`` in ``0..L`` (ties, which
   continuous parameters do not have, broken at random; :mod:`.ranks`).

If the pipeline samples the posterior its model implies, every rank is uniform on
``0..L`` (:mod:`.uniformity`). The replicates run as campaign members, in
``<out>/replicates/`` (each an ordinary run plus ``data.csv`` and ``truth.json``);
the report folder holds ``ranks.csv``, ``sbc.json``, the figures, ``index.html`` and
``README.md`` (:mod:`.outputs`).
"""
