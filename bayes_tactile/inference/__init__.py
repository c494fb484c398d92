"""Bayesian inference: priors, likelihood, log-posterior, sampler, autocorrelation, diagnostics.

The numerical layer: numpy, scipy and emcee/h5py only (no plotting, no CLI).
"""
