"""The joint prior: the product of the marginals restricted to the physical region."""

from __future__ import annotations

import dataclasses
import functools
import math
import numbers
from collections.abc import Callable, Iterable, Mapping, Sequence
from types import MappingProxyType
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import integrate, special

from bayes_tactile.inference.priors.distributions import (
    Affine,
    Distribution,
    Fixed,
    Normal,
    PriorError,
    affine,
    check_rng,
)
from bayes_tactile.inference.priors.registry import (
    ALIASES,
    DESCRIPTIONS,
    PARAMETERS,
    POSITIVE_PARAMETERS,
    REQUIRED,
    SI_UNITS,
    UNITS,
)

#: Below this prior probability of mu0 = C1 - C2 > 0 a prior is refused: sampling by
#: rejection would be hopeless, and such a prior contradicts the physics it encodes.
MIN_CONSTRAINT_PROBABILITY = 1e-4
#: The smallest positive double: ``y >= TINY`` is ``y > 0``.
_TINY = float(np.nextafter(0.0, 1.0))


def _quadrature_probability(c1: Distribution, c2: Distribution) -> float:
    """``P(C1 - C2 > 0) = integral_0^1 (1 - cdf_C1(ppf_C2(u))) du`` by adaptive quadrature."""

    def integrand(u: float) -> float:
        return float(1.0 - c1.cdf(c2.ppf(u)))

    # full_output also keeps quad's accuracy warnings out of the caller's way.
    return float(
        integrate.quad(integrand, 0.0, 1.0, limit=200, epsabs=1e-12, epsrel=1e-10, full_output=1)[0]
    )


@dataclasses.dataclass(frozen=True)
class _Layout:
    """How :meth:`Prior.log_density` reads the columns ``names`` of an ``(n, ndim)`` array."""

    scale: NDArray[np.float64] | None  # None: every scale is 1
    log_jacobian: float  # -sum log|scale|
    lower: NDArray[np.float64]
    upper: NDArray[np.float64] | None  # None: every upper end is +inf
    x_lower: NDArray[np.float64] | None  # None: no scale
    x_upper: NDArray[np.float64] | None
    blocks: tuple[tuple[Callable[..., Any], NDArray[np.intp], dict[str, Any]], ...]
    #: (column or None, fixed value) of C1 and C2, or None when mu0 > 0 is not tested.
    mu0: tuple[int | None, float, int | None, float] | None


def _layout(prior: Prior, names: tuple[str, ...]) -> _Layout:
    unknown = [n for n in names if n not in prior.parameters]
    if unknown or len(set(names)) != len(names):
        raise PriorError(
            f"{prior.source}: parameter(s) {unknown or list(names)} are not defined by this "
            f"prior or repeated; it has {list(prior.parameters)}"
        )
    scale, lower, upper = np.ones(len(names)), np.empty(len(names)), np.empty(len(names))
    x_lower, x_upper = np.empty(len(names)), np.empty(len(names))
    groups: dict[type[Distribution], tuple[list[int], list[Distribution]]] = {}
    for i, name in enumerate(names):
        dist = prior.parameters[name]
        base = dist.base if isinstance(dist, Affine) else dist
        scale[i] = dist.scale if isinstance(dist, Affine) else 1.0
        lo, hi = base.support
        lower[i] = np.nextafter(lo, np.inf) if base.lower_open else lo
        upper[i] = hi
        x_lower[i], x_upper[i] = dist.support
        if dist.lower_open:
            x_lower[i] = np.nextafter(x_lower[i], np.inf)
        if base.lower_open and scale[i] < 0:  # the open end maps onto the upper one
            x_upper[i] = np.nextafter(x_upper[i], -np.inf)
        if name in POSITIVE_PARAMETERS:
            if scale[i] > 0:
                lower[i] = max(lower[i], _TINY)
            else:
                upper[i] = min(upper[i], -_TINY)
        columns, dists = groups.setdefault(type(base), ([], []))
        columns.append(i)
        dists.append(base)
    blocks = tuple(
        (
            cls.log_density,
            np.array(columns, dtype=np.intp),
            {k: np.array([d.parameters()[k] for d in dists]) for k in dists[0].parameters()},
        )
        for cls, (columns, dists) in groups.items()
    )
    fixed = prior.fixed_values
    mu0 = None
    if all(n in names or n in fixed for n in ("C1", "C2")):
        i1, i2 = (names.index(n) if n in names else None for n in ("C1", "C2"))
        mu0 = (i1, fixed.get("C1", math.nan), i2, fixed.get("C2", math.nan))
    scaled = not np.all(scale == 1.0)
    return _Layout(
        scale=scale if scaled else None,
        log_jacobian=-float(np.sum(np.log(np.abs(scale)))),
        lower=lower,
        upper=None if np.all(upper == np.inf) else upper,
        x_lower=x_lower if scaled else None,
        x_upper=x_upper if scaled else None,
        blocks=blocks,
        mu0=mu0,
    )


