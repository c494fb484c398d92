"""Simulation-based calibration of the whole pipeline."""
