"""The semi-analytical forward model of Kalayeh & Charalambides (2018), as pure numpy.

Finite flat-punch indentation of an incompressible Mooney-Rivlin layer (eqs. 1-10)
and a parallel-plate capacitance with the empirical correction q (U/D_e)^gamma
(eqs. 12-14). Every function broadcasts: a ``(walkers, 1)`` parameter array against
``(n,)`` displacements gives ``(walkers, n)``.

``U > 0`` is the indentation depth (compression), metres. :func:`contact_force` is
positive in compression (minus eq. 10, the x2-traction). :func:`capacitance_change`
is ``C - C0`` of eq. 12, negative for this sensor (docs/paper.md §4). Errata relied
on (docs/paper.md): eq. 13's sign (point 2) and ``mu`` meaning ``mu0`` in eq. 7 (point 11).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bayes_tactile.physics.design import U_OVER_H_MAX, SensorDesign
from bayes_tactile.physics.paper import ALPHA_COEFF, ALPHA_EXPONENT

#: Vacuum permittivity, F/m (CODATA 2018).
EPS_0 = 8.8541878128e-12

# Empirical constants of eq. 4 and eq. 7 (from the authors' ref. [50]).
_PI_0 = 1.4559
_ZETA = 0.2056
_XI = 2.6783

Array = NDArray[np.float64]


def in_domain(U: ArrayLike, H: float) -> NDArray[np.bool_]:
    """Where ``U`` (m) lies in the model's domain, ``0 < U/H < 0.8893`` and finite (eq. 4)."""
    ratio = np.asarray(U, dtype=float) / H
    with np.errstate(invalid="ignore"):
        return np.isfinite(ratio) & (ratio > 0.0) & (ratio < U_OVER_H_MAX)


def check_displacement(U: ArrayLike, H: float, name: str = "U") -> Array:
    """``U`` as a float array; ``ValueError`` naming the first value outside the domain."""
    U = np.asarray(U, dtype=float)
    ok = in_domain(U, H)
    if not np.all(ok):
        bad = float(U[~ok].flat[0]) if U.ndim else float(U)
        raise ValueError(
            f"{name} = {bad!r} m is outside the model's domain: need 0 < {name} < "
            f"{U_OVER_H_MAX:.4f} H = {U_OVER_H_MAX * H:.6g} m, finite "
            f"(eq. 4 needs alpha*H < pi/2)"
        )
    return U


def alpha(U: ArrayLike, H: float) -> Array:
    """Deformation parameter alpha, 1/m (eq. 4: alpha H = 1.6718 (U/H)^0.5313)."""
    return ALPHA_COEFF * (np.asarray(U, dtype=float) / H) ** ALPHA_EXPONENT / H


def f(x2: ArrayLike, alpha_: ArrayLike, H: float) -> Array:
    """Lateral stretch profile ``f = cos(alpha x2) + tan(alpha H) sin(alpha x2)`` (eq. 2).

    ``f(0) = 1`` at the bonded base and ``u1 = x1 (f - 1)`` (eq. 1a).
    """
    a = np.asarray(alpha_, dtype=float)
    x2 = np.asarray(x2, dtype=float)
    return np.cos(a * x2) + np.tan(a * H) * np.sin(a * x2)


def f_prime(x2: ArrayLike, alpha_: ArrayLike, H: float) -> Array:
    """Derivative df/dx2, 1/m (of eq. 2); zero at the free surface ``x2 = H``."""
    a = np.asarray(alpha_, dtype=float)
    x2 = np.asarray(x2, dtype=float)
    return a * (np.tan(a * H) * np.cos(a * x2) - np.sin(a * x2))


