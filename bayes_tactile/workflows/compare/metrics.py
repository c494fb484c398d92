"""Sensor performance metrics of a design under posterior uncertainty (pure numpy).

For every posterior draw the calibration curve is parametric in U: the force
``F(U) = mu0 K(U)`` (eq. 10) and the capacitance decrease ``|dC|(U)`` (eq. 12).
The metrics are computed per draw, so their spread is the posterior's:

* sensitivity ``S(F) = d|dC|/dF = (d|dC|/dU) / (dF/dU)``, fF/N, at a low force;
* mean sensitivity over ``[F_a, F_b]``: ``(|dC|(F_b) - |dC|(F_a)) / (F_b - F_a)``
  (the exact average of S over the range);
* dynamic range: the force at which S has fallen to a fraction of its value at the
  low force (censored at the largest force in the domain when it never does);
* ``|dC|`` at a given force;
* force resolution ``sigma_C / S(F)`` at a stated capacitance-noise level.

Derivatives in U are analytic differences on a fine, geometric U grid; every draw
is interpolated onto force by monotone linear interpolation (F grows with U).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping

import numpy as np

from bayes_tactile.physics import model
from bayes_tactile.physics.design import U_OVER_H_MAX, SensorDesign

#: Every metric of :class:`DesignMetrics`: (title, factor from SI to the shown unit, unit).
METRIC_INFO = {
    "sensitivity_low": ("sensitivity dC/dF at low force", 1e15, "fF/N"),
    "sensitivity_mean": ("mean sensitivity over the range", 1e15, "fF/N"),
    "dynamic_range_force": (
        "dynamic range: force where\nsensitivity fell to the set fraction",
        1.0,
        "N",
    ),
    "dC_at_force": ("capacitance decrease C0 - C\nat the set force", 1e15, "fF"),
    "force_resolution": ("force resolution at the set\nforce and capacitance noise", 1e3, "mN"),
}


@dataclasses.dataclass(frozen=True)
class MetricSettings:
    """What to compute (forces in N, capacitance noise in F).

    The force of the initial sensitivity, the range ``(F_a, F_b)`` of the mean
    sensitivity, the fraction of S(low_force) that ends the dynamic range, the force
    of ``|dC|`` and the force resolution, the sd of a capacitance reading, and the
    grid points in U per draw.
    """

    low_force: float = 0.5
    force_range: tuple[float, float] = (0.5, 4.0)
    sensitivity_fraction: float = 0.5
    force_at: float = 2.0
    capacitance_noise: float = 0.05e-15
    U_points: int = 600

    def __post_init__(self) -> None:
        a, b = self.force_range
        checks = [
            (self.low_force > 0, f"low_force = {self.low_force!r} N must be positive"),
            (0 < a < b, f"force_range = {self.force_range!r} N must be increasing and positive"),
            (
                0 < self.sensitivity_fraction < 1,
                f"sensitivity_fraction = {self.sensitivity_fraction!r} must lie in (0, 1)",
            ),
            (self.force_at > 0, f"force_at = {self.force_at!r} N must be positive"),
            (
                self.capacitance_noise > 0,
                f"capacitance_noise = {self.capacitance_noise!r} F must be positive",
            ),
            (self.U_points >= 50, f"U_points = {self.U_points!r} must be >= 50"),
        ]
        for ok, message in checks:
            if not ok:
                raise ValueError(f"metrics.{message}")

    @property
    def F_max(self) -> float:
        """Largest force any metric needs, N."""
        return max(self.force_range[1], self.force_at, self.low_force)


def _U_grid(design: SensorDesign, n: int) -> np.ndarray:
    # Geometric spacing resolves the steep start; stop just inside the domain edge.
    return np.geomspace(1e-4 * design.H, 0.999 * U_OVER_H_MAX * design.H, n)


def curve_on_grid(draws: Mapping[str, np.ndarray], design: SensorDesign, n: int = 600):
    """Per-draw ``(U, F, |dC|)`` on a U grid spanning the model's domain.

    Returns
    -------
    U : ndarray, shape (nU,), metres
    F : ndarray, shape (ndraws, nU), newtons
    magnitude : ndarray, shape (ndraws, nU), farads
        ``C0 - C``, the capacitance decrease.
    """
    U = _U_grid(design, n)
    K = model.force_per_mu0(U, design)
    mu0 = np.asarray(draws["mu0"], dtype=float)[:, None]
    q_eps_r = np.asarray(draws["q"], dtype=float)[:, None] * design.eps_r
    gamma = np.asarray(draws["gamma"], dtype=float)[:, None]
    basis = model.capacitance_basis(U, design)
    return U, mu0 * K, -model.capacitance_from_basis(basis, q_eps_r, gamma)


def _interp_rows(x: np.ndarray, xp: np.ndarray, fp: np.ndarray) -> np.ndarray:
    """Row-wise ``np.interp`` of ``fp(xp)`` at ``x`` (each row of ``xp`` increases); NaN outside."""
    x = np.asarray(x, dtype=float)
    out = np.empty((xp.shape[0], x.size))
    for i in range(xp.shape[0]):
        out[i] = np.interp(x, xp[i], fp[i], left=np.nan, right=np.nan)
    return out


def force_range_check(F: np.ndarray, settings: MetricSettings, label: str) -> None:
    """Refuse forces beyond the model's domain or below F(0+) (ValueError naming both)."""
    F_lo = float(np.max(F[:, 0]))
    F_hi = float(np.min(F[:, -1]))
    if settings.F_max > F_hi:
        share = float(np.mean(F[:, -1] < settings.F_max))
        raise ValueError(
            f"design {label!r}: a force of {settings.F_max:g} N needs U beyond the model's domain "
            f"(U/H < {U_OVER_H_MAX:.4f}) for {share:.0%} of the posterior draws; the largest force "
            f"every draw reaches is {F_hi:.3g} N"
        )
    F_min = min(settings.low_force, settings.force_range[0], settings.force_at)
    if F_min < F_lo:
        raise ValueError(
            f"design {label!r}: the model's force does not reach below {F_lo:.3g} N as U -> 0 "
            f"(eq. 7's constant leaves F(0+) > 0); metrics asked at {F_min:g} N"
        )


