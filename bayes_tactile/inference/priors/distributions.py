"""The distribution families of prior files: one small class per family."""

from __future__ import annotations

import dataclasses
import functools
import inspect
import math
import numbers
from collections.abc import Mapping
from types import MappingProxyType
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import special, stats

from bayes_tactile.io.errors import UserError

Array = NDArray[np.float64]

#: ``log(2 pi) / 2``, the normal density's constant.
HALF_LOG_2PI = 0.5 * math.log(2.0 * math.pi)


class PriorError(UserError, ValueError):
    """A prior that cannot be used."""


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


def _scalar_or_array(out: Any) -> Any:
    # A 0-d input gives a numpy scalar, as numpy's own ufuncs do.
    out = np.asarray(out, dtype=float)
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
    """Base class of the families: a frozen univariate distribution in SI units.

    A family declares its fields (those with a default are the optional ones, which may be
    infinite) and, in its class statement, its ``kind`` (the name in a prior file), the
    fields that must be ``> 0``, those ``scaled`` by the unit (all unless given) and
    whether the lower end of the support is open.
    """

    kind: ClassVar[str] = ""
    required: ClassVar[tuple[str, ...]] = ()
    optional: ClassVar[tuple[str, ...]] = ()
    positive: ClassVar[tuple[str, ...]] = ()
    scaled: ClassVar[tuple[str, ...]] = ()
    lower_open: ClassVar[bool] = False

    def __init_subclass__(
        cls,
        kind: str | None = None,
        positive: tuple[str, ...] = (),
        scaled: tuple[str, ...] | None = None,
        lower_open: bool = False,
    ) -> None:
        super().__init_subclass__()
        if kind is None:  # a subclass of a family is that family
            return
        fields = tuple(inspect.get_annotations(cls))
        cls.kind, cls.positive, cls.lower_open = kind, positive, lower_open
        cls.required = tuple(f for f in fields if not hasattr(cls, f))
        cls.optional = tuple(f for f in fields if hasattr(cls, f))
        cls.scaled = fields if scaled is None else scaled

    def __post_init__(self) -> None:
        for name in (*self.required, *self.optional):
            value = _real(
                self.kind, name, getattr(self, name), allow_infinite=name in self.optional
            )
            object.__setattr__(self, name, value)
        for name in self.positive:
            if not getattr(self, name) > 0:
                raise PriorError(f"{self.kind}: {name} = {getattr(self, name)!r}: must be > 0")
        self._validate()

    def _validate(self) -> None:
        """Check the parameters' ranges and relations (subclasses)."""

    def _scipy(self) -> Any:
        raise NotImplementedError

    @staticmethod
    def log_density(x: Any, *args: Any, **parameters: Any) -> Array:
        """The family's log density at ``x`` inside the support."""
        raise NotImplementedError

    @functools.cached_property
    def frozen(self) -> Any:
        """The same distribution as a frozen ``scipy.stats`` distribution."""
        return self._scipy()

    @property
    def support(self) -> tuple[float, float]:
        """``(lo, hi)`` outside which the density is zero."""
        lo, hi = self.frozen.support()
        return (float(lo), float(hi))

    def inside(self, x: ArrayLike) -> NDArray[np.bool_]:
        """Where ``x`` lies in the support (False for NaN)."""
        lo, hi = self.support
        x = np.asarray(x, dtype=float)
        with np.errstate(invalid="ignore"):
            return ((x > lo) if self.lower_open else (x >= lo)) & (x <= hi)

    def logpdf(self, x: ArrayLike) -> Any:
        """:meth:`log_density` at ``x``; ``-inf`` outside the support and for NaN or inf."""
        x = np.asarray(x, dtype=float)
        with np.errstate(all="ignore"):
            out = np.asarray(type(self).log_density(x, **self.parameters()), dtype=float)
            out = np.where(self.inside(x) & np.isfinite(x) & ~np.isnan(out), out, -np.inf)
        return _scalar_or_array(out)

    def pdf(self, x: ArrayLike) -> Any:
        """Density at ``x``, ``exp(logpdf(x))``."""
        return np.exp(self.logpdf(x))

    def cdf(self, x: ArrayLike) -> Any:
        """``P(X <= x)``; NaN for NaN input."""
        with np.errstate(all="ignore"):  # (x - loc) / scale may overflow to +-inf
            return _scalar_or_array(self.frozen.cdf(x))

    def ppf(self, u: ArrayLike) -> Any:
        """Quantile function; the ends of the support at 0 and 1, NaN outside ``[0, 1]``."""
        with np.errstate(all="ignore"):
            return _scalar_or_array(np.clip(self.frozen.ppf(u), *self.support))

    def sample(self, rng: np.random.Generator, size: int | tuple[int, ...] | None = None) -> Any:
        """Independent draws of shape ``size`` (``None``: one value), SI units."""
        check_rng(rng)
        with np.errstate(over="ignore"):
            return _scalar_or_array(self.frozen.rvs(size=size, random_state=rng))

    @property
    def mean(self) -> float:
        """Expectation (NaN or inf where it does not exist, as scipy.stats gives it)."""
        return float(self.frozen.mean())

    @property
    def var(self) -> float:
        """Variance (inf or NaN where it does not exist, as scipy.stats gives it)."""
        return float(self.frozen.var())

    @property
    def std(self) -> float:
        """Standard deviation, ``sqrt(var)``."""
        return math.sqrt(self.var) if self.var >= 0 else math.nan

    def parameters(self) -> dict[str, Any]:
        """The distribution's parameters as a plain dict (SI units)."""
        return dataclasses.asdict(self)

    def __str__(self) -> str:
        args = ", ".join(f"{k}={v:.6g}" for k, v in dataclasses.asdict(self).items())
        return f"{self.kind}({args})"


