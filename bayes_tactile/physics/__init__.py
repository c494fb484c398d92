"""The forward model: sensor geometry (design) and the paper's eqs. 1-14 (model).

Pure functions of arrays; imports numpy only.
"""
