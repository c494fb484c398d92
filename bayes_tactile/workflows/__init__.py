"""Workflows a user runs: a calibration run, its run directory, compare, campaign, SBC."""
