"""What the data determine: prior-to-posterior contraction and constrained directions."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import linalg

from bayes_tactile.physics import parameters

#: The material parameters of the eigen-analysis; q on the log scale (it is positive,
#: log-normal under the shipped priors, and only the product q * eps_r is seen, so
#: log q differs from log(q * eps_r) by a constant).
DIRECTION_PARAMETERS = parameters.MATERIAL

#: Contraction at or above which a quantity is said to be determined by the data.
DATA_DETERMINED = 0.9
#: Contraction below which a quantity is said to come from the prior.
PRIOR_DETERMINED = 0.1

Array = NDArray[np.float64]


def contraction(posterior_sd: float, prior_sd: float) -> float:
    """Return ``1 - var_post / var_prior``; NaN when either is not positive and finite."""
    if (
        not (np.isfinite(posterior_sd) and np.isfinite(prior_sd))
        or prior_sd <= 0
        or posterior_sd < 0
    ):
        return float("nan")
    return float(1.0 - (posterior_sd / prior_sd) ** 2)


def determined_by(value: float) -> str:
    """Plain words for a contraction: ``"the data"``, ``"the prior"`` or ``"both"``."""
    if not np.isfinite(value):
        return "not assessed"
    if value >= DATA_DETERMINED:
        return "the data"
    if value < PRIOR_DETERMINED:
        return "the prior"
    return "data and prior"


@dataclasses.dataclass(frozen=True)
class Directions:
    """Eigen-directions of the posterior covariance against the prior's."""

    names: tuple[str, ...]
    coordinates: tuple[str, ...]
    prior_mean: Array
    prior_sd: Array
    variance_ratio: Array
    vectors: Array

    @property
    def contraction(self) -> Array:
        """``1 - lambda`` of each direction, shape (k,)."""
        return 1.0 - self.variance_ratio

    def describe(self, j: int, min_weight: float = 0.1) -> str:
        """Direction ``j`` as a combination, e.g. ``"0.71 C1* \u2212 0.71 C2*"``."""
        a = self.vectors[:, j]
        terms = []
        for weight, coordinate in zip(a, self.coordinates, strict=True):
            if abs(weight) < min_weight:
                continue
            sign = "\u2212" if weight < 0 else "+"
            terms.append(f"{sign} {abs(weight):.2f} {coordinate}*")
        if not terms:
            return "(no component above the cut)"
        text = " ".join(terms)
        return text[2:] if text.startswith("+ ") else "\u2212" + text[2:]

    def name(self, j: int) -> str:
        """Name direction ``j`` physically when one pair of parameters dominates it."""
        a = self.vectors[:, j]
        index = {n: i for i, n in enumerate(self.names)}
        if "C1" in index and "C2" in index:
            i1, i2 = index["C1"], index["C2"]
            if a[i1] ** 2 + a[i2] ** 2 >= 0.9:
                return "C1 \u2212 C2 (mu0)" if a[i1] * a[i2] < 0 else "C1 + C2"
        if "q" in index and "gamma" in index:
            iq, ig = index["q"], index["gamma"]
            if a[iq] ** 2 + a[ig] ** 2 >= 0.9:
                return "log q and gamma (the capacitance curve)"
        return ""


def _columns(draws: Mapping[str, ArrayLike], names: Sequence[str], log: Sequence[str]) -> Array:
    columns = []
    for name in names:
        x = np.asarray(draws[name], dtype=float).ravel()
        if name in log:
            if np.any(x <= 0):
                raise ValueError(f"{name} must be positive for its log coordinate")
            x = np.log(x)
        columns.append(x)
    return np.column_stack(columns)


def constrained_directions(
    posterior: Mapping[str, ArrayLike],
    prior: Mapping[str, ArrayLike],
    names: Sequence[str] = DIRECTION_PARAMETERS,
    log: Sequence[str] = ("q",),
) -> Directions:
    """Directions the data constrain: ``Sigma_post a = lambda Sigma_prior a``."""
    names = tuple(names)
    post = _columns(posterior, names, log)
    pri = _columns(prior, names, log)
    mean, sd = pri.mean(axis=0), pri.std(axis=0, ddof=1)
    spread = np.ptp(post, axis=0) * np.ptp(pri, axis=0)
    flat = [n for n, width in zip(names, spread, strict=True) if not width > 0]
    if flat:
        raise ValueError(
            f"no spread in {flat}: the eigen-analysis needs parameters that are sampled"
        )
    z_post, z_prior = (post - mean) / sd, (pri - mean) / sd
    S_post = np.atleast_2d(np.cov(z_post, rowvar=False))
    S_prior = np.atleast_2d(np.cov(z_prior, rowvar=False))
    try:
        ratio, vectors = linalg.eigh(S_post, S_prior)
    except linalg.LinAlgError as err:
        raise ValueError(f"prior covariance of {list(names)} is singular ({err})") from None
    vectors = vectors / np.linalg.norm(vectors, axis=0)
    # Sign: the first sizeable component positive, so C1 - C2 reads as "C1* - C2*".
    first = np.argmax(np.abs(vectors) >= 0.1, axis=0)
    vectors = vectors * np.sign(vectors[first, np.arange(vectors.shape[1])])
    coordinates = tuple(f"log {n}" if n in log else n for n in names)
    return Directions(names, coordinates, mean, sd, ratio, vectors)
