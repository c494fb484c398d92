"""Measured data: the CSV format, its checks, and the datasets shipped with the package."""
