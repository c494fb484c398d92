"""The distribution families of prior files: one log density per family.

Every family is a frozen dataclass in SI units with a single log density,
:meth:`Distribution.log_density`, a static function vectorised over an array of
values (and over arrays of its constants). The per-draw API (:meth:`Distribution.logpdf`) and
the compiled column evaluator of :mod:`bayes_tactile.inference.priors.compiled` both
call it, so they agree bit for bit. The four quadratic families (normal, truncated
normal, half-normal, log-normal) are one sequence of operations with their own
constants, :func:`quadratic_log_density`, which the compiled prior also calls on all
their rows at once. Nothing here evaluates text from a file: a prior
file can name only the families of :data:`DISTRIBUTIONS`.

Size: longer than the project's ~600 lines on purpose: the base class and the eight
families (with :class:`Affine`, the eq. 15 change of variables) are one registry,
and each family keeps its density, moments and scipy form side by side.

Import cost: ``scipy.stats`` (about half a second) is imported only by
:meth:`Distribution.to_scipy` and what needs it (the truncated normal's ``cdf``,
``ppf``, moments and draws). The ``cdf`` and ``ppf`` of the other families are the
``scipy.special`` expressions that scipy 1.17's ``rv_continuous.cdf``/``ppf``
evaluate (standardise with ``loc``/``scale``, the family's ``_cdf``/``_ppf``,
``* scale + loc``), so they give scipy's numbers bit for bit
(tests/test_priors.py). ``scipy.special`` too is imported only inside the methods
that call it (any scipy submodule costs 0.1-0.3 s of imports): the densities and
draws are numpy and ``math``, so a run whose ``C1`` and ``C2`` priors are normal (the
probability of ``mu0 > 0`` then has a closed form) and whose other priors are normal,
log-normal or half-normal imports no scipy.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import numbers
from collections.abc import Mapping, Sequence
from types import MappingProxyType
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

# No scipy here: the methods that need scipy.special import it (see "Import cost" above).
from bayes_tactile.io.errors import UserError

__all__ = [
    "PriorError",
    "HALF_LOG_2PI",
    "quadratic_log_density",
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
    "check_rng",
]


class PriorError(UserError, ValueError):
    """A prior that cannot be used.

    The message names the file, the table or key, the bad value and what is allowed.
    """


#: ``log(2 pi) / 2``, the normal density's constant.
HALF_LOG_2PI = 0.5 * math.log(2.0 * math.pi)


def quadratic_log_density(
    x: ArrayLike,
    c: ArrayLike,
    sigma: ArrayLike,
    a: ArrayLike,
    b: ArrayLike,
    *,
    log: bool | Sequence[slice] = False,
    log_mass: ArrayLike | None = None,
) -> NDArray[np.float64]:
    """The log density of the four quadratic families: the one sequence of operations.

    With ``g = log x`` (the LogNormal form) or ``g = x``, ``z = (g - c) / sigma`` and
    ``h = (z * -0.5) * z``, the value is ``(h - a) - b`` for ``g = x`` and
    ``(((-g) - a) - b) + h`` for ``g = log x``, then ``- log_mass`` if given. The
    families pass their constants:

    * ``Normal``: ``c = mu``, ``a = log sigma``, ``b = HALF_LOG_2PI``;
    * ``TruncNormal``: the same and its ``log_mass``;
    * ``HalfNormal``: ``c = 0``, ``a = -log_norm``, ``b = 0`` (``x - 0.0``,
      ``v - 0.0`` and ``h - (-log_norm) = log_norm + h`` are exact, signed zeros
      included);
    * ``LogNormal``: ``c = log median``, ``a = log sigma``, ``b = HALF_LOG_2PI``,
      ``log=True``.

    The compiled prior (:mod:`bayes_tactile.inference.priors.compiled`) passes the
    constants of all its quadratic marginals as the rows of ``(ndim, walkers)``
    arrays, its LogNormal rows as slices and a ``log_mass`` that is 0 off the
    TruncNormal rows (``v - 0.0`` is ``v``), so it evaluates each marginal with the
    operations of the family's own ``log_density`` and agrees with it bit for bit.

    Parameters
    ----------
    x : ndarray of float, any shape, SI units
        Values inside the support (elsewhere the result has no meaning).
    c, sigma, a, b : float or ndarray
        Constants that broadcast to the shape of ``x - c`` (scalars, ``(k, 1)``
        columns for a ``(k, walkers)`` block, or arrays of ``x``'s shape): the
        intermediate arrays are updated in place.
    log : bool or sequence of slice
        Whether ``g = log x`` (True: everywhere), or the runs of rows (slices of
        axis 0) where it is; with slices, ``c`` is an array of ``x``'s shape.
    log_mass : float or ndarray, optional
        Subtracted last (the truncated normal's ``log P(lower <= X <= upper)``).

    Returns
    -------
    ndarray, the shape of ``x - c``
        A numpy scalar for a 0-d ``x``, as numpy's ufuncs give.

    Notes
    -----
    ``h`` is ``-w`` for ``w = (z * 0.5) * z`` and ``v + h`` is ``v - w``, exactly
    (rounding is symmetric in sign); written with ``h`` a NaN keeps its sign bit, as
    in ``-0.5 * z * z``.
    """
    if type(x) is not np.ndarray or not x.ndim:
        x = np.asarray(x)
        if not x.ndim:  # a ufunc of 0-d arrays returns a scalar, which out= cannot take
            one = quadratic_log_density(x.reshape(1), c, sigma, a, b, log=log, log_mass=log_mass)
            return one[0]
    runs: Sequence[Any] = (...,) if log is True else (log or ())
    # The third positional argument of a ufunc is out= (a keyword costs ~25 ns a call).
    z = np.subtract(x, c)
    logs = []
    for rows in runs:
        g = np.log(x[rows])
        # A scalar c is the same on every row.
        np.subtract(g, c[rows] if type(c) is np.ndarray else c, z[rows])
        logs.append(g)
    np.divide(z, sigma, z)
    h = np.multiply(z, -0.5)
    np.multiply(h, z, h)
    # p starts as h, or -g on the LogNormal rows (which add h last: a copy keeps it).
    p = h.copy() if runs else h
    for rows, g in zip(runs, logs, strict=True):
        np.negative(g, p[rows])
    np.subtract(p, a, p)
    np.subtract(p, b, p)
    for rows in runs:
        np.add(p[rows], h[rows], p[rows])
    if log_mass is not None:
        np.subtract(p, log_mass, p)
    return p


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


def check_rng(rng: Any) -> None:
    """Refuse anything but a ``numpy.random.Generator`` (no global random state)."""
    if not isinstance(rng, np.random.Generator):
        raise TypeError(
            f"rng = {rng!r}: pass a numpy.random.Generator (numpy.random.default_rng(seed)); "
            "nothing here uses global random state"
        )


@dataclasses.dataclass(frozen=True)
class Distribution:
    """Base class of the registry: a frozen univariate distribution in SI units.

    Subclasses set the class attributes ``kind`` (the name in prior files),
    ``required`` and ``optional`` (parameter names), ``scaled`` (the parameters
    that carry the physical unit and are converted to SI by the loader) and
    ``lower_open`` (whether the lower end of the support is excluded), and
    implement :attr:`constants`, :meth:`log_density`, ``_sample``, ``support``,
    ``mean``, ``var`` and ``to_scipy``.

    The family's log density is written once, in :meth:`log_density`: a static
    function of the values and of the constants that depend only on the
    distribution (``log sigma``, a normaliser), precomputed once in
    :attr:`constants`. :meth:`logpdf` applies it to the values inside the support;
    :func:`~bayes_tactile.inference.priors.compile_prior` applies it to whole sampler
    columns with the constants of several marginals stacked as ``(k, 1)`` columns.
    Both therefore give the same numbers bit for bit.

    :meth:`cdf` and :meth:`ppf` use :meth:`to_scipy` unless a family gives its
    closed form (``_cdf``/``_ppf``: scipy's own expressions, without importing
    ``scipy.stats``).
    All methods are vectorised over float arrays of any shape.
    """

    kind: ClassVar[str] = ""
    required: ClassVar[tuple[str, ...]] = ()
    optional: ClassVar[tuple[str, ...]] = ()
    scaled: ClassVar[tuple[str, ...]] = ()
    lower_open: ClassVar[bool] = False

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

    @property
    def constants(self) -> dict[str, float]:
        """The keyword arguments of :meth:`log_density` for this distribution."""
        raise NotImplementedError

    @staticmethod
    def log_density(x: NDArray[np.float64], **constants: Any) -> NDArray[np.float64]:
        """The family's log density at ``x`` inside the support.

        Parameters
        ----------
        x : ndarray of float, any shape, SI units
            Values inside the support (elsewhere the result has no meaning).
        **constants : float or ndarray
            As :attr:`constants` gives them; arrays that broadcast to the shape of
            ``x`` (the compiled prior passes ``(k, 1)`` columns for ``k`` marginals
            at once; the quadratic families update arrays of that shape in place).

        Returns
        -------
        ndarray, the shape of ``x``
        """
        raise NotImplementedError

    def _inside(self, x: NDArray[np.float64]) -> NDArray[np.bool_]:
        lo, hi = self.support
        return ((x > lo) if self.lower_open else (x >= lo)) & (x <= hi)

    def _logpdf(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        return self.log_density(x, **self.constants)

    @functools.cached_property
    def _frozen(self) -> Any:
        return self.to_scipy()

    def _cdf(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        return self._frozen.cdf(x)

    def _ppf(self, u: NDArray[np.float64]) -> NDArray[np.float64]:
        return self._frozen.ppf(u)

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
        check_rng(rng)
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
        from scipy import stats

        return stats.uniform(loc=self.lower, scale=self.width)

    def _cdf(self, x):
        # scipy.stats.uniform's cdf: (x - loc) / scale (its _cdf is the identity).
        return (x - self.lower) / self.width

    def _ppf(self, u):
        # scipy.stats.uniform's ppf: _ppf(q) * scale + loc, _ppf the identity.
        return u * self.width + self.lower

    @functools.cached_property
    def constants(self) -> dict[str, float]:
        """``value = -log(width)``."""
        return {"value": -math.log(self.width) + 0.0}  # + 0.0: no -0.0 for width 1

    @staticmethod
    def log_density(x, *, value):
        """``-log(upper - lower)`` everywhere."""
        return np.broadcast_to(value, np.broadcast_shapes(np.shape(x), np.shape(value)))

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
        from scipy import stats

        return stats.norm(loc=self.mu, scale=self.sigma)

    def _cdf(self, x):
        from scipy import special

        # scipy.stats.norm's cdf: ndtr((x - loc) / scale).
        return special.ndtr((x - self.mu) / self.sigma)

    def _ppf(self, u):
        from scipy import special

        # scipy.stats.norm's ppf: ndtri(q) * scale + loc.
        return special.ndtri(u) * self.sigma + self.mu

    @functools.cached_property
    def constants(self) -> dict[str, float]:
        """``mu``, ``sigma`` and ``log_sigma``."""
        return {"mu": self.mu, "sigma": self.sigma, "log_sigma": math.log(self.sigma)}

    @staticmethod
    def log_density(x, *, mu, sigma, log_sigma):
        """``-z^2 / 2 - log(sigma) - log(2 pi) / 2`` with ``z = (x - mu) / sigma``."""
        return quadratic_log_density(x, mu, sigma, log_sigma, HALF_LOG_2PI)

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
    lower_open: ClassVar[bool] = True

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
        from scipy import stats

        return stats.lognorm(self.sigma, scale=self.median)

    def _cdf(self, x):
        from scipy import special

        # scipy.stats.lognorm's cdf: ndtr(log((x - 0) / scale) / s); x - 0 is x.
        return special.ndtr(np.log(x / self.median) / self.sigma)

    def _ppf(self, u):
        from scipy import special

        # scipy.stats.lognorm's ppf: exp(s ndtri(q)) * scale + 0; + 0 changes nothing.
        return np.exp(self.sigma * special.ndtri(u)) * self.median

    @functools.cached_property
    def constants(self) -> dict[str, float]:
        """``log_median``, ``sigma`` and ``log_sigma``."""
        return {
            "log_median": math.log(self.median),
            "sigma": self.sigma,
            "log_sigma": math.log(self.sigma),
        }

    @staticmethod
    def log_density(x, *, log_median, sigma, log_sigma):
        """``-log x - log(sigma) - log(2 pi) / 2 - z^2 / 2``, ``z = log(x / median) / sigma``."""
        return quadratic_log_density(x, log_median, sigma, log_sigma, HALF_LOG_2PI, log=True)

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
        from scipy import special

        # log(Phi(b) - Phi(a)), computed in the tail that keeps precision.
        a, b = self._standard_bounds
        if a > 0:
            a, b = -b, -a
        log_b, log_a = special.log_ndtr(b), special.log_ndtr(a)
        return float(log_b + np.log1p(-np.exp(log_a - log_b)))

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
        from scipy import stats

        a, b = self._standard_bounds
        return stats.truncnorm(a, b, loc=self.mu, scale=self.sigma)

    @functools.cached_property
    def constants(self) -> dict[str, float]:
        """``mu``, ``sigma``, ``log_sigma`` and ``log_mass = log P(lower <= X <= upper)``."""
        return {
            "mu": self.mu,
            "sigma": self.sigma,
            "log_sigma": math.log(self.sigma),
            "log_mass": self._log_mass,
        }

    @staticmethod
    def log_density(x, *, mu, sigma, log_sigma, log_mass):
        """The normal's log density minus the log mass of ``[lower, upper]``."""
        return quadratic_log_density(x, mu, sigma, log_sigma, HALF_LOG_2PI, log_mass=log_mass)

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
        from scipy import stats

        return stats.halfnorm(scale=self.sigma)

    def _cdf(self, x):
        from scipy import special

        # scipy.stats.halfnorm's cdf: erf(((x - 0) / scale) / sqrt(2)); x - 0 is x.
        return special.erf((x / self.sigma) / np.sqrt(2))

    @functools.cached_property
    def constants(self) -> dict[str, float]:
        """``sigma`` and ``log_norm = log(2 / pi) / 2 - log(sigma)``."""
        return {
            "sigma": self.sigma,
            "log_norm": 0.5 * math.log(2.0 / math.pi) - math.log(self.sigma),
        }

    @staticmethod
    def log_density(x, *, sigma, log_norm):
        """``log(2 / pi) / 2 - log(sigma) - (x / sigma)^2 / 2``."""
        return quadratic_log_density(x, 0.0, sigma, -log_norm, 0.0)

    def _ppf(self, u):
        from scipy import special

        # scipy's halfnorm.ppf(u) = ndtri((1 + u) / 2) rounds to 0 below u ~ 1e-16;
        # erfinv keeps the relative precision (tests/test_priors.py, small-u quantiles).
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
        nu = self.nu  # a float (validated > 0): math.lgamma, no scipy.special
        return float(
            math.lgamma(0.5 * (nu + 1.0))
            - math.lgamma(0.5 * nu)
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
        from scipy import stats

        return stats.t(self.nu, loc=self.mu, scale=self.sigma)

    def _cdf(self, x):
        from scipy import special

        # scipy.stats.t's cdf: stdtr(df, (x - loc) / scale).
        return special.stdtr(self.nu, (x - self.mu) / self.sigma)

    def _ppf(self, u):
        from scipy import special

        # scipy.stats.t's ppf: stdtrit(df, q) * scale + loc.
        return special.stdtrit(self.nu, u) * self.sigma + self.mu

    @functools.cached_property
    def constants(self) -> dict[str, float]:
        """``mu``, ``sigma``, ``sqrt_nu``, ``log_norm`` and ``half_nu_plus_1 = (nu + 1) / 2``."""
        return {
            "mu": self.mu,
            "sigma": self.sigma,
            "sqrt_nu": math.sqrt(self.nu),
            "log_norm": self._log_norm,
            "half_nu_plus_1": 0.5 * (self.nu + 1.0),
        }

    @staticmethod
    def log_density(x, *, mu, sigma, sqrt_nu, log_norm, half_nu_plus_1):
        """``log_norm - (nu + 1) / 2 log(1 + t^2)``, ``t = |x - mu| / (sigma sqrt(nu))``."""
        t = np.abs((x - mu) / sigma) / sqrt_nu
        # log1p(t^2) without overflow of t^2 for huge |t|.
        log1p_t2 = np.where(t > 1e150, 2.0 * np.log(t), np.log1p(t * t))
        return log_norm - half_nu_plus_1 * log1p_t2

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

    @property
    def constants(self) -> dict[str, float]:
        """None: the log mass is 0 at ``value``."""
        return {}

    @staticmethod
    def log_density(x):
        """0 (the log probability mass at ``value``)."""
        return np.zeros(np.shape(x))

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


@functools.cache
def _affine_gen() -> type:
    """The ``rv_continuous`` subclass behind :meth:`Affine.to_scipy`, built on first use.

    Defined here rather than at module level so that importing the registry does not
    import ``scipy.stats`` (a run never builds a scipy distribution). It is still
    reachable, and so picklable, as ``distributions._AffineGen`` (module
    ``__getattr__``).
    """
    from scipy import stats

    class _AffineGen(stats.rv_continuous):
        """scipy.stats form of ``X = scale * Y``, any non-zero scale (loc/scale cannot negate)."""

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

    _AffineGen.__qualname__ = "_AffineGen"
    return _AffineGen


def __getattr__(name: str) -> Any:
    # PEP 562: the scipy generator class is built on first use (see _affine_gen).
    if name == "_AffineGen":
        return _affine_gen()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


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
        return _affine_gen()(base=frozen, factor=self.scale, a=lo, b=hi, name="affine")()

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