@dataclasses.dataclass(frozen=True)
class PriorEntry:
    """One parameter table as written in the file, for reports."""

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
    """The joint prior: independent marginals restricted to ``mu0 = C1 - C2 > 0``."""

    source: str
    parameters: Mapping[str, Distribution]
    metadata: Mapping[str, str] = dataclasses.field(default_factory=dict)
    entries: Mapping[str, PriorEntry] = dataclasses.field(default_factory=dict)
    sha256: str = ""
    #: The layouts of :meth:`log_density`, per tuple of column names.
    _layouts: dict[tuple[str, ...], _Layout] = dataclasses.field(
        default_factory=dict, init=False, repr=False
    )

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
        """Check that the prior defines every parameter in ``names``."""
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
                f'"halfnormal", sigma = ..., unit = "{units}" ({DESCRIPTIONS[first]})'
            )

    @functools.cached_property
    def constraint_probability(self) -> float:
        """``P(C1 - C2 > 0)`` under the product of the two marginals."""
        c1, c2 = self.parameters["C1"], self.parameters["C2"]
        with np.errstate(all="ignore"):
            if isinstance(c2, Fixed):
                return float(1.0 - c1.cdf(c2.value))
            if isinstance(c1, Fixed):
                return float(c2.cdf(c1.value))
            # The registry's normal exactly (a subclass may change its cdf).
            if type(c1) is Normal and type(c2) is Normal:
                value = special.ndtr((c1.mu - c2.mu) / math.hypot(c1.sigma, c2.sigma))
            else:
                value = _quadrature_probability(c1, c2)
        return float(min(max(value, 0.0), 1.0)) if math.isfinite(value) else math.nan

    def admissible(self, values: Mapping[str, NDArray[np.float64]]) -> NDArray[np.bool_]:
        """Where ``values`` lie in the physical region, a boolean array."""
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

    def log_density(self, x: ArrayLike, names: Sequence[str] | None = None) -> NDArray[np.float64]:
        """The joint log prior density (up to the constant ``-log P(mu0 > 0)``)."""
        names = self.names if names is None else tuple(names)
        layout = self._layouts.get(names)
        if layout is None:
            layout = self._layouts[names] = _layout(self, names)
        x = np.asarray(x, dtype=float)
        with np.errstate(all="ignore"):
            y = x if layout.scale is None else x / layout.scale
            ok = y >= layout.lower
            if layout.upper is not None:
                ok &= y <= layout.upper
            if layout.x_lower is not None:
                ok &= (x >= layout.x_lower) & (x <= layout.x_upper)
            ok = np.logical_and.reduce(ok, axis=-1)
            if layout.mu0 is not None:
                i1, v1, i2, v2 = layout.mu0
                c1 = x[..., i1] if i1 is not None else v1
                ok &= c1 > (x[..., i2] if i2 is not None else v2)
            total = np.full(ok.shape, layout.log_jacobian)
            for log_density, columns, parameters in layout.blocks:
                total += log_density(y[..., columns], **parameters).sum(axis=-1)
            return np.where(ok, total, -np.inf)

    def log_prob(self, values: Mapping[str, ArrayLike]) -> NDArray[np.float64]:
        """:meth:`log_density` of a mapping of names to arrays that broadcast together."""
        unknown = sorted(set(values) - set(self.parameters))
        if unknown:
            raise PriorError(
                f"{self.source}: log_prob got parameter(s) {unknown} that this prior does not "
                f"define; it has {list(self.parameters)}"
            )
        names = tuple(n for n in self.parameters if n in values)
        try:
            arrays = np.broadcast_arrays(*(np.asarray(values[n], dtype=float) for n in names))
        except ValueError:
            shapes = {n: np.shape(values[n]) for n in names}
            raise PriorError(
                f"{self.source}: log_prob values do not broadcast together: {shapes}"
            ) from None
        if not names:
            return np.zeros(())
        return self.log_density(np.stack(arrays, axis=-1), names)

    def sample(self, rng: np.random.Generator, n: int) -> dict[str, NDArray[np.float64]]:
        """Draw ``n`` independent samples from the restricted prior, by rejection."""
        check_rng(rng)
        if isinstance(n, bool) or not isinstance(n, numbers.Integral) or n < 0:
            raise ValueError(f"n = {n!r}: must be a non-negative integer")
        n = int(n)
        free = self.free_names
        out = {name: np.empty(n) for name in free}
        filled = drawn = accepted = 0
        p = max(self.constraint_probability, MIN_CONSTRAINT_PROBABILITY)
        while filled < n:
            batch = min(int(math.ceil((n - filled) / p * 1.1)) + 16, 10_000_000)
            draws = {name: np.asarray(self.parameters[name].sample(rng, batch)) for name in free}
            keep = np.flatnonzero(self.admissible(draws))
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
        """Return one parameter's marginal before the ``mu0 > 0`` restriction, SI units."""
        if name in ALIASES:
            canonical, factor = ALIASES[name]
            return affine(self.parameters[canonical], 1.0 / factor)
        if name not in self.parameters:
            raise PriorError(
                f"{self.source}: no parameter {name!r} in this prior; it has "
                f"{list(self.parameters)} (and C10, C01)"
            )
        return self.parameters[name]

    def to_dict(self) -> dict[str, Any]:
        """Describe the prior for reports, JSON-ready."""

        def finite_or_none(value: float) -> float | None:
            value = float(value)
            return value if math.isfinite(value) else None

        parameters: dict[str, Any] = {}
        for name, dist in self.parameters.items():
            entry = self.entries.get(name)
            if entry is None:  # a prior built in code: its SI parameters as written
                base = dist.base if isinstance(dist, Affine) else dist
                written = {} if isinstance(dist, Affine) else dist.parameters()
                entry = PriorEntry(name, name, base.kind, SI_UNITS.get(name, "1"), written, written)
            lo, hi = dist.support
            parameters[name] = {
                "name": name,
                "table": entry.table,
                "description": DESCRIPTIONS[name],
                "fixed": isinstance(dist, Fixed),
                "distribution": entry.distribution,
                "unit": entry.unit,
                "si_unit": SI_UNITS.get(name, "1"),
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