@dataclasses.dataclass(frozen=True)
class Uniform(Distribution, kind="uniform"):
    """Uniform on ``[lower, upper]``, both finite, ``lower < upper``."""

    lower: float
    upper: float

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
    def support(self) -> tuple[float, float]:
        """``(lower, upper)``."""
        return (self.lower, self.upper)

    def _scipy(self) -> Any:
        return stats.uniform(loc=self.lower, scale=self.upper - self.lower)

    @staticmethod
    def log_density(x, lower, upper):
        """``-log(upper - lower)``."""
        return np.zeros_like(x) - np.log(upper - lower)


@dataclasses.dataclass(frozen=True)
class Normal(Distribution, kind="normal", positive=("sigma",)):
    """Normal with mean ``mu`` and standard deviation ``sigma > 0``."""

    mu: float
    sigma: float

    def _scipy(self) -> Any:
        return stats.norm(loc=self.mu, scale=self.sigma)

    @staticmethod
    def log_density(x, mu, sigma):
        """``-z^2 / 2 - log(sigma) - log(2 pi) / 2``, ``z = (x - mu) / sigma``."""
        z = (x - mu) / sigma
        return -0.5 * z * z - (np.log(sigma) + HALF_LOG_2PI)


@dataclasses.dataclass(frozen=True)
class LogNormal(
    Distribution,
    kind="lognormal",
    positive=("median", "sigma"),
    scaled=("median",),
    lower_open=True,
):
    """Log-normal: ``log X`` is normal with mean ``log(median)`` and sd ``sigma``."""

    median: float
    sigma: float

    def _scipy(self) -> Any:
        return stats.lognorm(self.sigma, scale=self.median)

    @staticmethod
    def log_density(x, median, sigma):
        """``-z^2 / 2 - log x - log(sigma) - log(2 pi) / 2``, ``z = log(x / median) / sigma``."""
        log_x = np.log(x)
        z = (log_x - np.log(median)) / sigma
        return -0.5 * z * z - log_x - (np.log(sigma) + HALF_LOG_2PI)


def _log_normal_mass(a: Any, b: Any) -> Any:
    """``log(Phi(b) - Phi(a))`` for standardised bounds, in the tail that keeps precision."""
    flip = np.asarray(a) > 0  # both bounds in the upper tail: Phi(-a) - Phi(-b)
    a, b = np.where(flip, -b, a), np.where(flip, -a, b)
    log_b = special.log_ndtr(b)
    return log_b + np.log1p(-np.exp(special.log_ndtr(a) - log_b))


@dataclasses.dataclass(frozen=True)
class TruncNormal(Distribution, kind="truncnormal", positive=("sigma",)):
    """Normal ``(mu, sigma)`` truncated to ``[lower, upper]``; either bound may be infinite."""

    mu: float
    sigma: float
    lower: float = -math.inf
    upper: float = math.inf

    def _validate(self) -> None:
        if not self.lower < self.upper:
            raise PriorError(
                f"truncnormal: lower = {self.lower!r} >= upper = {self.upper!r}: need lower < upper"
            )
        with np.errstate(all="ignore"):
            a, b = self._standard_bounds
            if not np.isfinite(_log_normal_mass(a, b)):
                raise PriorError(
                    f"truncnormal: [lower, upper] = [{self.lower!r}, {self.upper!r}] holds no "
                    f"representable probability of normal(mu={self.mu!r}, sigma={self.sigma!r})"
                )

    @property
    def _standard_bounds(self) -> tuple[float, float]:
        return ((self.lower - self.mu) / self.sigma, (self.upper - self.mu) / self.sigma)

    @property
    def support(self) -> tuple[float, float]:
        """``(lower, upper)``."""
        return (self.lower, self.upper)

    def _scipy(self) -> Any:
        return stats.truncnorm(*self._standard_bounds, loc=self.mu, scale=self.sigma)

    @staticmethod
    def log_density(x, mu, sigma, lower=-math.inf, upper=math.inf):
        """The normal's log density minus ``log P(lower <= X <= upper)``."""
        mass = _log_normal_mass((lower - mu) / sigma, (upper - mu) / sigma)
        return Normal.log_density(x, mu, sigma) - mass


