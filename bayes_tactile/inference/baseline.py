"""Deterministic baseline: the paper's own least-squares fits (docs/paper.md §12).

* mu0 from the force data: eq. 10 is linear in mu0, so the least-squares estimate
  is closed-form, ``mu0 = sum(K F) / sum(K^2)`` with ``K = F/mu0`` from the model.
* ``q * eps_r`` and gamma from the capacitance data: non-linear least squares of
  eq. 12 (the product is all the data can determine, docs/paper.md §5).

Standard errors are the usual ``s^2 (J^T J)^-1`` with ``s^2 = RSS / (n - p)``.
A Bayesian posterior with flat priors and Gaussian noise has its mode here.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy import optimize

from bayes_tactile.data.dataset import DataError, Dataset
from bayes_tactile.physics import model
from bayes_tactile.physics.design import SensorDesign

__all__ = ["BaselineFit", "fit_force", "fit_capacitance", "fit_baseline"]


@dataclasses.dataclass(frozen=True)
class BaselineFit:
    """Least-squares estimates and their standard errors (SI units)."""

    mu0_Pa: float
    mu0_Pa_se: float
    q_eps_r: float
    q_eps_r_se: float
    gamma: float
    gamma_se: float
    q: float
    q_se: float
    eps_r: float
    force_rms_N: float
    capacitance_rms_F: float
    n_force: int
    n_capacitance: int

    def to_dict(self) -> dict[str, float | int]:
        """Plain dict for JSON output."""
        return dataclasses.asdict(self)


def fit_force(U: np.ndarray, F: np.ndarray, design: SensorDesign) -> tuple[float, float, float]:
    """Least squares of eq. 10 for mu0.

    Parameters
    ----------
    U : ndarray, shape (n,), metres
    F : ndarray, shape (n,), newtons (compression positive)
    design : SensorDesign

    Returns
    -------
    mu0, se, rms : float
        Estimate (Pa), its standard error (Pa) and the residual rms (N).
    """
    K = model.force_per_mu0(U, design)
    mu0 = float(K @ F / (K @ K))
    resid = F - mu0 * K
    dof = max(F.size - 1, 1)
    s2 = float(resid @ resid) / dof
    return mu0, float(np.sqrt(s2 / (K @ K))), float(np.sqrt(np.mean(resid**2)))


def fit_capacitance(
    U: np.ndarray, dC: np.ndarray, design: SensorDesign
) -> tuple[np.ndarray, np.ndarray, float]:
    """Non-linear least squares of eq. 12 for ``(q * eps_r, gamma)``.

    Parameters
    ----------
    U : ndarray, shape (n,), metres
    dC : ndarray, shape (n,), farads, ``C - C0``
    design : SensorDesign

    Returns
    -------
    estimate, se : ndarray, shape (2,)
        ``(q * eps_r, gamma)`` and standard errors.
    rms : float
        Residual rms, farads.
    """
    plate, log_ratio = model.capacitance_basis(U, design)
    # Work in femtofarads so the problem is well scaled.
    y = dC * 1e15
    basis = plate * 1e15

    def residual(theta: np.ndarray) -> np.ndarray:
        return theta[0] * basis * np.exp(theta[1] * log_ratio) - y

    # Start from the log-linear fit, log(y/basis) = log p + gamma log_ratio.
    ratio = y / basis
    if np.all(ratio > 0) and dC.size >= 2:
        slope, intercept = np.polyfit(log_ratio, np.log(ratio), 1)
        start = np.array([np.exp(intercept), slope])
    else:
        start = np.array([1.0, 0.0])
    result = optimize.least_squares(
        residual, start, method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15
    )
    J = result.jac
    resid = result.fun
    dof = max(dC.size - 2, 1)
    s2 = float(resid @ resid) / dof
    cov = s2 * np.linalg.pinv(J.T @ J)
    return result.x, np.sqrt(np.diag(cov)), float(np.sqrt(np.mean(resid**2))) * 1e-15


def fit_baseline(dataset: Dataset, design: SensorDesign) -> BaselineFit:
    """Both fits on every point of ``dataset`` (nothing is dropped).

    Raises
    ------
    DataError
        If the dataset lacks force or capacitance data.
    ValueError
        A displacement outside the model's domain.
    """
    if dataset.F is None or dataset.dC is None:
        raise DataError(
            f"{dataset.source}: the baseline needs both F and dC columns, "
            f"found {dataset.observables()}"
        )
    mu0, mu0_se, f_rms = fit_force(dataset.U, dataset.F, design)
    (p, gamma), (p_se, gamma_se), c_rms = fit_capacitance(dataset.U, dataset.dC, design)
    return BaselineFit(
        mu0_Pa=mu0,
        mu0_Pa_se=mu0_se,
        q_eps_r=float(p),
        q_eps_r_se=float(p_se),
        gamma=float(gamma),
        gamma_se=float(gamma_se),
        q=float(p) / design.eps_r,
        q_se=float(p_se) / design.eps_r,
        eps_r=design.eps_r,
        force_rms_N=f_rms,
        capacitance_rms_F=c_rms,
        n_force=int(dataset.F.size),
        n_capacitance=int(dataset.dC.size),
    )
