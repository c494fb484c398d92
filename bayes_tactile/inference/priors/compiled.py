"""The joint prior compiled once into a vectorised evaluator over sampler columns.

:meth:`~bayes_tactile.inference.priors.Prior.log_prob` is general: a mapping of names
to arrays, and per marginal a boolean mask of the valid entries, a gather, the
density on the gathered values and a scatter back. That costs about a hundred
microseconds per call whatever the number of walkers, and emcee calls the
log-posterior tens of thousands of times. :func:`compile_prior` reads the prior once
and returns a function of a ``(ndim, walkers)`` array that evaluates the marginals of
each family on whole columns, combines the support, finiteness, positivity and
``mu0 = C1 - C2 > 0`` conditions into one mask and applies it once.

Each family's block calls the family's own
:meth:`~bayes_tactile.inference.priors.Distribution.log_density`, with the constants of
its marginals (:attr:`~bayes_tactile.inference.priors.Distribution.constants`) stacked
as ``(k, 1)`` columns, except the four quadratic families (plain ``Normal``,
``TruncNormal``, ``HalfNormal``, ``LogNormal``, all the marginals of the shipped priors):
a call costs about one microsecond per numpy operation whatever the number of
walkers, and evaluated family by family they take some thirty operations, so
``_Quadratic`` evaluates all of them at once on the whole array. It calls
:func:`~bayes_tactile.inference.priors.distributions.quadratic_log_density`, the
kernel that those four families' ``log_density`` call with their own constants,
with per-row constants (an operation that is the identity on a row, such as
``- 0.0``, stands in where a family has none): the densities are written only
there, and this module keeps the broadcast constants and the row layout.
tests/test_speed_equivalence.py checks the result bit for bit against
``Prior.log_prob`` (which calls each family's ``log_density``) for priors with every
family, on hostile values. The marginals are added in the canonical order, so on
the valid entries the result equals ``Prior.log_prob`` bit for bit; the invalid
entries are ``-inf`` in both.

A distribution outside the registry (a user subclass) keeps its own ``logpdf``; a
prior object that is not a :class:`~bayes_tactile.inference.priors.Prior` is not
compiled (:func:`compile_prior` returns None and the caller uses ``prior.log_prob``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from bayes_tactile.inference.priors.distributions import (
    HALF_LOG_2PI,
    Affine,
    Distribution,
    HalfNormal,
    LogNormal,
    Normal,
    PriorError,
    StudentT,
    TruncNormal,
    Uniform,
    quadratic_log_density,
)
from bayes_tactile.inference.priors.joint import Prior
from bayes_tactile.inference.priors.registry import POSITIVE_PARAMETERS

__all__ = ["CompiledPrior", "compile_prior"]

Array = NDArray[np.float64]

#: Families evaluated as blocks of rows (exact types: a subclass may change the density).
FAMILIES = (Uniform, Normal, TruncNormal, LogNormal, HalfNormal, StudentT)
#: Families whose plain marginals ``_Quadratic`` evaluates together.
QUADRATIC = (Normal, TruncNormal, HalfNormal, LogNormal)
#: Per-row constants are kept broadcast to (ndim, walkers) for up to this many walkers
#: and this many distinct walker counts (a lockstep run sends about ten: every
#: combination of the ensembles' moves per sub-step).
_CACHED_WALKERS = 512
_CACHED_SIZES = 32


def _runs(rows: list[int]) -> list[tuple[int, int]]:
    """Sorted row indices as ``(start, stop)`` runs of consecutive rows."""
    runs: list[tuple[int, int]] = []
    for i in sorted(rows):
        if runs and runs[-1][1] == i:
            runs[-1] = (runs[-1][0], i + 1)
        else:
            runs.append((i, i + 1))
    return runs


def _and(a: NDArray[np.bool_] | None, b: NDArray[np.bool_] | None) -> NDArray[np.bool_] | None:
    if a is None:
        return b
    if b is None:
        return a
    return a & b


class _Family:
    """The marginals of one family (plain or through Affine), evaluated as one block.

    Rows of the ``(ndim, walkers)`` array that share a family are gathered into a
    ``(k, walkers)`` block and the family's ``log_density`` is evaluated once for
    all of them, with per-row constants as ``(k, 1)`` columns. An affine row is
    ``Affine.logpdf``: ``y = x / scale``, the density of ``y``, then
    ``- log|scale|``; when the block has affine rows a plain row gets scale 1 and
    ``- 0.0``, which leave its values unchanged.
    """

    def __init__(
        self,
        cls: type[Distribution],
        rows: list[int],
        dists: list[Distribution],
        scales: list[float],
    ) -> None:
        self.cls = cls
        self.rows = np.array(rows, dtype=np.intp)
        self.affine = any(s != 1.0 for s in scales)
        self.scale = np.array(scales)[:, None]
        self.log_abs_scale = np.array([math.log(abs(s)) for s in scales])[:, None]
        self.constants = {
            key: np.array([d.constants[key] for d in dists], dtype=float)[:, None]
            for key in dists[0].constants
        }
        # The base supports, checked here on y = x / scale when the block is affine
        # (otherwise the caller checks them on x with the whole array).
        ends = [d.support for d in dists]
        self.lower = np.array([lo for lo, _ in ends])[:, None]
        self.upper = np.array([hi for _, hi in ends])[:, None]

    def __call__(self, columns: Array) -> tuple[Array, NDArray[np.bool_] | None]:
        """``(k, walkers)`` log densities and a ``(walkers,)`` validity mask (or None)."""
        x = columns[self.rows]
        if not self.affine:
            return self.cls.log_density(x, **self.constants), None
        y = x / self.scale
        value = self.cls.log_density(y, **self.constants) - self.log_abs_scale
        above = (y > self.lower) if self.cls.lower_open else (y >= self.lower)
        # x / scale can overflow (|scale| < 1) or underflow onto a support edge.
        valid = (above & (y <= self.upper) & np.isfinite(y)).all(axis=0)
        return value, valid


class _Quadratic:
    """The plain quadratic marginals, all rows of the ``(ndim, walkers)`` array at once.

    One call of :func:`~bayes_tactile.inference.priors.distributions.quadratic_log_density`,
    the sequence of operations that each of the four families' ``log_density`` is,
    with per-row constants ``c``, ``sigma``, ``a``, ``b`` and ``log_mass`` (0 off the
    TruncNormal rows, None without any): the LogNormal rows are passed as runs of
    consecutive rows (slices: no gather, and the logarithm sees contiguous rows as the
    family's own block does). Rows of other families get neutral constants and are
    overwritten by the caller. The constants are broadcast to ``(ndim, walkers)`` once
    per number of walkers (an operation on equal shapes costs half one that broadcasts
    a column).
    """

    def __init__(self, ndim: int, dists: dict[int, Distribution]) -> None:
        c, sigma, a, b = np.zeros(ndim), np.ones(ndim), np.zeros(ndim), np.zeros(ndim)
        log_mass = np.zeros(ndim)
        log_rows = []
        for i, d in dists.items():
            k = d.constants
            sigma[i] = k["sigma"]
            if type(d) is HalfNormal:
                a[i] = -k["log_norm"]  # as HalfNormal.log_density passes it
                continue
            c[i] = k["log_median"] if type(d) is LogNormal else k["mu"]
            a[i], b[i] = k["log_sigma"], HALF_LOG_2PI
            if type(d) is LogNormal:
                log_rows.append(i)
            elif type(d) is TruncNormal:
                log_mass[i] = k["log_mass"]
        rows = [c, sigma, a, b]
        if any(type(d) is TruncNormal for d in dists.values()):
            rows.append(log_mass)
        self.rows = tuple(v[:, None] for v in rows)
        self.log_runs = [slice(lo, hi) for lo, hi in _runs(log_rows)]

    def __call__(self, columns: Array, full: dict[int, tuple[Array | None, ...]]) -> Array:
        """``(ndim, walkers)`` log densities of the quadratic rows (others: garbage).

        ``full`` caches the constants broadcast to ``(ndim, walkers)`` per number of
        walkers.
        """
        m = columns.shape[1]
        constants = full.get(m)
        if constants is None:
            constants = tuple(
                np.ascontiguousarray(np.broadcast_to(v, columns.shape)) for v in self.rows
            )
            if len(constants) == 4:
                constants += (None,)  # no TruncNormal row: no - log_mass
            if m <= _CACHED_WALKERS and len(full) < _CACHED_SIZES:
                full[m] = constants
        c, sigma, a, b, log_mass = constants
        return quadratic_log_density(columns, c, sigma, a, b, log=self.log_runs, log_mass=log_mass)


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
    PriorError
        A name the prior does not define, or one that it fixes.

    Notes
    -----
    Marginals of the same family are evaluated as one block (the quadratic
    families as one, ``_Quadratic``); the per-marginal values are then added
    in the canonical order (a reduction over rows, sequential in numpy for two or
    more walkers), as ``Prior.log_prob`` adds them. Positivity of ``q``,
    ``sigma_*``, ``nu_*`` and the closed support of an affine marginal are one
    comparison of the whole ``(ndim, walkers)`` array with per-row bounds.
    """

    def __init__(self, prior: Prior, names: Sequence[str]) -> None:
        names = tuple(names)
        unknown = [n for n in names if n not in prior.parameters]
        if unknown:
            raise PriorError(
                f"{prior.source}: parameter(s) {unknown} are not defined by this prior; it has "
                f"{list(prior.parameters)}"
            )
        fixed = prior.fixed_values
        clash = [n for n in names if n in fixed]
        if clash:
            raise PriorError(f"{prior.source}: {clash} are fixed by the prior, not sampled")
        self.names = names
        self.ndim = len(names)
        index = {n: i for i, n in enumerate(names)}
        # Canonical order, as Prior.log_prob adds the marginals. A fixed parameter at
        # its own value contributes log mass 0, so only sampled ones are kept.
        order = [n for n in prior.parameters if n in index]
        self._order = np.array([index[n] for n in order], dtype=np.intp)
        self._identity_order = bool(np.array_equal(self._order, np.arange(self.ndim)))
        groups: dict[type, tuple[list[int], list[Distribution], list[float]]] = {}
        self._generic: list[tuple[int, Distribution]] = []
        lo_open = np.full(self.ndim, -np.inf)
        lo_closed = np.full(self.ndim, -np.inf)
        hi_closed = np.full(self.ndim, np.inf)
        plain: dict[int, Distribution] = {}
        quadratic: dict[int, Distribution] = {}
        for name in order:
            i, dist = index[name], prior.parameters[name]
            base, scale = dist, 1.0
            if type(dist) is Affine and type(dist.base) in FAMILIES:
                base, scale = dist.base, dist.scale
                lo_closed[i], hi_closed[i] = dist.support
            elif type(dist) in FAMILIES:
                plain[i] = dist
            if type(dist) in QUADRATIC:
                quadratic[i] = dist
            elif type(base) in FAMILIES:
                rows, dists, scales = groups.setdefault(type(base), ([], [], []))
                rows.append(i)
                dists.append(base)
                scales.append(scale)
            else:
                self._generic.append((i, dist))
            if name in POSITIVE_PARAMETERS:
                lo_open[i] = 0.0
        self._families = [_Family(cls, *group) for cls, group in groups.items()]
        self._quadratic = _Quadratic(self.ndim, quadratic) if quadratic else None
        # Per number of walkers: constants and bounds broadcast to (ndim, walkers).
        self._full_constants: dict[int, tuple[Array | None, ...]] = {}
        self._bounds: dict[int, tuple[Array, ...]] = {}
        # The supports of plain marginals of families without affine rows join the
        # comparison of the whole array (with affine rows the family checks on y).
        own_rows = [family.rows.tolist() for family in self._families if not family.affine]
        for rows in [list(quadratic), *own_rows]:
            for i in rows:
                lo, hi = plain[i].support
                if plain[i].lower_open:
                    lo_open[i] = max(lo_open[i], lo)
                else:
                    lo_closed[i] = max(lo_closed[i], lo)
                hi_closed[i] = min(hi_closed[i], hi)
        # x > lo_open implies x >= lo_closed when lo_open >= lo_closed: drop the latter.
        lo_closed[lo_open >= lo_closed] = -np.inf
        # x > lo_open is positivity and excludes NaN and -inf. x < inf is tested only
        # with generic rows: every registry density is -inf at x = +inf or has a finite
        # upper end (Uniform, a closed bound above), none is +inf at a finite x, so an
        # x = +inf that passes the other tests leaves a sum of -inf, and the result is
        # -inf either way (tests/test_speed_equivalence.py, hostile values).
        self._lo_open = lo_open[:, None]
        self._closed = (
            (lo_closed[:, None], hi_closed[:, None])
            if np.isfinite(lo_closed).any() or np.isfinite(hi_closed).any()
            else None
        )
        # The fixed values are finite, and positive where they must be (checked by
        # Prior); what remains of the admissibility test is mu0 = C1 - C2 > 0.
        # As Prior.log_prob, the restriction applies when both are sampled or fixed.
        self._c1 = index.get("C1"), float(fixed.get("C1", math.nan))
        self._c2 = index.get("C2"), float(fixed.get("C2", math.nan))
        self._mu0 = all(
            i is not None or "C" + n in fixed for n, (i, _) in (("1", self._c1), ("2", self._c2))
        )
        # Tested as C1 > C2: C1 - C2 > 0 is that for every pair of doubles (with gradual
        # underflow the difference of unequal finite numbers is never 0; inf - inf and
        # NaN fail both).

    @staticmethod
    def _value(columns: Array, ref: tuple[int | None, float]) -> Array | float:
        i, value = ref
        return columns[i] if i is not None else value

    def evaluate(self, columns: Array) -> Array:
        """As :meth:`__call__`, without setting the floating-point error state.

        ``columns`` must be C-contiguous (``__call__`` makes it so): the logarithms
        then see contiguous rows, as the family blocks do.
        """
        m = columns.shape[1]
        bounds = self._bounds.get(m)
        if bounds is None:
            bounds = tuple(
                np.ascontiguousarray(np.broadcast_to(v, columns.shape))
                for v in (self._lo_open, *(self._closed or ()))
            )
            if m <= _CACHED_WALKERS and len(self._bounds) < _CACHED_SIZES:
                self._bounds[m] = bounds
        ok = np.greater(columns, bounds[0])
        if self._generic:
            ok &= np.less(columns, np.inf)
        if self._closed is not None:
            ok &= np.greater_equal(columns, bounds[1])
            ok &= np.less_equal(columns, bounds[2])
        valid = np.logical_and.reduce(ok, axis=0)
        if self._mu0:
            valid &= np.greater(self._value(columns, self._c1), self._value(columns, self._c2))
        if self._quadratic is not None:
            terms = self._quadratic(columns, self._full_constants)
        else:
            terms = np.empty((self.ndim, m))
        for family in self._families:
            value, family_ok = family(columns)
            terms[family.rows] = value
            if family_ok is not None:
                valid &= family_ok
        for i, dist in self._generic:
            # Distribution.logpdf is -inf outside the support and never NaN.
            terms[i] = dist.logpdf(columns[i])
        if self.ndim == 0:
            total = np.zeros(m)
        elif self.ndim == 1:
            total = terms[0]
        else:
            total = np.add.reduce(terms if self._identity_order else terms[self._order], axis=0)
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

    Only a :class:`~bayes_tactile.inference.priors.Prior` whose ``log_prob`` is the
    library's own is compiled; anything else (a duck-typed prior, a subclass that
    redefines the density) is left to its own ``log_prob``.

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
    if cls.log_prob is not Prior.log_prob or cls.admissible is not Prior.admissible:
        return None
    if any(n not in prior.parameters or n in prior.fixed_values for n in names):
        return None
    return CompiledPrior(prior, names)
