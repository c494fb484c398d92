"""The joint prior compiled once into a vectorised evaluator over sampler columns.

:meth:`bayes_tactile.inference.priors.Prior.log_prob` is general: a mapping of names to
arrays, and per marginal a boolean mask of the valid entries, a gather, the density
on the gathered values and a scatter back. That costs about a hundred microseconds
per call whatever the number of walkers, and emcee calls the log-posterior tens of
thousands of times. :func:`compile_prior` reads the prior once and returns a
function of a ``(ndim, walkers)`` array that evaluates every registry marginal on
the whole column, combines the support, finiteness, positivity and
``mu0 = C1 - C2 > 0`` conditions into one mask and applies it once.

The arithmetic of each density is written out in the same order of operations as
the registry's ``_logpdf`` (for example ``((-0.5 z) z - log sigma) - log(2 pi) / 2``
for the normal), and the marginals are added in the canonical order, so on the
valid entries the result equals ``Prior.log_prob`` bit for bit
(tests/test_speed_equivalence.py); the invalid entries are ``-inf`` in both.
Constants that depend only on the prior (``log sigma``, the truncated normal's
log mass, the Student-t normaliser) are computed here once.

A distribution outside the registry (a user subclass) keeps its own ``logpdf``;
a prior object that is not a :class:`~bayes_tactile.inference.priors.Prior` is not compiled
(:func:`compile_prior` returns None and the caller uses ``prior.log_prob``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import NDArray

from bayes_tactile.inference import priors as _priors
from bayes_tactile.inference.priors import (
    POSITIVE_PARAMETERS,
    Affine,
    Distribution,
    Fixed,
    HalfNormal,
    LogNormal,
    Normal,
    Prior,
    StudentT,
    TruncNormal,
    Uniform,
)

__all__ = ["CompiledPrior", "compile_prior", "compile_marginal"]

Array = NDArray[np.float64]
#: A compiled marginal: ``x -> (log density, valid mask or None)``. The density is
#: only meaningful where the mask (and ``isfinite(x)``) holds; ``None`` means the
#: whole real line is the support.
Term = Callable[[Array], tuple[Array | float, NDArray[np.bool_] | None]]

_LOG_2PI = _priors._LOG_2PI


def _and(a: NDArray[np.bool_] | None, b: NDArray[np.bool_] | None) -> NDArray[np.bool_] | None:
    if a is None:
        return b
    if b is None:
        return a
    return a & b


def _uniform(d: Uniform) -> Term:
    # Uniform._logpdf: np.full(shape, -log(width)) + 0.0; a scalar broadcasts the same.
    value = -math.log(d.width) + 0.0
    lower, upper = d.lower, d.upper

    def term(x):
        return value, (x >= lower) & (x <= upper)

    return term


def _normal(d: Normal) -> Term:
    mu, sigma = d.mu, d.sigma
    log_sigma, half_log_2pi = math.log(sigma), 0.5 * _LOG_2PI

    def term(x):
        z = (x - mu) / sigma
        return -0.5 * z * z - log_sigma - half_log_2pi, None

    return term


def _lognormal(d: LogNormal) -> Term:
    log_median, sigma = math.log(d.median), d.sigma
    log_sigma, half_log_2pi = math.log(sigma), 0.5 * _LOG_2PI

    def term(x):
        log_x = np.log(x)
        z = (log_x - log_median) / sigma
        return -log_x - log_sigma - half_log_2pi - 0.5 * z * z, x > 0.0

    return term


def _truncnormal(d: TruncNormal) -> Term:
    mu, sigma, lower, upper = d.mu, d.sigma, d.lower, d.upper
    log_sigma, half_log_2pi, log_mass = math.log(sigma), 0.5 * _LOG_2PI, d._log_mass

    def term(x):
        z = (x - mu) / sigma
        return -0.5 * z * z - log_sigma - half_log_2pi - log_mass, (x >= lower) & (x <= upper)

    return term


def _halfnormal(d: HalfNormal) -> Term:
    sigma = d.sigma
    # HalfNormal._logpdf evaluates these two Python floats first (left to right).
    const = 0.5 * math.log(2.0 / math.pi) - math.log(sigma)

    def term(x):
        z = x / sigma
        return const - 0.5 * z * z, x >= 0.0

    return term


def _student_t(d: StudentT) -> Term:
    mu, sigma, sqrt_nu = d.mu, d.sigma, math.sqrt(d.nu)
    log_norm, half_nu_plus_1 = d._log_norm, 0.5 * (d.nu + 1.0)

    def term(x):
        t = np.abs((x - mu) / sigma) / sqrt_nu
        # log1p(t^2) without overflow of t^2 for huge |t| (as StudentT._logpdf).
        log1p_t2 = np.where(t > 1e150, 2.0 * np.log(t), np.log1p(t * t))
        return log_norm - half_nu_plus_1 * log1p_t2, None

    return term


def _fixed(d: Fixed) -> Term:
    value = d.value

    def term(x):
        return 0.0, (x >= value) & (x <= value)

    return term


def _affine(d: Affine) -> Term:
    base = compile_marginal(d.base)
    scale, log_abs_scale = d.scale, math.log(abs(d.scale))
    lo, hi = d.support

    def term(x):
        # Affine.logpdf: base.logpdf(x / scale) - log|scale|, where the base's own
        # finiteness and support apply to y = x / scale, then the mapped support to x.
        y = x / scale
        value, valid = base(y)
        valid = _and(valid, np.isfinite(y))
        return value - log_abs_scale, _and(valid, (x >= lo) & (x <= hi))

    return term


def _generic(d: Distribution) -> Term:
    def term(x):
        # Distribution.logpdf is -inf outside the support and never NaN.
        return np.asarray(d.logpdf(x), dtype=float), None

    return term


_COMPILERS: dict[type, Callable[..., Term]] = {
    Uniform: _uniform,
    Normal: _normal,
    LogNormal: _lognormal,
    TruncNormal: _truncnormal,
    HalfNormal: _halfnormal,
    StudentT: _student_t,
    Fixed: _fixed,
    Affine: _affine,
}


def compile_marginal(dist: Distribution) -> Term:
    """Compile one marginal into ``x -> (log density, valid mask or None)``.

    Exact registry classes get a closure with their constants precomputed; any other
    class (a subclass may override ``_logpdf``) keeps its own ``logpdf``.

    Parameters
    ----------
    dist : Distribution

    Returns
    -------
    callable
        ``x`` is a contiguous float array; the density is meaningful only where
        the mask and ``isfinite(x)`` hold.
    """
    compiler = _COMPILERS.get(type(dist))
    return compiler(dist) if compiler is not None else _generic(dist)


class _Family:
    """The marginals of one registry family (plain or through Affine), as one block.

    Rows of the ``(ndim, walkers)`` array that share a family are gathered into a
    ``(k, walkers)`` block and the family's density is evaluated once for all of
    them, with per-row constants as ``(k, 1)`` columns. The operations per element
    are those of the family's ``_logpdf`` (and ``Affine.logpdf`` for an affine row:
    ``y = x / scale``, then ``- log|scale|``); a plain row gets scale 1 and
    ``- 0.0``, which leave its values unchanged.
    """

    def __init__(
        self, cls: type, rows: list[int], dists: list[Distribution], scales: list[float]
    ) -> None:
        self.cls = cls
        self.rows = np.array(rows, dtype=np.intp)
        self.affine = any(s != 1.0 for s in scales)
        self.scale = np.array(scales)[:, None]
        self.log_abs_scale = np.array([math.log(abs(s)) for s in scales])[:, None]

        def column(values: Sequence[float]) -> np.ndarray:
            return np.array(values, dtype=float)[:, None]

        self.half_log_2pi = 0.5 * _LOG_2PI
        self.bounds = None
        if cls is Uniform:
            self.value = column([-math.log(d.width) + 0.0 for d in dists])
            self.bounds = (column([d.lower for d in dists]), column([d.upper for d in dists]))
        elif cls in (Normal, TruncNormal):
            self.mu = column([d.mu for d in dists])
            self.sigma = column([d.sigma for d in dists])
            self.log_sigma = column([math.log(d.sigma) for d in dists])
            trunc = [d for d in dists if isinstance(d, TruncNormal)]
            self.log_mass = (
                column([d._log_mass if isinstance(d, TruncNormal) else 0.0 for d in dists])
                if trunc
                else None
            )
            if trunc:
                self.bounds = (
                    column([getattr(d, "lower", -math.inf) for d in dists]),
                    column([getattr(d, "upper", math.inf) for d in dists]),
                )
        elif cls is LogNormal:
            self.log_median = column([math.log(d.median) for d in dists])
            self.sigma = column([d.sigma for d in dists])
            self.log_sigma = column([math.log(d.sigma) for d in dists])
        elif cls is HalfNormal:
            self.sigma = column([d.sigma for d in dists])
            self.const = column([0.5 * math.log(2.0 / math.pi) - math.log(d.sigma) for d in dists])
        elif cls is StudentT:
            self.mu = column([d.mu for d in dists])
            self.sigma = column([d.sigma for d in dists])
            self.sqrt_nu = column([math.sqrt(d.nu) for d in dists])
            self.log_norm = column([d._log_norm for d in dists])
            self.half_nu_plus_1 = column([0.5 * (d.nu + 1.0) for d in dists])
        else:  # pragma: no cover - guarded by _FAMILIES
            raise TypeError(cls)

    @staticmethod
    def support(dist: Distribution) -> tuple[float, bool, float]:
        """``(lower, lower is open, upper)`` of a registry marginal (upper always closed)."""
        if type(dist) is LogNormal:
            return 0.0, True, math.inf
        lo, hi = dist.support
        return lo, False, hi

    def __call__(self, columns: Array) -> tuple[Array, NDArray[np.bool_] | None]:
        """``(k, walkers)`` log densities and a ``(walkers,)`` validity mask (or None).

        Without affine rows the supports are checked by the caller on ``x`` itself
        (:attr:`support`); with them, here on ``y = x / scale``.
        """
        x = columns[self.rows]
        y = x / self.scale if self.affine else x
        valid = None
        cls = self.cls
        if cls is Uniform:
            value = np.broadcast_to(self.value, y.shape)
        elif cls is Normal or cls is TruncNormal:
            z = (y - self.mu) / self.sigma
            value = -0.5 * z * z - self.log_sigma - self.half_log_2pi
            if self.log_mass is not None:
                value = value - self.log_mass
        elif cls is LogNormal:
            log_y = np.log(y)
            z = (log_y - self.log_median) / self.sigma
            value = -log_y - self.log_sigma - self.half_log_2pi - 0.5 * z * z
            if self.affine:
                valid = (y > 0.0).all(axis=0)
        elif cls is HalfNormal:
            z = y / self.sigma
            value = self.const - 0.5 * z * z
            if self.affine:
                valid = (y >= 0.0).all(axis=0)
        else:  # StudentT
            t = np.abs((y - self.mu) / self.sigma) / self.sqrt_nu
            log1p_t2 = np.where(t > 1e150, 2.0 * np.log(t), np.log1p(t * t))
            value = self.log_norm - self.half_nu_plus_1 * log1p_t2
        if self.bounds is not None and self.affine:
            lower, upper = self.bounds
            valid = _and(valid, ((y >= lower) & (y <= upper)).all(axis=0))
        if self.affine:
            value = value - self.log_abs_scale
            # x / scale can overflow (|scale| < 1) or underflow onto a support edge.
            valid = _and(valid, np.isfinite(y).all(axis=0))
        return value, valid


_FAMILIES = {Uniform: Uniform, Normal: Normal, TruncNormal: Normal, LogNormal: LogNormal,
             HalfNormal: HalfNormal, StudentT: StudentT}  # fmt: skip


class CompiledPrior:
    """``Prior.log_prob`` of fixed sampled columns, as one vectorised function.

    Parameters
    ----------
    prior : Prior
    names : sequence of str
        The sampled parameters, in the order of the rows of the array passed to
        :meth:`__call__` (a subset of the prior's free parameters). Every fixed
        parameter of the prior takes its fixed value, as ``LogPosterior`` does.

    Raises
    ------
    bayes_tactile.inference.priors.PriorError
        A name the prior does not define, or one that it fixes.

    Notes
    -----
    Marginals of the same registry family are evaluated as one block; the
    per-marginal values are then added in the canonical order (a reduction over
    rows, sequential in numpy), as ``Prior.log_prob`` adds them. Finiteness,
    positivity of ``q``, ``sigma_*``, ``nu_*`` and the closed support of an affine
    marginal are one comparison of the whole ``(ndim, walkers)`` array with
    per-row bounds.
    """

    def __init__(self, prior: Prior, names: Sequence[str]) -> None:
        names = tuple(names)
        unknown = [n for n in names if n not in prior.parameters]
        if unknown:
            raise _priors.PriorError(
                f"{prior.source}: parameter(s) {unknown} are not defined by this prior; it has "
                f"{list(prior.parameters)}"
            )
        fixed = prior.fixed_values
        clash = [n for n in names if n in fixed]
        if clash:
            raise _priors.PriorError(f"{prior.source}: {clash} are fixed by the prior, not sampled")
        self.names = names
        self.ndim = len(names)
        index = {n: i for i, n in enumerate(names)}
        # Canonical order, as Prior.log_prob adds the marginals. A fixed parameter at
        # its own value contributes log mass 0, so only sampled ones are kept.
        order = [n for n in prior.parameters if n in index]
        self._order = np.array([index[n] for n in order], dtype=np.intp)
        self._identity_order = bool(np.array_equal(self._order, np.arange(self.ndim)))
        groups: dict[type, tuple[list[int], list[Distribution], list[float]]] = {}
        self._generic: list[tuple[int, Term]] = []
        lo_open = np.full(self.ndim, -np.inf)
        lo_closed = np.full(self.ndim, -np.inf)
        hi_closed = np.full(self.ndim, np.inf)
        plain_support: dict[int, tuple[float, bool, float]] = {}
        for name in order:
            i, dist = index[name], prior.parameters[name]
            base, scale = dist, 1.0
            if type(dist) is Affine and type(dist.base) in _FAMILIES:
                base, scale = dist.base, dist.scale
                lo_closed[i], hi_closed[i] = dist.support
            elif type(dist) in _FAMILIES:
                plain_support[i] = _Family.support(dist)
            if type(base) in _FAMILIES:
                rows, dists, scales = groups.setdefault(_FAMILIES[type(base)], ([], [], []))
                rows.append(i)
                dists.append(base)
                scales.append(scale)
            else:
                self._generic.append((i, compile_marginal(dist)))
            if name in POSITIVE_PARAMETERS:
                lo_open[i] = 0.0
        self._families = [_Family(cls, *group) for cls, group in groups.items()]
        # The supports of plain marginals of families without affine rows join the
        # comparison of the whole array (with affine rows the family checks on y).
        for family in self._families:
            if family.affine:
                continue
            for i in family.rows.tolist():
                lo, is_open, hi = plain_support[i]
                if is_open:
                    lo_open[i] = max(lo_open[i], lo)
                else:
                    lo_closed[i] = max(lo_closed[i], lo)
                hi_closed[i] = min(hi_closed[i], hi)
        # x > lo_open implies x >= lo_closed when lo_open >= lo_closed: drop the latter.
        lo_closed[lo_open >= lo_closed] = -np.inf
        # (x > lo_open) & (x < inf) is finiteness plus positivity in one pass.
        self._lo_open = lo_open[:, None]
        self._closed = (
            (lo_closed[:, None], hi_closed[:, None])
            if np.isfinite(lo_closed).any() or np.isfinite(hi_closed).any()
            else None
        )
        # The fixed values are finite, and positive where they must be (checked by
        # Prior); what remains of the admissibility test is mu0 = C1 - C2 > 0.
        self._c1 = index.get("C1"), float(fixed.get("C1", math.nan))
        self._c2 = index.get("C2"), float(fixed.get("C2", math.nan))

    @staticmethod
    def _value(columns: Array, ref: tuple[int | None, float]) -> Array | float:
        i, value = ref
        return columns[i] if i is not None else value

    def evaluate(self, columns: Array) -> Array:
        """As :meth:`__call__`, without setting the floating-point error state."""
        m = columns.shape[1]
        valid = ((columns > self._lo_open) & (columns < np.inf)).all(axis=0)
        if self._closed is not None:
            lower, upper = self._closed
            valid &= ((columns >= lower) & (columns <= upper)).all(axis=0)
        valid &= np.asarray(self._value(columns, self._c1) - self._value(columns, self._c2) > 0)
        terms = np.empty((self.ndim, m))
        for family in self._families:
            value, ok = family(columns)
            terms[family.rows] = value
            if ok is not None:
                valid &= ok
        for i, term in self._generic:
            value, ok = term(columns[i])
            terms[i] = value
            if ok is not None:
                valid &= ok
        if self.ndim == 0:
            total = np.zeros(m)
        elif self.ndim == 1:
            total = terms[0]
        else:
            total = (terms if self._identity_order else terms[self._order]).sum(axis=0)
        out = np.where(valid, total, -np.inf)
        if self._generic:
            out[np.isnan(out)] = -np.inf
        return out

    def __call__(self, columns: Array) -> Array:
        """Log prior of ``columns`` (ndim, walkers): shape (walkers,), -inf never NaN."""
        columns = np.ascontiguousarray(columns, dtype=float)
        with np.errstate(all="ignore"):
            return self.evaluate(columns)


def compile_prior(prior: object, names: Sequence[str]) -> CompiledPrior | None:
    """Compile ``prior`` for the sampled ``names``, or None when it cannot be.

    Only a :class:`~bayes_tactile.inference.priors.Prior` whose ``log_prob`` is the library's
    own is compiled; anything else (a duck-typed prior, a subclass that redefines
    the density) is left to its own ``log_prob``.

    Parameters
    ----------
    prior : Prior or object
    names : sequence of str
        Sampled parameters, in column order.

    Returns
    -------
    CompiledPrior or None
    """
    if not isinstance(prior, Prior):
        return None
    cls = type(prior)
    if cls.log_prob is not Prior.log_prob or cls._admissible is not Prior._admissible:
        return None
    if any(n not in prior.parameters or n in prior.fixed_values for n in names):
        return None
    return CompiledPrior(prior, names)