def g(x2: ArrayLike, alpha_: ArrayLike, H: float) -> Array:
    """Current height g(x2) of the material at reference height x2, metres (eq. 3).

    Eq. 3 as one logarithm, ``g = c/a log1p(2 t (1 + s) / (c (1 + s - c t)))`` with
    ``s = sin(aH)``, ``c = cos(aH)``, ``t = tan(a x2 / 2)``: identical to the printed
    difference of logarithms, exact as ``a -> 0``, and free of the cancellation of
    ``1 - s`` as ``aH -> pi/2``. Incompressibility gives ``f g' = 1`` (docs/paper.md §1).
    """
    a = np.asarray(alpha_, dtype=float)
    x2 = np.asarray(x2, dtype=float)
    s = np.sin(a * H)
    c = np.cos(a * H)
    t = np.tan(0.5 * a * x2)
    return c / a * np.log1p(2.0 * t * (1.0 + s) / (c * (1.0 + s - c * t)))


def u1(x1: ArrayLike, x2: ArrayLike, alpha_: ArrayLike, H: float) -> Array:
    """Lateral displacement u1(x1, x2) = x1 (f(x2) - 1), metres (eq. 1a)."""
    return np.asarray(x1, dtype=float) * (f(x2, alpha_, H) - 1.0)


def u2(x2: ArrayLike, alpha_: ArrayLike, H: float) -> Array:
    """Vertical displacement u2(x2) = g(x2) - x2, metres (eq. 1b); negative under load."""
    return g(x2, alpha_, H) - np.asarray(x2, dtype=float)


def stretch(alpha_: ArrayLike, H: float) -> Array:
    """Stretch ratio lambda = f(H) = 1 / cos(alpha H) of the top surface (text after eq. 10)."""
    return 1.0 / np.cos(np.asarray(alpha_, dtype=float) * H)


def L_eff(alpha_: ArrayLike, H: float, L_p: float) -> Array:
    """Effective contact half-length L_eff = cos(alpha H) L_p, metres (eq. 9)."""
    return np.cos(np.asarray(alpha_, dtype=float) * H) * L_p


def pi_over_mu0(U: ArrayLike, H: float, L_p: float) -> Array:
    """Hydrostatic constant Pi / mu0, dimensionless (eq. 7; its ``mu`` is ``mu0``).

    ``((zeta + L_p/H) exp(xi U/H) + (zeta - L_p/H) exp(-xi U/H)) Pi_0``.
    """
    r = np.asarray(U, dtype=float) / H
    lh = L_p / H
    return ((_ZETA + lh) * np.exp(_XI * r) + (_ZETA - lh) * np.exp(-_XI * r)) * _PI_0


def force_per_mu0(U: ArrayLike, design: SensorDesign) -> Array:
    """Contact force per unit shear modulus, F / mu0, m^2 (eq. 10 with its sign flipped).

    The force is linear in mu0 = C1 - C2 (docs/paper.md §6), so a likelihood computes
    this factor of the displacements and the geometry once. ``ValueError`` outside the
    model's domain.
    """
    U = check_displacement(U, design.H)
    a = alpha(U, design.H)
    lam = stretch(a, design.H)
    le = L_eff(a, design.H, design.L_p)
    bracket = a**2 * le**2 * lam**2 / 6.0 + 0.5 / lam**2 - pi_over_mu0(U, design.H, design.L_p)
    # Eq. 10 is the x2-traction resultant, negative in compression.
    return -2.0 * design.w_p * le * lam * bracket


def contact_force(U: ArrayLike, mu0: ArrayLike, design: SensorDesign) -> Array:
    """Contact force on the punch, newtons, positive in compression (eq. 10).

    ``U`` are punch displacements in metres, ``0 < U < 0.8893 H`` (else ``ValueError``);
    ``mu0 = C1 - C2`` in pascals broadcasts against them (``(walkers, 1)`` with ``(n,)``
    gives ``(walkers, n)``).
    """
    return np.asarray(mu0, dtype=float) * force_per_mu0(U, design)