@dataclasses.dataclass(frozen=True)
class HalfNormal(Distribution, kind="halfnormal", positive=("sigma",)):
    """Half-normal on ``[0, inf)``: ``|Z| sigma`` with ``Z`` standard normal."""

    sigma: float

    def _scipy(self) -> Any:
        return stats.halfnorm(scale=self.sigma)

    @staticmethod
    def log_density(x, sigma):
        """``log(2 / pi) / 2 - log(sigma) - (x / sigma)^2 / 2``."""
        z = x / sigma
        return -0.5 * z * z - (np.log(sigma) + (HALF_LOG_2PI - math.log(2.0)))

    def ppf(self, u: ArrayLike) -> Any:
        """``sigma sqrt(2) erfinv(u)``; NaN outside ``[0, 1]`` (scipy's rounds to 0 below 1e-16)."""
        u = np.asarray(u, dtype=float)
        with np.errstate(invalid="ignore"):
            inside = (u >= 0.0) & (u <= 1.0)
        quantile = self.sigma * math.sqrt(2.0) * special.erfinv(u)
        return _scalar_or_array(np.where(inside, quantile, np.nan))


@dataclasses.dataclass(frozen=True)
class StudentT(Distribution, kind="student_t", positive=("nu", "sigma"), scaled=("mu", "sigma")):
    """Student's t: ``nu > 0`` degrees of freedom (not scaled), location ``mu``, scale ``sigma``."""

    nu: float
    mu: float
    sigma: float

    def _scipy(self) -> Any:
        return stats.t(self.nu, loc=self.mu, scale=self.sigma)

    @property
    def mean(self) -> float:
        """``mu`` for ``nu > 1``, else NaN (scipy.stats gives inf: the mean does not exist)."""
        return self.mu if self.nu > 1 else math.nan

    @staticmethod
    def log_density(x, nu, mu, sigma):
        """The Student-t log density, ``t = (x - mu) / sigma``."""
        t = np.abs(x - mu) / sigma
        # log(1 + t^2 / nu) without overflow of t^2 for huge |t| (1 is then below an ulp).
        log1p_t2 = np.where(t > 1e150, 2.0 * np.log(t) - np.log(nu), np.log1p(t * t / nu))
        norm = student_t_log_normaliser(nu)
        return (norm - np.log(sigma)) - (0.5 * (nu + 1.0)) * log1p_t2


def student_t_log_normaliser(nu: Any) -> Any:
    """``log Gamma((nu + 1) / 2) - log Gamma(nu / 2) - log(pi nu) / 2``, vectorised.

    The gamma ratio as ``poch(nu / 2, 1 / 2)``, as scipy.stats.t writes it: exact at large
    ``nu``, where the difference of two ``gammaln`` loses digits.
    """
    return np.log(special.poch(0.5 * nu, 0.5)) - 0.5 * (np.log(nu) + math.log(math.pi))


@dataclasses.dataclass(frozen=True)
class Fixed(Distribution, kind="fixed"):
    """A point mass at a finite ``value``: the parameter is not sampled."""

    value: float

    def _scipy(self) -> None:
        return None  # scipy.stats has no point mass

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

    @staticmethod
    def log_density(x, value):
        """0, the log mass at ``value``."""
        return np.zeros_like(x)

    def logpdf(self, x: ArrayLike) -> Any:
        """0 at ``value``, ``-inf`` elsewhere."""
        return _scalar_or_array(np.where(np.asarray(x) == self.value, 0.0, -np.inf))

    def cdf(self, x: ArrayLike) -> Any:
        """Step function: 1 for ``x >= value``, 0 below, NaN for NaN."""
        x = np.asarray(x, dtype=float)
        with np.errstate(invalid="ignore"):
            return _scalar_or_array(np.where(np.isnan(x), np.nan, x >= self.value))

    def ppf(self, u: ArrayLike) -> Any:
        """``value`` for ``u`` in ``[0, 1]``, NaN otherwise."""
        u = np.asarray(u, dtype=float)
        with np.errstate(invalid="ignore"):
            return _scalar_or_array(np.where((u >= 0.0) & (u <= 1.0), self.value, np.nan))

    def sample(self, rng: np.random.Generator, size: int | tuple[int, ...] | None = None) -> Any:
        """``value``, in the shape ``size``."""
        check_rng(rng)
        return _scalar_or_array(np.full(() if size is None else size, self.value))


