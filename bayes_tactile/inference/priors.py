"""Prior distributions of the model parameters, read from declarative TOML files.

A prior file has one table per parameter and optional top-level ``title`` and
``description`` strings::

    title = "My prior"

    [C10]                      # or [C1]; C1 = 2 C10 (eq. 15)
    distribution = "normal"
    mu = 70.25                 # in the table's unit
    sigma = 14.05
    unit = "kPa"
    rationale = "why this distribution"
    source = "where the numbers come from"

    [q]
    fixed = 0.25               # shorthand for distribution = "fixed", value = 0.25
    unit = "1"

Inside, every distribution is on the canonical parameters in SI units:
``C1``, ``C2`` [Pa] (a ``[C10]`` or ``[C01]`` table becomes a distribution of
``C1 = 2 C10`` or ``C2 = -2 C01`` through :class:`Affine`, eq. 15 and docs/paper.md
§7), ``q``, ``gamma`` [-], and the noise parameters the likelihoods use:
``sigma_F`` [N], ``sigma_F_rel`` [-], ``nu_F`` [-], ``sigma_dC`` [F],
``sigma_dC_rel`` [-], ``nu_dC`` [-].

Positivity is checked on the support, not on a sample: a prior for ``q``, ``sigma_*``
or ``nu_*`` must have support in ``[0, inf)`` (uniform with ``lower >= 0``,
lognormal, halfnormal, truncnormal with ``lower >= 0``, or fixed ``> 0``), and the
value 0 itself gets ``-inf``. For ``nu_*`` put most of the mass above 1 (a Student-t
with ``nu < 1`` has no mean); this is advice, not enforced.

The joint prior is the product of the marginals restricted to the physical region
``mu0 = C1 - C2 > 0`` (the initial shear modulus, eq. 6) and to strictly positive
``q``, ``sigma_*`` and ``nu_*``. The force data constrain only ``C1 - C2`` and the
capacitance data constrain only ``q * eps_r`` and ``gamma`` (docs/paper.md §5
and §6), so ``C1`` and ``C2`` one by one are known only through this prior.

Nothing here evaluates text from a file: the distributions come from a fixed
registry, :data:`DISTRIBUTIONS`.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import math
import numbers
import os
import tomllib
from collections.abc import Iterable, Mapping
from pathlib import Path
from types import MappingProxyType
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import integrate, special, stats

__all__ = [
    "PriorError",
    "Distribution",
    "Uniform",
    "Normal",
    "LogNormal",
    "TruncNormal",
    "HalfNormal",
    "StudentT",
    "Fixed",
    "Affine",
    "affine",
    "DISTRIBUTIONS",
    "PARAMETERS",
    "REQUIRED",
    "NOISE_PARAMETERS",
    "POSITIVE_PARAMETERS",
    "ALIASES",
    "UNITS",
    "PRIORS_DIR",
    "SHIPPED_PRIORS",
    "MIN_CONSTRAINT_PROBABILITY",
    "PriorEntry",
    "Prior",
    "prior_from_mapping",
    "prior_from_toml",
    "load_prior",
]


class PriorError(ValueError):
    """A prior that cannot be used.

    The message names the file, the table or key, the bad value and what is allowed.
    """


# --------------------------------------------------------------------------------------
# Distributions
# --------------------------------------------------------------------------------------

_LOG_2PI = math.log(2.0 * math.pi)


def _real(kind: str, name: str, value: Any, *, allow_infinite: bool = False) -> float:
    """Coerce one distribution parameter to float, refusing bools, text and NaN."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise PriorError(f"{kind}: {name} = {value!r}: must be a real number")
    try:
        value = float(value)
    except OverflowError:
        raise PriorError(f"{kind}: {name} = {value!r}: too large for a float") from None
    if math.isnan(value) or (not allow_infinite and not math.isfinite(value)):
        raise PriorError(f"{kind}: {name} = {value!r}: must be a finite number")
    return value


def _as_float_array(x: ArrayLike) -> NDArray[np.float64]:
    return np.asarray(x, dtype=float)


def _scalar_or_array(out: NDArray[np.float64]) -> NDArray[np.float64] | np.float64:
    # A 0-d input gives a numpy scalar, as numpy's own ufuncs do.
    return out[()] if out.ndim == 0 else out


def _check_rng(rng: Any) -> None:
    if not isinstance(rng, np.random.Generator):
        raise TypeError(
            f"rng = {rng!r}: pass a numpy.random.Generator (numpy.random.default_rng(seed)); "
            "nothing here uses global random state"
        )