def electrode_geometry(U: ArrayLike, design: SensorDesign) -> tuple[Array, Array]:
    """Current electrode thickness and gap ``(t_e, d_e)``, metres, shape of ``U`` (eqs. 13, 14).

    Eq. 13 is printed with the wrong sign (docs/paper.md §2); the physical reading
    ``t_e = g(S_b + T_e) - g(S_b)`` is used, so the electrode thins under load.
    Eq. 14 reduces to ``d_e = D_e f(S_b)``, so the gap widens. ``ValueError`` for a
    displacement outside the model's domain.
    """
    a = alpha(check_displacement(U, design.H), design.H)
    t_e = g(design.S_b + design.T_e, a, design.H) - g(design.S_b, a, design.H)
    # Eq. 14: d_e = D_e - u1(D_p/2, S_b) + u1(D_p/2 + D_e, S_b) = D_e f(S_b).
    d_e = design.D_e * f(design.S_b, a, design.H)
    return t_e, d_e


def _log_ratio(U: Array, D: float) -> Array:
    """``log(U / D)``; ``log(U) - log(D)`` where the quotient over- or underflows."""
    with np.errstate(over="ignore", under="ignore"):
        ratio = np.asarray(U, dtype=float) / D
    representable = np.isfinite(ratio) & (ratio > 0.0)
    if np.all(representable):
        return np.log(ratio)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(
            representable,
            np.log(np.where(representable, ratio, 1.0)),
            np.log(U) - np.log(D),
        )


def capacitance_basis(U: ArrayLike, design: SensorDesign) -> tuple[Array, Array]:
    """Data-only factors of eq. 12: ``(eps0 w_e (t_e/d_e - T_e/D_e), log(U/D_e))``.

    ``capacitance_change = q * eps_r * plate * exp(gamma * log_ratio)``; a likelihood
    computes the two factors once per dataset. ``plate`` (farads) is negative for this
    sensor. ``ValueError`` outside the model's domain.
    """
    t_e, d_e = electrode_geometry(U, design)
    plate = EPS_0 * design.w_e * (t_e / d_e - design.T_e / design.D_e)
    return plate, _log_ratio(np.asarray(U, dtype=float), design.D_e)


def capacitance_change(U: ArrayLike, q: ArrayLike, gamma: ArrayLike, design: SensorDesign) -> Array:
    """Capacitance change ``C - C0``, farads (eq. 12; negative for this sensor).

    ``dC = q eps_r eps0 w_e (t_e/d_e - T_e/D_e) (U/D_e)^gamma`` with ``eps_r`` from the
    design. ``U`` in metres, ``0 < U < 0.8893 H`` (else ``ValueError``); the
    dimensionless ``q`` and ``gamma`` broadcast against it.
    """
    q = np.asarray(q, dtype=float)
    return capacitance_from_basis(capacitance_basis(U, design), q * design.eps_r, gamma)


def capacitance_from_basis(
    basis: tuple[Array, Array],
    q_eps_r: ArrayLike,
    gamma: ArrayLike,
    *,
    out: Array | None = None,
    scratch: Array | None = None,
) -> Array:
    """Eq. 12 from its data-only factors: ``(q_eps_r * plate) * exp(gamma * log_ratio)``.

    The one place eq. 12 is composed. ``basis`` is what :func:`capacitance_basis`
    returns, shape (n,); ``q_eps_r`` (only the product enters, docs/paper.md §5) and
    ``gamma`` broadcast against it. ``out`` and ``scratch``, two distinct arrays of the
    result's shape, take the amplitude (the result) and ``(U/D_e)^gamma`` instead of
    fresh temporaries, with the same operations in the same order.
    """
    plate, log_ratio = basis
    q_eps_r = np.asarray(q_eps_r, dtype=float)
    gamma = np.asarray(gamma, dtype=float)
    if out is None or scratch is None:
        return q_eps_r * plate * np.exp(gamma * log_ratio)
    factor = np.multiply(q_eps_r, plate, out=out)
    growth = np.multiply(gamma, log_ratio, out=scratch)
    np.exp(growth, out=growth)
    return np.multiply(factor, growth, out=factor)