@dataclasses.dataclass(frozen=True)
class Affine(Distribution):
    """``X = scale * Y`` for a continuous ``Y`` and any non-zero finite scale."""

    base: Distribution
    scale: float
    kind: ClassVar[str] = "affine"

    def __post_init__(self) -> None:
        if not isinstance(self.base, Distribution) or isinstance(self.base, Fixed):
            raise PriorError(
                f"affine: base = {self.base!r}: must be a continuous registry distribution "
                "(use affine() for a fixed value)"
            )
        scale = _nonzero_scale(self.scale)
        if isinstance(self.base, Affine):
            scale *= self.base.scale
            object.__setattr__(self, "base", self.base.base)
        object.__setattr__(self, "scale", scale)

    @property
    def support(self) -> tuple[float, float]:
        """The base support mapped through ``x = scale * y``, sorted."""
        with np.errstate(all="ignore"):
            lo, hi = sorted(self.scale * end for end in self.base.support)
        return (float(lo), float(hi))

    @property
    def lower_open(self) -> bool:  # type: ignore[override]  # the families' ClassVar, computed here
        """Whether the mapped lower end is excluded."""
        return self.base.lower_open and self.scale > 0

    @property
    def mean(self) -> float:
        """``scale * mean(Y)``."""
        return self.scale * self.base.mean

    @property
    def var(self) -> float:
        """``scale^2 * var(Y)``."""
        return self.scale**2 * self.base.var

    def logpdf(self, x: ArrayLike) -> Any:
        """``logpdf_Y(x / scale) - log|scale|``, ``-inf`` outside the support."""
        x = np.asarray(x, dtype=float)
        with np.errstate(all="ignore"):
            out = np.asarray(self.base.logpdf(x / self.scale)) - math.log(abs(self.scale))
        # x / scale can underflow onto the base's support edge (-5e-324 / 2 = -0.0).
        return _scalar_or_array(np.where(self.inside(x), out, -np.inf))

    def cdf(self, x: ArrayLike) -> Any:
        """``cdf_Y(x / scale)``, or ``sf_Y(x / scale)`` for a negative scale."""
        frozen = self.base.frozen
        with np.errstate(all="ignore"):  # x / scale may overflow to +-inf
            y = np.asarray(x, dtype=float) / self.scale
            return _scalar_or_array(frozen.cdf(y) if self.scale > 0 else frozen.sf(y))

    def ppf(self, u: ArrayLike) -> Any:
        """``scale ppf_Y(u)``, or ``scale isf_Y(u)`` for a negative scale."""
        frozen = self.base.frozen
        with np.errstate(all="ignore"):
            y = frozen.ppf(u) if self.scale > 0 else frozen.isf(u)
            return _scalar_or_array(self.scale * np.asarray(y, dtype=float))

    def sample(self, rng: np.random.Generator, size: int | tuple[int, ...] | None = None) -> Any:
        """``scale`` times the base's draws."""
        return _scalar_or_array(self.scale * np.asarray(self.base.sample(rng, size)))

    def __str__(self) -> str:
        return f"{self.scale:g} * {self.base}"


def _nonzero_scale(scale: Any) -> float:
    scale = _real("affine", "scale", scale)
    if scale == 0.0:
        raise PriorError("affine: scale = 0.0: must be non-zero")
    return scale


def affine(base: Distribution, scale: float) -> Distribution:
    """The distribution of ``scale * Y``: :class:`Affine`, or :class:`Fixed` for a fixed ``Y``."""
    if isinstance(base, Fixed):
        return Fixed(_nonzero_scale(scale) * base.value)
    return Affine(base, scale)


#: The registry: name in a prior file -> family. Nothing else can be built from a file.
DISTRIBUTIONS: Mapping[str, type[Distribution]] = MappingProxyType(
    {
        cls.kind: cls
        for cls in (Uniform, Normal, LogNormal, TruncNormal, HalfNormal, StudentT, Fixed)
    }
)