@dataclasses.dataclass(frozen=True)
class DesignMetrics:
    """Per-draw metrics of one design (SI: F/N for sensitivities, N, F)."""

    label: str
    sensitivity_low: np.ndarray
    sensitivity_mean: np.ndarray
    dynamic_range_force: np.ndarray
    dynamic_range_censored: np.ndarray
    dC_at_force: np.ndarray
    force_resolution: np.ndarray

    def as_dict(self) -> dict[str, np.ndarray]:
        """The metric arrays by name, in the order of :data:`METRIC_INFO`."""
        return {name: getattr(self, name) for name in METRIC_INFO}


def design_metrics(
    draws: Mapping[str, np.ndarray],
    design: SensorDesign,
    settings: MetricSettings,
    label: str = "design",
) -> DesignMetrics:
    """Metrics of ``design`` for every draw (``mu0`` [Pa], ``q``, ``gamma``).

    ValueError when the forces leave the model's domain (:func:`force_range_check`).
    """
    U, F, mag = curve_on_grid(draws, design, settings.U_points)
    force_range_check(F, settings, label)
    # Sensitivity on the grid: centred differences in U, ratio of the two slopes.
    dmag = np.gradient(mag, U, axis=1)
    dF = np.gradient(F, U, axis=1)
    S = dmag / dF
    a, b = settings.force_range
    at = _interp_rows(np.array([settings.low_force, a, b, settings.force_at]), F, mag)
    S_at = _interp_rows(np.array([settings.low_force, settings.force_at]), F, S)
    S_low = S_at[:, 0]
    # Dynamic range: first grid force beyond low_force where S <= fraction * S_low.
    beyond = F > settings.low_force
    fallen = beyond & (S <= settings.sensitivity_fraction * S_low[:, None])
    has = fallen.any(axis=1)
    first = np.argmax(fallen, axis=1)
    rows = np.arange(F.shape[0])
    # Linear interpolation between the grid point before and the first one below.
    j = np.maximum(first, 1)
    target = settings.sensitivity_fraction * S_low
    s0, s1 = S[rows, j - 1], S[rows, j]
    f0, f1 = F[rows, j - 1], F[rows, j]
    t = np.clip((s0 - target) / np.where(s0 != s1, s0 - s1, 1.0), 0.0, 1.0)
    dyn = np.where(has, f0 + t * (f1 - f0), F[:, -1])
    return DesignMetrics(
        label=label,
        sensitivity_low=S_low,
        sensitivity_mean=(at[:, 2] - at[:, 1]) / (b - a),
        dynamic_range_force=dyn,
        dynamic_range_censored=~has,
        dC_at_force=at[:, 3],
        force_resolution=settings.capacitance_noise / S_at[:, 1],
    )
