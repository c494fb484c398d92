"""Bayesian inference: priors, likelihood, log-posterior, sampler, autocorrelation, diagnostics."""
