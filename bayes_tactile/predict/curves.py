"""Mean curves of the posterior draws: force and capacitance change against displacement.

Everything in :mod:`bayes_tactile.predict` is a pure function of arrays (numpy only;
no files, no plotting). Posterior draws are a
:class:`~bayes_tactile.inference.draws.Draws` (as ``Run.draws()`` gives them; a
mapping ``name -> ndarray, shape (ndraws,)`` in SI units is checked into one once,
at the function's door):

* ``mu0`` (Pa); if absent, ``C1 - C2`` or ``2 (C10 + C01)`` (eq. 15).
* ``q`` (dimensionless; multiplied by the design's ``eps_r``) or ``q_eps_r``; only
  the product enters eq. 12 (docs/paper.md §5).
* ``gamma`` (dimensionless).
* Noise, per observable ``X`` in ``("F", "dC")``: ``sigma_X`` (absolute) or
  ``sigma_X_rel`` (relative), and ``nu_X`` when the noise is Student-t.

The force is positive in compression and ``dC`` is ``C - C0`` in farads, negative
for this sensor. The force does not vanish as ``U -> 0`` (eq. 7: ``F(0+) = mu0
K(0+)``, about 0.195 N for the paper's sensor); smaller forces are outside the model.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bayes_tactile.inference.draws import Draws
from bayes_tactile.physics import model, paper
from bayes_tactile.physics.design import SensorDesign

__all__ = [
    "PAPER_PARAMETERS",
    "U_MIN_OVER_H",
    "check_rng",
    "check_U_max",
    "default_U_grid",
    "curves",
]

Array = NDArray[np.float64]

#: The paper's deterministic fit (mu0, q, gamma), from :mod:`bayes_tactile.physics.paper`.
PAPER_PARAMETERS: Mapping[str, float] = paper.PARAMETERS


#: Lower end of the displacement grids, as a fraction of H (the model is singular at 0).
U_MIN_OVER_H = 1e-6


def check_rng(rng: Any) -> np.random.Generator:
    """Return ``rng`` if it is a ``numpy.random.Generator``; raise ``TypeError`` otherwise."""
    if not isinstance(rng, np.random.Generator):
        raise TypeError(
            f"rng must be a numpy.random.Generator (numpy.random.default_rng(seed)), "
            f"got {type(rng).__name__}"
        )
    return rng


def default_U_grid(design: SensorDesign, U_max: float | None = None, n: int = 200) -> Array:
    """Displacement grid, metres, shape (n,): ``U_max / n`` to ``U_max`` (default ``0.5 H``)."""
    U_max = check_U_max(U_max, design)
    return np.linspace(U_max / n, U_max, n)


def check_U_max(U_max: float | None, design: SensorDesign) -> float:
    """Return ``U_max`` in metres (default ``0.5 H``), checked against the model's domain."""
    if U_max is None:
        return 0.5 * design.H
    model.check_displacement(U_max, design.H, name="U_max")
    return float(U_max)


def curves(
    draws: Mapping[str, ArrayLike], design: SensorDesign, U_grid: ArrayLike
) -> tuple[Array, Array]:
    """Mean force (N) and ``C - C0`` (F) of every draw, each (ndraws, nU) (eqs. 10, 12)."""
    U = np.asarray(U_grid, dtype=float)
    if U.ndim != 1:
        raise ValueError(f"U_grid has shape {U.shape}; expected (nU,)")
    K = model.force_per_mu0(U, design)
    basis = model.capacitance_basis(U, design)
    draws = Draws.of(draws)
    return draws.mu0[:, None] * K, model.capacitance_from_basis(
        basis, draws.q_eps_r(design)[:, None], draws.gamma[:, None]
    )
