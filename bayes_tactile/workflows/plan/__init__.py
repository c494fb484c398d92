"""Bayesian experimental design: which readings to take next (``bayes-tactile plan``)."""
