"""Posterior draws as the predictions and checks read them.

A mapping ``name -> ndarray, shape (ndraws,)`` in SI units; the derived quantities
the forward model needs (``mu0``, ``q * eps_r``) are computed here, once.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bayes_tactile.physics.design import SensorDesign

__all__ = ["draw_vector", "n_draws", "mu0_draws", "q_eps_r_draws"]

Array = NDArray[np.float64]


def draw_vector(draws: Mapping[str, ArrayLike], name: str) -> Array:
    """``draws[name]`` as a finite float vector, shape (ndraws,), or an error naming it."""
    try:
        raw = draws[name]
    except KeyError:
        raise KeyError(f"posterior draws have no {name!r}; present: {sorted(draws)}") from None
    values = np.atleast_1d(np.asarray(raw, dtype=float))
    if values.ndim != 1:
        raise ValueError(f"draws[{name!r}] has shape {values.shape}; expected (ndraws,)")
    if values.size == 0:
        raise ValueError(f"draws[{name!r}] is empty")
    bad = np.flatnonzero(~np.isfinite(values))
    if bad.size:
        raise ValueError(f"draws[{name!r}][{bad[0]}] = {values[bad[0]]!r} is not finite")
    return values


def n_draws(draws: Mapping[str, ArrayLike]) -> int:
    """Return the number of draws, checking that every entry has the same length.

    Raises
    ------
    ValueError
        Entries of different lengths, naming two of them.
    """
    sizes = {name: np.atleast_1d(np.asarray(value)).shape[0] for name, value in draws.items()}
    if not sizes:
        raise ValueError("posterior draws are empty")
    distinct = sorted(set(sizes.values()))
    if len(distinct) > 1:
        a = next(k for k, v in sizes.items() if v == distinct[0])
        b = next(k for k, v in sizes.items() if v == distinct[-1])
        raise ValueError(
            f"posterior draws differ in length: {a!r} has {distinct[0]}, {b!r} has {distinct[-1]}"
        )
    return distinct[0]


def mu0_draws(draws: Mapping[str, ArrayLike]) -> Array:
    """Return the initial shear modulus ``mu0 = C1 - C2 = 2 (C10 + C01)``, Pa (eq. 15).

    Taken from ``mu0``, else from ``C1`` and ``C2``, else from ``C10`` and ``C01``.
    """
    if "mu0" in draws:
        return draw_vector(draws, "mu0")
    if "C1" in draws and "C2" in draws:
        return draw_vector(draws, "C1") - draw_vector(draws, "C2")
    if "C10" in draws and "C01" in draws:
        return 2.0 * (draw_vector(draws, "C10") + draw_vector(draws, "C01"))
    raise KeyError(
        "posterior draws need 'mu0', or 'C1' and 'C2', or 'C10' and 'C01'; "
        f"present: {sorted(draws)}"
    )


def q_eps_r_draws(draws: Mapping[str, ArrayLike], design: SensorDesign) -> Array:
    """Return the identifiable product ``q * eps_r``, shape (ndraws,) (eq. 12; docs/paper.md §5).

    Taken from ``q_eps_r``, else ``q * design.eps_r``.

    Raises
    ------
    ValueError
        If both ``q`` and ``q_eps_r`` are given and disagree with ``design.eps_r``.
    """
    if "q_eps_r" in draws:
        product = draw_vector(draws, "q_eps_r")
        if "q" in draws and not np.allclose(
            draw_vector(draws, "q") * design.eps_r, product, rtol=1e-9, atol=0.0
        ):
            raise ValueError(
                f"draws 'q' and 'q_eps_r' disagree with the design's eps_r = {design.eps_r:g}"
            )
        return product
    if "q" in draws:
        return draw_vector(draws, "q") * design.eps_r
    raise KeyError(f"posterior draws need 'q' or 'q_eps_r'; present: {sorted(draws)}")