@dataclasses.dataclass(frozen=True)
class Distribution:
    """Base class of the registry: a frozen univariate distribution in SI units.

    Subclasses set the class attributes ``kind`` (the name in prior files),
    ``required`` and ``optional`` (parameter names) and ``scaled`` (the parameters
    that carry the physical unit and are converted to SI by the loader), and
    implement ``_logpdf``, ``_cdf``, ``_ppf``, ``_sample``, ``support``, ``mean``,
    ``var`` and ``to_scipy``.

    All methods are vectorised over float arrays of any shape.
    """

    kind: ClassVar[str] = ""
    required: ClassVar[tuple[str, ...]] = ()
    optional: ClassVar[tuple[str, ...]] = ()
    scaled: ClassVar[tuple[str, ...]] = ()

    def __post_init__(self) -> None:
        for name in self.required:
            object.__setattr__(self, name, _real(self.kind, name, getattr(self, name)))
        self._validate()

    def _validate(self) -> None:
        """Check relations between the parameters (subclasses)."""

    # -- to implement -------------------------------------------------------------
    @property
    def support(self) -> tuple[float, float]:
        """The closed interval ``(lo, hi)`` outside which the density is zero."""
        raise NotImplementedError

    @property
    def mean(self) -> float:
        """Expectation (NaN where it does not exist)."""
        raise NotImplementedError

    @property
    def var(self) -> float:
        """Variance (``inf`` where infinite, NaN where it does not exist)."""
        raise NotImplementedError

    def to_scipy(self) -> Any:
        """Return the same distribution as a frozen ``scipy.stats`` distribution."""
        raise NotImplementedError

    def _inside(self, x: NDArray[np.float64]) -> NDArray[np.bool_]:
        lo, hi = self.support
        return (x >= lo) & (x <= hi)

    def _logpdf(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        raise NotImplementedError

    def _cdf(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        raise NotImplementedError

    def _ppf(self, u: NDArray[np.float64]) -> NDArray[np.float64]:
        raise NotImplementedError

    def _sample(self, rng: np.random.Generator, size: Any) -> NDArray[np.float64]:
        raise NotImplementedError

    # -- public, shared -----------------------------------------------------------
    def logpdf(self, x: ArrayLike) -> NDArray[np.float64] | np.float64:
        """Log density at ``x``.

        Parameters
        ----------
        x : array_like of float, any shape, SI units

        Returns
        -------
        ndarray, same shape as ``x``
            ``-inf`` outside the support and for NaN or infinite input; never NaN,
            never raises for float input.
        """
        x = _as_float_array(x)
        flat = x.ravel()
        out = np.full(flat.shape, -np.inf)
        with np.errstate(all="ignore"):
            ok = np.isfinite(flat)
            ok[ok] = self._inside(flat[ok])
            if ok.any():
                out[ok] = self._logpdf(flat[ok])
            out[np.isnan(out)] = -np.inf
        return _scalar_or_array(out.reshape(x.shape))

    def pdf(self, x: ArrayLike) -> NDArray[np.float64] | np.float64:
        """Density at ``x``, ``exp(logpdf(x))``; zero where ``logpdf`` is ``-inf``."""
        return np.exp(self.logpdf(x))

    def cdf(self, x: ArrayLike) -> NDArray[np.float64] | np.float64:
        """Cumulative distribution function ``P(X <= x)``.

        Parameters
        ----------
        x : array_like of float, any shape, SI units

        Returns
        -------
        ndarray, same shape as ``x``
            In ``[0, 1]``; 0 at ``-inf``, 1 at ``+inf``, NaN for NaN input.
        """
        x = _as_float_array(x)
        flat = x.ravel()
        out = np.full(flat.shape, np.nan)
        with np.errstate(all="ignore"):
            lo, hi = self.support
            out[flat < lo] = 0.0
            out[flat >= hi] = 1.0
            mid = (flat >= lo) & (flat < hi)
            if mid.any():
                out[mid] = np.clip(self._cdf(flat[mid]), 0.0, 1.0)
        return _scalar_or_array(out.reshape(x.shape))

    def ppf(self, u: ArrayLike) -> NDArray[np.float64] | np.float64:
        """Quantile function, the inverse of :meth:`cdf`.

        Parameters
        ----------
        u : array_like of float, any shape, probabilities

        Returns
        -------
        ndarray, same shape as ``u``, SI units
            ``ppf(0)`` and ``ppf(1)`` are the ends of the support; NaN for ``u``
            outside ``[0, 1]`` or NaN.
        """
        u = _as_float_array(u)
        flat = u.ravel()
        out = np.full(flat.shape, np.nan)
        with np.errstate(all="ignore"):
            lo, hi = self.support
            out[flat == 0.0] = lo
            out[flat == 1.0] = hi
            mid = (flat > 0.0) & (flat < 1.0)
            if mid.any():
                out[mid] = np.clip(self._ppf(flat[mid]), lo, hi)
        return _scalar_or_array(out.reshape(u.shape))

    def sample(
        self, rng: np.random.Generator, size: int | tuple[int, ...] | None = None
    ) -> NDArray[np.float64] | np.float64:
        """Draw independent samples.

        Parameters
        ----------
        rng : numpy.random.Generator
        size : int or tuple of int, optional
            Output shape; ``None`` gives one value.

        Returns
        -------
        ndarray of shape ``size``, SI units
        """
        _check_rng(rng)
        with np.errstate(all="ignore"):
            out = np.asarray(self._sample(rng, size), dtype=float)
        return _scalar_or_array(out)

    @property
    def std(self) -> float:
        """Standard deviation, ``sqrt(var)``."""
        return math.sqrt(self.var) if self.var >= 0 else math.nan

    def parameters(self) -> dict[str, Any]:
        """Return the distribution's parameters as a plain dict (SI units)."""
        return dataclasses.asdict(self)

    def __str__(self) -> str:
        args = ", ".join(f"{k}={v:.6g}" for k, v in dataclasses.asdict(self).items())
        return f"{self.kind}({args})"


@dataclasses.dataclass(frozen=True)
class Uniform(Distribution):
    """Uniform on ``[lower, upper]``.

    Parameters
    ----------
    lower, upper : float, SI units
        Finite, ``lower < upper``.
    """

    lower: float
    upper: float
    kind: ClassVar[str] = "uniform"
    required: ClassVar[tuple[str, ...]] = ("lower", "upper")
    scaled: ClassVar[tuple[str, ...]] = ("lower", "upper")

    def _validate(self) -> None:
        if not self.lower < self.upper:
            raise PriorError(
                f"uniform: lower = {self.lower!r} >= upper = {self.upper!r}: need lower < upper"
            )
        if not math.isfinite(self.upper - self.lower):
            raise PriorError(
                f"uniform: upper - lower = {self.upper - self.lower!r} overflows: "
                "the width must be a finite number"
            )

    @property
    def width(self) -> float:
        """``upper - lower``."""
        return self.upper - self.lower

    @property
    def support(self) -> tuple[float, float]:
        """``(lower, upper)``."""
        return (self.lower, self.upper)

    @property
    def mean(self) -> float:
        """``(lower + upper) / 2``."""
        return self.lower + 0.5 * self.width

    @property
    def var(self) -> float:
        """``(upper - lower)^2 / 12``."""
        return self.width**2 / 12.0

    def to_scipy(self) -> Any:
        """``scipy.stats.uniform(loc=lower, scale=upper - lower)``."""
        return stats.uniform(loc=self.lower, scale=self.width)

    def _logpdf(self, x):
        return np.full(x.shape, -math.log(self.width)) + 0.0  # + 0.0: no -0.0 for width 1

    def _cdf(self, x):
        return (x - self.lower) / self.width

    def _ppf(self, u):
        return self.lower + u * self.width

    def _sample(self, rng, size):
        return rng.uniform(self.lower, self.upper, size)


@dataclasses.dataclass(frozen=True)
class Normal(Distribution):
    """Normal (Gaussian) with mean ``mu`` and standard deviation ``sigma``.

    Parameters
    ----------
    mu : float, SI units
    sigma : float, SI units, > 0
    """

    mu: float
    sigma: float
    kind: ClassVar[str] = "normal"
    required: ClassVar[tuple[str, ...]] = ("mu", "sigma")
    scaled: ClassVar[tuple[str, ...]] = ("mu", "sigma")

    def _validate(self) -> None:
        if not self.sigma > 0:
            raise PriorError(f"normal: sigma = {self.sigma!r}: must be > 0")

    @property
    def support(self) -> tuple[float, float]:
        """``(-inf, inf)``."""
        return (-math.inf, math.inf)

    @property
    def mean(self) -> float:
        """``mu``."""
        return self.mu

    @property
    def var(self) -> float:
        """``sigma^2``."""
        return self.sigma**2

    def to_scipy(self) -> Any:
        """``scipy.stats.norm(loc=mu, scale=sigma)``."""
        return stats.norm(loc=self.mu, scale=self.sigma)

    def _logpdf(self, x):
        z = (x - self.mu) / self.sigma
        return -0.5 * z * z - math.log(self.sigma) - 0.5 * _LOG_2PI

    def _cdf(self, x):
        return special.ndtr((x - self.mu) / self.sigma)

    def _ppf(self, u):
        return self.mu + self.sigma * special.ndtri(u)

    def _sample(self, rng, size):
        return rng.normal(self.mu, self.sigma, size)


@dataclasses.dataclass(frozen=True)
class LogNormal(Distribution):
    """Log-normal: ``log(X)`` is normal with mean ``log(median)`` and sd ``sigma``.

    Parameters
    ----------
    median : float, SI units, > 0
    sigma : float, dimensionless, > 0
        Standard deviation of ``log(X)``; it carries no unit and is not scaled.
    """

    median: float
    sigma: float
    kind: ClassVar[str] = "lognormal"
    required: ClassVar[tuple[str, ...]] = ("median", "sigma")
    scaled: ClassVar[tuple[str, ...]] = ("median",)

    def _validate(self) -> None:
        if not self.median > 0:
            raise PriorError(f"lognormal: median = {self.median!r}: must be > 0")
        if not self.sigma > 0:
            raise PriorError(f"lognormal: sigma = {self.sigma!r}: must be > 0")

    @property
    def support(self) -> tuple[float, float]:
        """``(0, inf)``; the density is zero at 0 itself."""
        return (0.0, math.inf)

    @property
    def mean(self) -> float:
        """``median * exp(sigma^2 / 2)``."""
        with np.errstate(all="ignore"):
            return float(self.median * np.exp(0.5 * self.sigma**2))

    @property
    def var(self) -> float:
        """``(exp(sigma^2) - 1) median^2 exp(sigma^2)``."""
        with np.errstate(all="ignore"):
            s2 = self.sigma**2
            return float(np.expm1(s2) * self.median**2 * np.exp(s2))

    def to_scipy(self) -> Any:
        """``scipy.stats.lognorm(sigma, scale=median)``."""
        return stats.lognorm(self.sigma, scale=self.median)

    def _inside(self, x):
        return x > 0.0

    def _logpdf(self, x):
        log_x = np.log(x)
        z = (log_x - math.log(self.median)) / self.sigma
        return -log_x - math.log(self.sigma) - 0.5 * _LOG_2PI - 0.5 * z * z

    def _cdf(self, x):
        return special.ndtr((np.log(x) - math.log(self.median)) / self.sigma)

    def _ppf(self, u):
        return self.median * np.exp(self.sigma * special.ndtri(u))

    def _sample(self, rng, size):
        return rng.lognormal(math.log(self.median), self.sigma, size)


@dataclasses.dataclass(frozen=True)
class TruncNormal(Distribution):
    """Normal ``(mu, sigma)`` truncated to ``[lower, upper]``.

    Parameters
    ----------
    mu : float, SI units
        Location of the untruncated normal.
    sigma : float, SI units, > 0
        Scale of the untruncated normal.
    lower, upper : float, SI units
        Truncation bounds, ``lower < upper``; either may be infinite (in a prior
        file, leave the key out), not NaN.
    """

    mu: float
    sigma: float
    lower: float = -math.inf
    upper: float = math.inf
    kind: ClassVar[str] = "truncnormal"
    required: ClassVar[tuple[str, ...]] = ("mu", "sigma")
    optional: ClassVar[tuple[str, ...]] = ("lower", "upper")
    scaled: ClassVar[tuple[str, ...]] = ("mu", "sigma", "lower", "upper")

    def _validate(self) -> None:
        for name in ("lower", "upper"):
            value = _real(self.kind, name, getattr(self, name), allow_infinite=True)
            object.__setattr__(self, name, value)
        if not self.sigma > 0:
            raise PriorError(f"truncnormal: sigma = {self.sigma!r}: must be > 0")
        if not self.lower < self.upper:
            raise PriorError(
                f"truncnormal: lower = {self.lower!r} >= upper = {self.upper!r}: need lower < upper"
            )
        with np.errstate(all="ignore"):
            if not np.isfinite(self._log_mass):
                raise PriorError(
                    f"truncnormal: [lower, upper] = [{self.lower!r}, {self.upper!r}] holds no "
                    f"representable probability of normal(mu={self.mu!r}, sigma={self.sigma!r})"
                )

    @property
    def _standard_bounds(self) -> tuple[float, float]:
        return ((self.lower - self.mu) / self.sigma, (self.upper - self.mu) / self.sigma)

    @functools.cached_property
    def _log_mass(self) -> float:
        # log(Phi(b) - Phi(a)), computed in the tail that keeps precision.
        a, b = self._standard_bounds
        if a > 0:
            a, b = -b, -a
        log_b, log_a = special.log_ndtr(b), special.log_ndtr(a)
        return float(log_b + np.log1p(-np.exp(log_a - log_b)))

    @functools.cached_property
    def _frozen(self) -> Any:
        a, b = self._standard_bounds
        return stats.truncnorm(a, b, loc=self.mu, scale=self.sigma)

    @property
    def support(self) -> tuple[float, float]:
        """``(lower, upper)``."""
        return (self.lower, self.upper)

    @property
    def mean(self) -> float:
        """Mean of the truncated normal."""
        return float(self._frozen.mean())

    @property
    def var(self) -> float:
        """Variance of the truncated normal."""
        return float(self._frozen.var())

    def to_scipy(self) -> Any:
        """``scipy.stats.truncnorm(a, b, loc=mu, scale=sigma)`` with standardised bounds."""
        a, b = self._standard_bounds
        return stats.truncnorm(a, b, loc=self.mu, scale=self.sigma)

    def _logpdf(self, x):
        z = (x - self.mu) / self.sigma
        return -0.5 * z * z - math.log(self.sigma) - 0.5 * _LOG_2PI - self._log_mass

    def _cdf(self, x):
        return self._frozen.cdf(x)

    def _ppf(self, u):
        return self._frozen.ppf(u)

    def _sample(self, rng, size):
        return self._frozen.rvs(size=size, random_state=rng)


@dataclasses.dataclass(frozen=True)
class HalfNormal(Distribution):
    """Half-normal on ``[0, inf)``: ``|Z| sigma`` with ``Z`` standard normal.

    Parameters
    ----------
    sigma : float, SI units, > 0
        Scale; the mean is ``sigma sqrt(2 / pi)``.
    """

    sigma: float
    kind: ClassVar[str] = "halfnormal"
    required: ClassVar[tuple[str, ...]] = ("sigma",)
    scaled: ClassVar[tuple[str, ...]] = ("sigma",)

    def _validate(self) -> None:
        if not self.sigma > 0:
            raise PriorError(f"halfnormal: sigma = {self.sigma!r}: must be > 0")

    @property
    def support(self) -> tuple[float, float]:
        """``(0, inf)``."""
        return (0.0, math.inf)

    @property
    def mean(self) -> float:
        """``sigma sqrt(2 / pi)``."""
        return self.sigma * math.sqrt(2.0 / math.pi)

    @property
    def var(self) -> float:
        """``sigma^2 (1 - 2 / pi)``."""
        return self.sigma**2 * (1.0 - 2.0 / math.pi)

    def to_scipy(self) -> Any:
        """``scipy.stats.halfnorm(scale=sigma)``."""
        return stats.halfnorm(scale=self.sigma)

    def _logpdf(self, x):
        z = x / self.sigma
        return 0.5 * math.log(2.0 / math.pi) - math.log(self.sigma) - 0.5 * z * z

    def _cdf(self, x):
        return special.erf(x / (self.sigma * math.sqrt(2.0)))

    def _ppf(self, u):
        return self.sigma * math.sqrt(2.0) * special.erfinv(u)

    def _sample(self, rng, size):
        return np.abs(rng.normal(0.0, self.sigma, size))


@dataclasses.dataclass(frozen=True)
class StudentT(Distribution):
    """Student's t with ``nu`` degrees of freedom, location ``mu`` and scale ``sigma``.

    Parameters
    ----------
    nu : float, dimensionless, > 0
        Degrees of freedom (not scaled by the unit).
    mu : float, SI units
    sigma : float, SI units, > 0
    """

    nu: float
    mu: float
    sigma: float
    kind: ClassVar[str] = "student_t"
    required: ClassVar[tuple[str, ...]] = ("nu", "mu", "sigma")
    scaled: ClassVar[tuple[str, ...]] = ("mu", "sigma")

    def _validate(self) -> None:
        if not self.nu > 0:
            raise PriorError(f"student_t: nu = {self.nu!r}: must be > 0")
        if not self.sigma > 0:
            raise PriorError(f"student_t: sigma = {self.sigma!r}: must be > 0")

    @functools.cached_property
    def _log_norm(self) -> float:
        nu = self.nu
        return float(
            special.gammaln(0.5 * (nu + 1.0))
            - special.gammaln(0.5 * nu)
            - 0.5 * math.log(nu * math.pi)
            - math.log(self.sigma)
        )

    @property
    def support(self) -> tuple[float, float]:
        """``(-inf, inf)``."""
        return (-math.inf, math.inf)

    @property
    def mean(self) -> float:
        """``mu`` for ``nu > 1``, else NaN."""
        return self.mu if self.nu > 1 else math.nan

    @property
    def var(self) -> float:
        """``sigma^2 nu / (nu - 2)`` for ``nu > 2``, ``inf`` for ``1 < nu <= 2``, else NaN."""
        if self.nu > 2:
            return self.sigma**2 * self.nu / (self.nu - 2.0)
        return math.inf if self.nu > 1 else math.nan

    def to_scipy(self) -> Any:
        """``scipy.stats.t(nu, loc=mu, scale=sigma)``."""
        return stats.t(self.nu, loc=self.mu, scale=self.sigma)

    def _logpdf(self, x):
        t = np.abs((x - self.mu) / self.sigma) / math.sqrt(self.nu)
        # log1p(t^2) without overflow of t^2 for huge |t|.
        log1p_t2 = np.where(t > 1e150, 2.0 * np.log(t), np.log1p(t * t))
        return self._log_norm - 0.5 * (self.nu + 1.0) * log1p_t2

    def _cdf(self, x):
        return special.stdtr(self.nu, (x - self.mu) / self.sigma)

    def _ppf(self, u):
        return self.mu + self.sigma * special.stdtrit(self.nu, u)

    def _sample(self, rng, size):
        return self.mu + self.sigma * rng.standard_t(self.nu, size)


@dataclasses.dataclass(frozen=True)
class Fixed(Distribution):
    """A point mass at ``value``: the parameter is not sampled.

    ``logpdf`` is the log probability *mass*: 0 at ``value``, ``-inf`` elsewhere.

    Parameters
    ----------
    value : float, SI units, finite
    """

    value: float
    kind: ClassVar[str] = "fixed"
    required: ClassVar[tuple[str, ...]] = ("value",)
    scaled: ClassVar[tuple[str, ...]] = ("value",)

    @property
    def support(self) -> tuple[float, float]:
        """``(value, value)``."""
        return (self.value, self.value)

    @property
    def mean(self) -> float:
        """``value``."""
        return self.value

    @property
    def var(self) -> float:
        """0."""
        return 0.0

    def to_scipy(self) -> None:
        """None: scipy.stats has no point-mass distribution."""
        return None

    def _logpdf(self, x):
        return np.zeros(x.shape)

    def cdf(self, x: ArrayLike) -> NDArray[np.float64] | np.float64:
        """Step function: 1 for ``x >= value``, 0 below, NaN for NaN."""
        x = _as_float_array(x)
        with np.errstate(all="ignore"):
            out = np.where(np.isnan(x), np.nan, np.where(x >= self.value, 1.0, 0.0))
        return _scalar_or_array(out)

    def ppf(self, u: ArrayLike) -> NDArray[np.float64] | np.float64:
        """``value`` for ``u`` in ``[0, 1]``, NaN otherwise."""
        u = _as_float_array(u)
        with np.errstate(all="ignore"):
            out = np.where((u >= 0.0) & (u <= 1.0), self.value, np.nan)
        return _scalar_or_array(out)

    def _sample(self, rng, size):
        return np.full(() if size is None else size, self.value)


class _AffineGen(stats.rv_continuous):
    """scipy.stats form of ``X = scale * Y`` for any non-zero scale (loc/scale cannot negate)."""

    def __init__(self, base: Any = None, factor: float = 1.0, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self._base = base
        self._factor = factor

    def _updated_ctor_param(self) -> dict[str, Any]:
        # rv_frozen rebuilds the generator from its constructor parameters.
        params = super()._updated_ctor_param()
        params.update(base=self._base, factor=self._factor)
        return params

    def _y(self, x):
        return np.asarray(x, dtype=float) / self._factor

    def _pdf(self, x):
        return self._base.pdf(self._y(x)) / abs(self._factor)

    def _logpdf(self, x):
        return self._base.logpdf(self._y(x)) - math.log(abs(self._factor))

    def _cdf(self, x):
        base = self._base
        return base.cdf(self._y(x)) if self._factor > 0 else base.sf(self._y(x))

    def _sf(self, x):
        base = self._base
        return base.sf(self._y(x)) if self._factor > 0 else base.cdf(self._y(x))

    def _ppf(self, u):
        base = self._base
        return self._factor * (base.ppf(u) if self._factor > 0 else base.isf(u))

    def _isf(self, u):
        base = self._base
        return self._factor * (base.isf(u) if self._factor > 0 else base.ppf(u))

    def _rvs(self, size=None, random_state=None):
        return self._factor * self._base.rvs(size=size, random_state=random_state)

    def _stats(self):
        return self._factor * self._base.mean(), self._factor**2 * self._base.var(), None, None


@dataclasses.dataclass(frozen=True)
class Affine(Distribution):
    """The distribution of ``X = scale * Y`` for a continuous ``Y`` and any non-zero scale.

    Used for the Mooney-Rivlin conventions of eq. 15: ``C1 = 2 C10`` (scale 2) and
    ``C2 = -2 C01`` (scale -2). For a negative scale the order reverses:
    ``cdf_X(x) = 1 - cdf_Y(x / scale)`` and ``ppf_X(u) = scale ppf_Y(1 - u)``;
    ``logpdf_X(x) = logpdf_Y(x / scale) - log|scale|``.

    Parameters
    ----------
    base : Distribution
        The distribution of ``Y`` (not :class:`Fixed`; use :func:`affine`).
    scale : float, non-zero, finite
    """

    base: Distribution
    scale: float
    kind: ClassVar[str] = "affine"

    def __post_init__(self) -> None:
        if not isinstance(self.base, Distribution) or isinstance(self.base, Fixed):
            raise PriorError(
                f"affine: base = {self.base!r}: must be a continuous registry distribution "
                "(use affine() for a fixed value)"
            )
        scale = _real(self.kind, "scale", self.scale)
        if scale == 0.0:
            raise PriorError("affine: scale = 0.0: must be non-zero")
        object.__setattr__(self, "scale", scale)

    @property
    def support(self) -> tuple[float, float]:
        """The base support mapped through ``x = scale * y`` and sorted."""
        lo, hi = self.base.support
        with np.errstate(all="ignore"):
            ends = sorted((self.scale * lo, self.scale * hi))
        return (float(ends[0]), float(ends[1]))

    @property
    def mean(self) -> float:
        """``scale * mean(Y)``."""
        return self.scale * self.base.mean

    @property
    def var(self) -> float:
        """``scale^2 * var(Y)``."""
        return self.scale**2 * self.base.var

    def to_scipy(self) -> Any:
        """Return a frozen scipy distribution of ``scale * Y``.

        For a positive scale this is the base's scipy family with ``loc`` and
        ``scale`` multiplied; for a negative one, a small ``rv_continuous``
        subclass that reflects the base.
        """
        frozen = self.base.to_scipy()
        if self.scale > 0:
            kwds = dict(frozen.kwds)
            kwds["loc"] = self.scale * kwds.get("loc", 0.0)
            kwds["scale"] = self.scale * kwds.get("scale", 1.0)
            return frozen.dist(*frozen.args, **kwds)
        lo, hi = self.support
        return _AffineGen(base=frozen, factor=self.scale, a=lo, b=hi, name="affine")()

    def logpdf(self, x: ArrayLike) -> NDArray[np.float64] | np.float64:
        """Log density ``logpdf_Y(x / scale) - log|scale|``; ``-inf`` never NaN."""
        x = _as_float_array(x)
        with np.errstate(all="ignore"):
            out = np.asarray(self.base.logpdf(x / self.scale), dtype=float)
            out = out - math.log(abs(self.scale))
            # x / scale can underflow onto the base's support edge (-5e-324 / 2 = -0.0).
            lo, hi = self.support
            outside = ~np.isfinite(x) | (x < lo) | (x > hi)
            out = np.where(np.isnan(out) | outside, -np.inf, out)
        return _scalar_or_array(out)

    def cdf(self, x: ArrayLike) -> NDArray[np.float64] | np.float64:
        """``cdf_Y(x / scale)``, or ``1 - cdf_Y(x / scale)`` for a negative scale."""
        x = _as_float_array(x)
        with np.errstate(all="ignore"):
            y = np.asarray(self.base.cdf(x / self.scale), dtype=float)
            out = y if self.scale > 0 else 1.0 - y
        return _scalar_or_array(np.asarray(out))

    def ppf(self, u: ArrayLike) -> NDArray[np.float64] | np.float64:
        """``scale ppf_Y(u)``, or ``scale ppf_Y(1 - u)`` for a negative scale."""
        u = _as_float_array(u)
        with np.errstate(all="ignore"):
            v = u if self.scale > 0 else 1.0 - u
            out = self.scale * np.asarray(self.base.ppf(v), dtype=float)
        return _scalar_or_array(np.asarray(out))

    def _sample(self, rng, size):
        return self.scale * np.asarray(self.base.sample(rng, size), dtype=float)

    def __str__(self) -> str:
        return f"{self.scale:g} * {self.base}"


def affine(base: Distribution, scale: float) -> Distribution:
    """Return the distribution of ``scale * Y``: :class:`Affine`, or :class:`Fixed` for fixed ``Y``.

    Raises
    ------
    PriorError
        For a zero or non-finite scale.
    """
    if isinstance(base, Fixed):
        scale = _real("affine", "scale", scale)
        if scale == 0.0:
            raise PriorError("affine: scale = 0.0: must be non-zero")
        return Fixed(scale * base.value)
    return Affine(base, scale)


#: The registry: name in a prior file -> distribution class. Nothing else can be built.
DISTRIBUTIONS: Mapping[str, type[Distribution]] = MappingProxyType(
    {
        cls.kind: cls
        for cls in (Uniform, Normal, LogNormal, TruncNormal, HalfNormal, StudentT, Fixed)
    }
)

# --------------------------------------------------------------------------------------
# Parameters, units, conventions
# --------------------------------------------------------------------------------------

#: Canonical parameter order (internal names, SI units).
PARAMETERS = (
    "C1",
    "C2",
    "q",
    "gamma",
    "sigma_F",
    "sigma_F_rel",
    "nu_F",
    "sigma_dC",
    "sigma_dC_rel",
    "nu_dC",
)
#: Parameters every prior must define (``C1`` may come as ``C10``, ``C2`` as ``C01``).
REQUIRED = ("C1", "C2", "q", "gamma")
#: Optional noise parameters; a likelihood asks for its own with :meth:`Prior.require`.
NOISE_PARAMETERS = PARAMETERS[4:]
#: Parameters that must be strictly positive: the prior's support may not reach below 0.
POSITIVE_PARAMETERS = ("q", *NOISE_PARAMETERS)
#: Alternative tables: name -> (canonical name, factor) with canonical = factor * name
#: (eq. 15: C1 = 2 C10, C2 = -2 C01; docs/paper.md §7).
ALIASES: Mapping[str, tuple[str, float]] = MappingProxyType(
    {"C10": ("C1", 2.0), "C01": ("C2", -2.0)}
)

_MODULUS = MappingProxyType({"Pa": 1.0, "kPa": 1e3, "MPa": 1e6})
_DIMENSIONLESS = MappingProxyType({"1": 1.0})
#: Allowed units per table and their factor to SI.
UNITS: Mapping[str, Mapping[str, float]] = MappingProxyType(
    {
        "C1": _MODULUS,
        "C2": _MODULUS,
        "C10": _MODULUS,
        "C01": _MODULUS,
        "q": _DIMENSIONLESS,
        "gamma": _DIMENSIONLESS,
        "sigma_F": MappingProxyType({"N": 1.0, "mN": 1e-3}),
        "sigma_F_rel": _DIMENSIONLESS,
        "nu_F": _DIMENSIONLESS,
        "sigma_dC": MappingProxyType({"F": 1.0, "pF": 1e-12, "fF": 1e-15}),
        "sigma_dC_rel": _DIMENSIONLESS,
        "nu_dC": _DIMENSIONLESS,
    }
)
_SI_UNIT = {
    "C1": "Pa",
    "C2": "Pa",
    "C10": "Pa",
    "C01": "Pa",
    "sigma_F": "N",
    "sigma_dC": "F",
}

_DESCRIPTION = {
    "C1": "Mooney-Rivlin constant C1 = 2 C10 (eq. 15)",
    "C2": "Mooney-Rivlin constant C2 = -2 C01 (eq. 15)",
    "q": "capacitance correction factor of eq. 12 (with the design's eps_r)",
    "gamma": "capacitance correction exponent of eq. 12",
    "sigma_F": "absolute force noise sd",
    "sigma_F_rel": "force noise sd relative to the predicted force",
    "nu_F": "degrees of freedom of a Student-t force likelihood",
    "sigma_dC": "absolute capacitance-change noise sd",
    "sigma_dC_rel": "capacitance-change noise sd relative to the prediction",
    "nu_dC": "degrees of freedom of a Student-t capacitance likelihood",
}

#: Below this prior probability of mu0 = C1 - C2 > 0 a prior is refused: sampling by
#: rejection would be hopeless, and such a prior contradicts the physics it encodes.
MIN_CONSTRAINT_PROBABILITY = 1e-4

#: Folder of the shipped prior files (the repository's ``priors/``).
PRIORS_DIR = Path(__file__).resolve().parents[2] / "priors"
#: Names accepted by :func:`load_prior` in place of a path.
SHIPPED_PRIORS = ("weakly-informative", "pdms-literature", "paper-fe")

_TOP_LEVEL = ("title", "description")
_TABLE_META = ("unit", "rationale", "source")
MAX_BYTES = 1_000_000


# --------------------------------------------------------------------------------------
# The joint prior
# --------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class PriorEntry:
    """One parameter table as written in the file, for reports.

    Attributes
    ----------
    name : str
        Canonical parameter (``C1``, ..., ``nu_dC``).
    table : str
        The table as written (``C10`` for a ``C1`` given through eq. 15).
    distribution : str
        Registry name.
    unit : str
        The table's unit.
    parameters_file : dict
        Distribution parameters as written, in ``unit``.
    parameters_si : dict
        The same parameters in SI units (still for ``table``).
    factor : float
        ``name = factor * table``: 1, or 2 for ``C10``, -2 for ``C01``.
    rationale, source : str
    """

    name: str
    table: str
    distribution: str
    unit: str
    parameters_file: Mapping[str, float]
    parameters_si: Mapping[str, float]
    factor: float = 1.0
    rationale: str = ""
    source: str = ""


@dataclasses.dataclass(frozen=True, eq=False)
class Prior:
    """The joint prior: independent marginals restricted to ``mu0 = C1 - C2 > 0``.

    Parameters
    ----------
    source : str
        Where the prior came from (a file path).
    parameters : mapping of str to Distribution
        Canonical name -> marginal in SI units, fixed parameters included.
    metadata : mapping of str to str, optional
        ``title`` and ``description`` from the file.
    entries : mapping of str to PriorEntry, optional
        Per parameter: the table as written, its unit, rationale and source.
    sha256 : str, optional
        Hash of the file's bytes.

    Raises
    ------
    PriorError
        On construction: an unknown or missing required parameter, a positive
        parameter whose prior reaches below zero, or ``P(C1 - C2 > 0)`` below
        :data:`MIN_CONSTRAINT_PROBABILITY`.

    Notes
    -----
    :meth:`log_prob` is not renormalised by :attr:`constraint_probability`, and
    :meth:`marginal` returns the marginal before the ``mu0 > 0`` restriction; the
    two agree with the restricted prior exactly when the probability is 1.
    """

    source: str
    parameters: Mapping[str, Distribution]
    metadata: Mapping[str, str] = dataclasses.field(default_factory=dict)
    entries: Mapping[str, PriorEntry] = dataclasses.field(default_factory=dict)
    sha256: str = ""

    def __post_init__(self) -> None:
        src = self.source
        unknown = sorted(set(self.parameters) - set(PARAMETERS))
        if unknown:
            raise PriorError(f"{src}: unknown parameter(s) {unknown}; allowed: {list(PARAMETERS)}")
        for name, dist in self.parameters.items():
            if not isinstance(dist, Distribution):
                raise PriorError(f"{src}: [{name}] = {dist!r}: not a registry distribution")
        for name in REQUIRED:
            if name not in self.parameters:
                alias = next((a for a, (c, _) in ALIASES.items() if c == name), None)
                table = f"[{name}] (or [{alias}])" if alias else f"[{name}]"
                raise PriorError(
                    f"{src}: missing required parameter table {table}; required: "
                    "C1 (or C10), C2 (or C01), q, gamma"
                )
        ordered = {n: self.parameters[n] for n in PARAMETERS if n in self.parameters}
        object.__setattr__(self, "parameters", MappingProxyType(ordered))
        object.__setattr__(self, "metadata", MappingProxyType(dict(self.metadata)))
        object.__setattr__(self, "entries", MappingProxyType(dict(self.entries)))
        for name in POSITIVE_PARAMETERS:
            if name in ordered:
                self._check_positive(name, ordered[name])
        p = self.constraint_probability
        if not p >= MIN_CONSTRAINT_PROBABILITY:
            c1, c2 = self._table("C1"), self._table("C2")
            raise PriorError(
                f"{src}: [{c1}] {ordered['C1']} and [{c2}] {ordered['C2']} give "
                f"P(mu0 = C1 - C2 > 0) = {p:.3g} < {MIN_CONSTRAINT_PROBABILITY:g}: the prior "
                "puts (almost) all its mass on a negative shear modulus; centre C1 above C2 "
                "(C10 + C01 > 0)"
            )

    def _table(self, name: str) -> str:
        entry = self.entries.get(name)
        return entry.table if entry is not None else name

    def _check_positive(self, name: str, dist: Distribution) -> None:
        table = self._table(name)
        if isinstance(dist, Fixed):
            if not dist.value > 0:
                raise PriorError(
                    f"{self.source}: [{table}] fixed = {dist.value!r}: {name} must be > 0"
                )
            return
        lo, _ = dist.support
        if not lo >= 0:
            raise PriorError(
                f"{self.source}: [{table}] distribution {dist} has support starting at {lo!r}, "
                f"which includes {name} <= 0; {name} must be positive: use uniform with "
                "lower >= 0, lognormal, halfnormal, truncnormal with lower >= 0, or fixed > 0"
            )

    # -- names ---------------------------------------------------------------------
    @property
    def names(self) -> tuple[str, ...]:
        """All parameters, fixed ones included, in canonical order."""
        return tuple(self.parameters)

    @property
    def free_names(self) -> tuple[str, ...]:
        """Parameters that are sampled (not fixed), in canonical order."""
        return tuple(n for n, d in self.parameters.items() if not isinstance(d, Fixed))

    @property
    def fixed_values(self) -> dict[str, float]:
        """``{name: value}`` of the fixed parameters, SI units."""
        return {n: d.value for n, d in self.parameters.items() if isinstance(d, Fixed)}

    def require(self, names: Iterable[str], source: str) -> None:
        """Check that the prior defines every parameter in ``names``.

        Parameters
        ----------
        names : iterable of str
            Canonical parameter names (for example ``("sigma_F", "nu_F")``).
        source : str
            Who needs them, for the message (for example ``"student-t force likelihood"``).

        Raises
        ------
        PriorError
            Naming the prior file and the missing parameter table(s).
        """
        names = tuple(names)
        unknown = [n for n in names if n not in PARAMETERS]
        if unknown:
            raise PriorError(
                f"{source}: asks for unknown parameter(s) {unknown}; allowed: {list(PARAMETERS)}"
            )
        missing = [n for n in names if n not in self.parameters]
        if missing:
            tables = ", ".join(f"[{n}]" for n in missing)
            first = missing[0]
            units = "/".join(UNITS[first])
            raise PriorError(
                f"{self.source}: {source} needs the parameter table(s) {tables}, which this "
                f"prior does not define; add for example [{first}] with distribution = "
                f'"halfnormal", sigma = ..., unit = "{units}" ({_DESCRIPTION[first]})'
            )

    # -- densities and draws -------------------------------------------------------
    @functools.cached_property
    def constraint_probability(self) -> float:
        """``P(C1 - C2 > 0)`` under the product of the two marginals.

        Computed as ``integral_0^1 (1 - cdf_C1(ppf_C2(u))) du`` by adaptive quadrature,
        a bounded monotone integrand on the unit interval. This is the acceptance
        rate of :meth:`sample`.
        """
        c1, c2 = self.parameters["C1"], self.parameters["C2"]
        with np.errstate(all="ignore"):
            if isinstance(c2, Fixed):
                return float(1.0 - c1.cdf(c2.value))
            if isinstance(c1, Fixed):
                return float(c2.cdf(c1.value))

            def integrand(u: float) -> float:
                return float(1.0 - c1.cdf(c2.ppf(u)))

            # full_output also keeps quad's accuracy warnings out of the caller's way.
            value = integrate.quad(
                integrand, 0.0, 1.0, limit=200, epsabs=1e-12, epsrel=1e-10, full_output=1
            )[0]
        return float(min(max(value, 0.0), 1.0)) if math.isfinite(value) else math.nan

    def _admissible(self, values: Mapping[str, NDArray[np.float64]]) -> NDArray[np.bool_]:
        with np.errstate(all="ignore"):
            shape = np.broadcast_shapes(*(np.shape(v) for v in values.values()))
            ok = np.ones(shape, dtype=bool)
            for value in values.values():
                ok &= np.isfinite(value)
            for name in POSITIVE_PARAMETERS:
                if name in values:
                    ok &= values[name] > 0
            merged = {**self.fixed_values, **values}
            if "C1" in merged and "C2" in merged:
                ok &= (np.asarray(merged["C1"]) - np.asarray(merged["C2"])) > 0
        return ok

    def log_prob(self, values: Mapping[str, ArrayLike]) -> NDArray[np.float64]:
        """Log prior density (up to the constant ``-log P(mu0 > 0)``).

        Parameters
        ----------
        values : mapping of str to array_like
            Canonical names to values in SI units; arrays broadcast together. Every
            parameter present contributes its marginal log density (a fixed one 0 at
            its value and ``-inf`` elsewhere); parameters left out contribute nothing.

        Returns
        -------
        ndarray, the broadcast shape of the values
            ``-inf`` where a value is outside its support, NaN or infinite, where a
            positive parameter is not > 0, or where ``mu0 = C1 - C2 <= 0`` (using a
            fixed ``C1`` or ``C2`` if the other is given); never NaN.

        Raises
        ------
        PriorError
            For a name this prior does not define, or values that do not broadcast.
        """
        unknown = sorted(set(values) - set(self.parameters))
        if unknown:
            raise PriorError(
                f"{self.source}: log_prob got parameter(s) {unknown} that this prior does not "
                f"define; it has {list(self.parameters)}"
            )
        arrays = {n: _as_float_array(values[n]) for n in self.parameters if n in values}
        try:
            shape = np.broadcast_shapes(*(a.shape for a in arrays.values()))
        except ValueError:
            shapes = {n: a.shape for n, a in arrays.items()}
            raise PriorError(
                f"{self.source}: log_prob values do not broadcast together: {shapes}"
            ) from None
        total = np.zeros(shape)
        with np.errstate(all="ignore"):
            for name, x in arrays.items():
                total = total + self.parameters[name].logpdf(x)
            total = np.where(self._admissible(arrays), total, -np.inf)
            total[np.isnan(total)] = -np.inf
        return total

    def sample(self, rng: np.random.Generator, n: int) -> dict[str, NDArray[np.float64]]:
        """Draw ``n`` independent samples from the restricted prior, by rejection.

        Parameters
        ----------
        rng : numpy.random.Generator
        n : int, >= 0

        Returns
        -------
        dict of str to ndarray, shape (n,), SI units
            Every parameter in canonical order; fixed ones as constant arrays.

        Raises
        ------
        PriorError
            If the acceptance turns out hopeless (below
            :data:`MIN_CONSTRAINT_PROBABILITY`).
        """
        _check_rng(rng)
        if isinstance(n, bool) or not isinstance(n, numbers.Integral) or n < 0:
            raise ValueError(f"n = {n!r}: must be a non-negative integer")
        n = int(n)
        free = self.free_names
        out = {name: np.empty(n) for name in free}
        filled = 0
        drawn = accepted = 0
        p = max(self.constraint_probability, MIN_CONSTRAINT_PROBABILITY)
        while filled < n:
            batch = min(int(math.ceil((n - filled) / p * 1.1)) + 16, 10_000_000)
            draws = {name: np.asarray(self.parameters[name].sample(rng, batch)) for name in free}
            keep = np.flatnonzero(self._admissible(draws))
            drawn += batch
            accepted += keep.size
            if drawn >= 10_000 and accepted < MIN_CONSTRAINT_PROBABILITY * drawn:
                raise PriorError(
                    f"{self.source}: rejection sampling accepted {accepted} of {drawn} draws "
                    f"(mu0 = C1 - C2 > 0 and positive q, sigma_*, nu_*): hopeless below "
                    f"{MIN_CONSTRAINT_PROBABILITY:g}"
                )
            keep = keep[: n - filled]
            for name in free:
                out[name][filled : filled + keep.size] = draws[name][keep]
            filled += keep.size
        fixed = self.fixed_values
        return {
            name: (out[name] if name in out else np.full(n, fixed[name])) for name in self.names
        }

    def marginal(self, name: str) -> Distribution:
        """Return one parameter's marginal before the ``mu0 > 0`` restriction, SI units.

        ``"C10"`` and ``"C01"`` are accepted too and give ``C1 / 2`` and ``-C2 / 2``.

        Raises
        ------
        PriorError
            For a parameter this prior does not define.
        """
        if name in ALIASES:
            canonical, factor = ALIASES[name]
            return affine(self.parameters[canonical], 1.0 / factor)
        if name not in self.parameters:
            raise PriorError(
                f"{self.source}: no parameter {name!r} in this prior; it has "
                f"{list(self.parameters)} (and C10, C01)"
            )
        return self.parameters[name]

    # -- reports -------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """Describe the prior for reports, JSON-ready.

        Returns
        -------
        dict
            ``source``, ``sha256``, ``title``, ``description``, ``constraint``,
            ``constraint_probability`` and ``parameters``: per canonical name the
            table as written, distribution, unit, parameters in the file's unit and in
            SI, the eq. 15 transform (if any), the SI mean, sd and support of the
            canonical marginal (``None`` for an infinite or undefined value), whether
            it is fixed, rationale and source.
        """

        def finite_or_none(value: float) -> float | None:
            value = float(value)
            return value if math.isfinite(value) else None

        parameters: dict[str, Any] = {}
        for name, dist in self.parameters.items():
            entry = self.entries.get(name)
            if entry is None:
                base = dist.base if isinstance(dist, Affine) else dist
                entry = PriorEntry(
                    name=name,
                    table=name,
                    distribution=base.kind,
                    unit=_SI_UNIT.get(name, "1"),
                    parameters_file=base.parameters() if not isinstance(dist, Affine) else {},
                    parameters_si=base.parameters() if not isinstance(dist, Affine) else {},
                )
            lo, hi = dist.support
            parameters[name] = {
                "name": name,
                "table": entry.table,
                "description": _DESCRIPTION[name],
                "fixed": isinstance(dist, Fixed),
                "distribution": entry.distribution,
                "unit": entry.unit,
                "si_unit": _SI_UNIT.get(name, "1"),
                "parameters": {k: finite_or_none(v) for k, v in entry.parameters_file.items()},
                "parameters_si": {k: finite_or_none(v) for k, v in entry.parameters_si.items()},
                "transform": (
                    None if entry.factor == 1.0 else f"{name} = {entry.factor:g} * {entry.table}"
                ),
                "marginal_si": str(dist),
                "mean_si": finite_or_none(dist.mean),
                "sd_si": finite_or_none(dist.std),
                "support_si": [finite_or_none(lo), finite_or_none(hi)],
                "rationale": entry.rationale,
                "source": entry.source,
            }
        return {
            "source": self.source,
            "sha256": self.sha256,
            "title": self.metadata.get("title", ""),
            "description": self.metadata.get("description", ""),
            "constraint": "mu0 = C1 - C2 > 0; q, sigma_*, nu_* > 0",
            "constraint_probability": self.constraint_probability,
            "free": list(self.free_names),
            "fixed": dict(self.fixed_values),
            "parameters": parameters,
        }


# --------------------------------------------------------------------------------------
# Reading files
# --------------------------------------------------------------------------------------


def _string(src: str, where: str, value: Any) -> str:
    if not isinstance(value, str):
        raise PriorError(f"{src}: {where} = {value!r}: must be a string")
    return value


def _entry_from_table(
    src: str, table: str, body: Mapping[str, Any]
) -> tuple[PriorEntry, Distribution]:
    """Validate one ``[table]`` and build its distribution in SI units (for ``table``)."""
    if "unit" not in body:
        raise PriorError(f"{src}: [{table}] has no unit; add unit = one of {list(UNITS[table])}")
    unit = _string(src, f"[{table}] unit", body["unit"])
    if unit not in UNITS[table]:
        raise PriorError(
            f"{src}: [{table}] unit = {unit!r}: unknown unit for {table}; allowed: "
            f"{list(UNITS[table])}"
        )
    factor_to_si = UNITS[table][unit]
    rationale = _string(src, f"[{table}] rationale", body.get("rationale", ""))
    source = _string(src, f"[{table}] source", body.get("source", ""))

    if "fixed" in body and "distribution" in body:
        raise PriorError(
            f"{src}: [{table}] has both fixed = ... and distribution = ...; give one of them"
        )
    if "fixed" in body:
        kind = "fixed"
        given = {"value": body["fixed"]}
        allowed_keys = {"fixed", *_TABLE_META}
    elif "distribution" in body:
        kind = _string(src, f"[{table}] distribution", body["distribution"])
        if kind not in DISTRIBUTIONS:
            raise PriorError(
                f"{src}: [{table}] distribution = {kind!r}: unknown distribution; allowed: "
                f"{list(DISTRIBUTIONS)}"
            )
        cls = DISTRIBUTIONS[kind]
        allowed_keys = {"distribution", *_TABLE_META, *cls.required, *cls.optional}
        given = {k: body[k] for k in (*cls.required, *cls.optional) if k in body}
    else:
        raise PriorError(
            f"{src}: [{table}] needs distribution = one of {list(DISTRIBUTIONS)}, or fixed = VALUE"
        )
    cls = DISTRIBUTIONS[kind]
    unknown = sorted(set(body) - allowed_keys)
    if unknown:
        raise PriorError(
            f"{src}: [{table}] unknown key(s) {unknown} for distribution {kind!r}; "
            f"allowed: {sorted(allowed_keys)}"
        )
    missing = [k for k in cls.required if k not in given]
    if missing:
        raise PriorError(
            f"{src}: [{table}] distribution {kind!r} needs {list(cls.required)}; missing: {missing}"
        )
    if cls.optional and not any(k in given for k in cls.optional):
        raise PriorError(
            f"{src}: [{table}] distribution {kind!r} needs at least one of "
            f"{list(cls.optional)} (an untruncated normal is distribution = 'normal')"
        )
    written: dict[str, float] = {}
    si: dict[str, float] = {}
    for key, value in given.items():
        shown = "fixed" if kind == "fixed" else key
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise PriorError(f"{src}: [{table}] {shown} = {value!r}: must be a number")
        try:
            value = float(value)
        except OverflowError:
            value = math.inf
        if not math.isfinite(value):
            raise PriorError(f"{src}: [{table}] {shown} = {given[key]!r}: must be a finite number")
        scaled = value * factor_to_si if key in cls.scaled else value
        if not math.isfinite(scaled):
            raise PriorError(f"{src}: [{table}] {shown} = {value!r} {unit} overflows in SI units")
        written[key] = value
        si[key] = scaled
    try:
        dist = cls(**si)
    except PriorError as err:
        raise PriorError(f"{src}: [{table}] {err}") from None
    canonical, factor = ALIASES.get(table, (table, 1.0))
    entry = PriorEntry(
        name=canonical,
        table=table,
        distribution=kind,
        unit=unit,
        parameters_file=MappingProxyType(written),
        parameters_si=MappingProxyType(si),
        factor=factor,
        rationale=rationale,
        source=source,
    )
    return entry, dist


def _build(document: Mapping[str, Any], *, source: str, sha256: str) -> Prior:
    src = source
    if not isinstance(document, Mapping):
        raise PriorError(f"{src}: a prior must be a table of parameter tables")
    tables = [*PARAMETERS, *ALIASES]
    metadata: dict[str, str] = {}
    for key, value in document.items():
        if key in _TOP_LEVEL:
            metadata[key] = _string(src, key, value)
        elif key in tables:
            if not isinstance(value, Mapping):
                raise PriorError(
                    f"{src}: {key} = {value!r}: {key} must be a table [{key}] with a "
                    "distribution (or fixed = VALUE) and a unit"
                )
        elif isinstance(value, Mapping):
            raise PriorError(f"{src}: unknown parameter table [{key}]; allowed: {tables}")
        else:
            raise PriorError(
                f"{src}: unknown top-level key {key!r}; allowed: {list(_TOP_LEVEL)} and the "
                f"parameter tables {tables}"
            )
    for alias, (canonical, factor) in ALIASES.items():
        if alias in document and canonical in document:
            raise PriorError(
                f"{src}: both [{canonical}] and [{alias}] are given; give one "
                f"({canonical} = {factor:g} {alias}, eq. 15)"
            )
    entries: dict[str, PriorEntry] = {}
    parameters: dict[str, Distribution] = {}
    for table in tables:
        if table not in document:
            continue
        entry, dist = _entry_from_table(src, table, document[table])
        entries[entry.name] = entry
        parameters[entry.name] = affine(dist, entry.factor) if entry.factor != 1.0 else dist
    return Prior(
        source=src, parameters=parameters, metadata=metadata, entries=entries, sha256=sha256
    )


def prior_from_mapping(document: Mapping[str, Any], *, source: str = "<mapping>") -> Prior:
    """Build a prior from a parsed TOML document (a dict of tables).

    Parameters
    ----------
    document : mapping
        As :func:`tomllib.loads` returns it.
    source : str
        Named in every error message.

    Raises
    ------
    PriorError
        As :func:`load_prior`.
    """
    try:
        canonical = json.dumps(document, sort_keys=True, default=str).encode()
    except (TypeError, ValueError):
        canonical = repr(document).encode()
    return _build(document, source=source, sha256=hashlib.sha256(canonical).hexdigest())


def prior_from_toml(text: str, *, source: str = "<string>") -> Prior:
    """Build a prior from TOML text; ``sha256`` is that of the UTF-8 bytes.

    Raises
    ------
    PriorError
        Invalid TOML, or anything :func:`load_prior` refuses.
    """
    return _from_text(text, source=source, sha256=hashlib.sha256(text.encode()).hexdigest())


def _from_text(text: str, *, source: str, sha256: str) -> Prior:
    try:
        document = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise PriorError(f"{source}: invalid TOML: {err}") from None
    return _build(document, source=source, sha256=sha256)


def load_prior(path_or_name: str | os.PathLike[str]) -> Prior:
    """Load a prior file, or a shipped prior by name.

    Parameters
    ----------
    path_or_name : str or path-like
        A path to a TOML file, or one of :data:`SHIPPED_PRIORS`
        (``"weakly-informative"``, ``"pdms-literature"``, ``"paper-fe"``), resolved to
        ``PRIORS_DIR / f"{name}.toml"``, the repository's ``priors/`` folder.

    Returns
    -------
    Prior

    Raises
    ------
    PriorError
        (a ``ValueError``) naming the file, the table or key, the bad value and what is
        allowed: missing file, invalid TOML, unknown top-level key, parameter, table key,
        distribution or unit, a missing distribution parameter or unit, a string where a
        number belongs, non-finite numbers, impossible bounds (``lower >= upper``,
        ``sigma <= 0``, ``nu <= 0``), both ``[C1]`` and ``[C10]`` (or ``[C2]`` and
        ``[C01]``), a missing required parameter, a positive parameter whose prior
        reaches ``<= 0``, or a prior with ``P(C1 - C2 > 0)`` below
        :data:`MIN_CONSTRAINT_PROBABILITY`.
    """
    if isinstance(path_or_name, str) and path_or_name in SHIPPED_PRIORS:
        path = PRIORS_DIR / f"{path_or_name}.toml"
    else:
        path = Path(path_or_name)
    try:
        size = path.stat().st_size
        if size > MAX_BYTES:
            raise PriorError(
                f"{path}: file is {size} bytes; prior files are limited to {MAX_BYTES}"
            )
        raw = path.read_bytes()
    except FileNotFoundError:
        raise PriorError(
            f"{path}: prior file not found; give a TOML file or one of the shipped priors "
            f"{list(SHIPPED_PRIORS)} (looked in {PRIORS_DIR})"
        ) from None
    except OSError as err:
        raise PriorError(f"{path}: cannot read prior file: {err.strerror or err}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as err:
        raise PriorError(f"{path}: not UTF-8 text ({err})") from None
    return _from_text(text, source=str(path), sha256=hashlib.sha256(raw).hexdigest())
