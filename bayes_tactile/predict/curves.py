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
* Noise, per observable ``X`` in ``("F", "dC")``: ``sigma_X`` (absolute, in the
  observable's SI unit) or ``sigma_X_rel`` (a fraction of the model value), and
  ``nu_X`` (Student-t degrees of freedom) when the noise is Student-t.


Sign conventions follow :mod:`bayes_tactile.physics.model`: the force is positive in
compression and ``dC`` is ``C - C0`` in farads, negative for this sensor.

The model's force does not vanish as ``U -> 0``: eq. 7's hydrostatic term leaves
``F(0+) = mu0 K(0+)`` with ``K(0+) = 2 w_p L_p (2 zeta Pi_0 - 1/2)``, about 0.195 N
for the paper's sensor. Forces below that are outside the model's range, and the
inverse predictions say so.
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


#: Lower end of the displacement grids, as a fraction of H: the model is singular
#: only at U = 0 itself, and the force and capacitance change there are within
#: 1e-4 relative of their U -> 0 limits.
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
    """Displacement grid for curves, metres, shape (n,): ``U_max / n`` to ``U_max``.

    Parameters
    ----------
    design : SensorDesign
    U_max : float, metres, optional
        Default ``0.5 H``, the range the paper plots (Fig. 11: U up to 500 um).
    n : int
    """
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
    """Mean force and capacitance-change curves of every draw (eqs. 10, 12).

    The data-only factors ``K = F / mu0`` and ``(plate, log_ratio)`` are computed
    once on the grid; the draws enter by broadcasting.

    Parameters
    ----------
    draws : mapping of str to ndarray, shape (ndraws,)
        ``mu0`` (Pa; or ``C1``, ``C2``), ``q`` or ``q_eps_r``, ``gamma``.
    design : SensorDesign
    U_grid : array_like, shape (nU,), metres
        Displacements, ``0 < U < 0.8893 H``.

    Returns
    -------
    F : ndarray, shape (ndraws, nU), newtons
        Contact force, positive in compression.
    dC : ndarray, shape (ndraws, nU), farads
        ``C - C0``, negative for this sensor.

    Raises
    ------
    ValueError
        A displacement outside the model's domain, or malformed draws.
    """
    U = np.asarray(U_grid, dtype=float)
    if U.ndim != 1:
        raise ValueError(f"U_grid has shape {U.shape}; expected (nU,)")
    K = model.force_per_mu0(U, design)
    basis = model.capacitance_basis(U, design)
    draws = Draws.of(draws)
    return draws.mu0[:, None] * K, model.capacitance_from_basis(
        basis, draws.q_eps_r(design)[:, None], draws.gamma[:, None]
    )
