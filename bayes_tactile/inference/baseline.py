"""Deterministic baseline: the paper's own least-squares fits (docs/paper.md §12)."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np

from bayes_tactile.data.measurements import DataError, Dataset
from bayes_tactile.physics import model
from bayes_tactile.physics.design import SensorDesign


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
    """Least squares of eq. 10 for mu0."""
    K = model.force_per_mu0(U, design)
    mu0 = float(K @ F / (K @ K))
    resid = F - mu0 * K
    dof = max(F.size - 1, 1)
    s2 = float(resid @ resid) / dof
    return mu0, float(np.sqrt(s2 / (K @ K))), float(np.sqrt(np.mean(resid**2)))


def fit_capacitance(
    U: np.ndarray, dC: np.ndarray, design: SensorDesign
) -> tuple[np.ndarray, np.ndarray, float]:
    """Non-linear least squares of eq. 12 for ``(q * eps_r, gamma)``."""
    plate, log_ratio = model.capacitance_basis(U, design)
    # Work in femtofarads so the problem is well scaled.
    y = dC * 1e15
    basis = plate * 1e15

    def residual_and_jacobian(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        shape = model.capacitance_from_basis((basis, log_ratio), 1.0, theta[1])
        jacobian = np.column_stack([shape, theta[0] * shape * log_ratio])
        return theta[0] * shape - y, jacobian

    # Starts: the log-linear fit, log(y/basis) = log p + gamma log_ratio (when every
    # ratio is positive), and the best gamma of a grid with p at its least-squares
    # value for that gamma (linear in p); the lower minimum wins. The grid keeps a
    # start of mixed-sign data out of the flat basin gamma -> -inf, p -> 0.
    starts = [_profile_start(basis, log_ratio, y)]
    ratio = y / basis
    if np.all(ratio > 0) and dC.size >= 2:
        slope, intercept = np.polyfit(log_ratio, np.log(ratio), 1)
        starts.insert(0, np.array([np.exp(intercept), slope]))
    fits = [levenberg_marquardt(residual_and_jacobian, start) for start in starts]
    x, resid, J = min(fits, key=lambda fit: float(fit[1] @ fit[1]))
    dof = max(dC.size - 2, 1)
    s2 = float(resid @ resid) / dof
    cov = s2 * np.linalg.pinv(J.T @ J)
    return x, np.sqrt(np.diag(cov)), float(np.sqrt(np.mean(resid**2))) * 1e-15


def _profile_start(basis: np.ndarray, log_ratio: np.ndarray, y: np.ndarray) -> np.ndarray:
    """``(p, gamma)`` minimising the sum of squares over a grid of gamma in [-10, 10]."""
    gammas = np.linspace(-10.0, 10.0, 201)
    shapes = model.capacitance_from_basis((basis, log_ratio), 1.0, gammas[:, None])  # (201, n)
    norms = np.einsum("gn,gn->g", shapes, shapes)
    p = np.divide(shapes @ y, norms, out=np.zeros_like(norms), where=norms > 0)
    rss = np.sum((p[:, None] * shapes - y) ** 2, axis=1)
    if not np.any(np.isfinite(rss)):
        return np.array([1.0, 0.0])
    best = int(np.nanargmin(np.where(np.isfinite(rss), rss, np.nan)))
    return np.array([p[best], gammas[best]])


def levenberg_marquardt(
    residual_and_jacobian: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]],
    start: np.ndarray,
    *,
    rtol: float = 1e-15,
    max_iterations: int = 500,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Minimise ``|r(x)|^2`` by Levenberg-Marquardt with Marquardt's diagonal scaling."""
    x = np.asarray(start, dtype=float).copy()
    r, J = residual_and_jacobian(x)
    cost = float(r @ r)
    damping = None
    # Marquardt's scale: the largest diagonal of J^T J seen so far (More 1978), so a
    # column that vanishes at one point (x[0] = 0) still gets a positive damping.
    scale = np.zeros(x.size)
    for _ in range(max_iterations):
        if cost == 0.0:
            break
        JTJ, gradient = J.T @ J, J.T @ r
        scale = np.maximum(scale, np.diag(JTJ))
        scale = np.where(scale > 0, scale, 1.0)
        damping = 1e-3 if damping is None else damping
        step = np.linalg.solve(JTJ + damping * np.diag(scale), -gradient)
        trial = x + step
        r_trial, J_trial = residual_and_jacobian(trial)
        cost_trial = float(r_trial @ r_trial)
        if np.isfinite(cost_trial) and cost_trial <= cost:
            small_step = bool(np.all(np.abs(step) <= rtol * (np.abs(x) + 1.0)))
            x, r, J, cost = trial, r_trial, J_trial, cost_trial
            damping = max(damping / 3.0, 1e-12)
            if small_step:
                break
        else:
            damping *= 4.0
            if damping > 1e16:
                break
    return x, r, J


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
