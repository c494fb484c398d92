"""Campaigns: a grid of calibration runs on a process pool or a Dask cluster."""
