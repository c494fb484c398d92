"""Measurement models for force and capacitance: the likelihood's configuration and maths.

Each observable (``F``, ``dC``) has its own :class:`ObservableLikelihood`:

* ``family``: ``"normal"`` or ``"student_t"`` (heavy tails; a point like Table 1's
  90 um force, docs/paper.md §8, is down-weighted instead of dragging mu0);
* ``noise``: ``"absolute"`` (sd ``sigma`` in the observable's unit) or
  ``"proportional"`` (sd ``sigma_rel * |model|``);
* ``sigma``: ``"sampled"`` (a parameter with a prior) or a fixed value, for a user
  who knows the instrument's precision;
* ``nu`` (Student-t only): a fixed number of degrees of freedom or ``"sampled"``.

Noise-parameter names: ``sigma_F`` [N] / ``sigma_F_rel`` [-], ``nu_F``;
``sigma_dC`` [F] / ``sigma_dC_rel`` [-], ``nu_dC``. Pure numpy (``scipy.special``
only for a sampled ``nu``).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from bayes_tactile.io.errors import UserError
from bayes_tactile.physics import units

__all__ = [
    "ObservableLikelihood",
    "LikelihoodConfig",
    "LikelihoodError",
    "likelihood_from_mapping",
    "DEFAULT_LIKELIHOOD",
    "log_density",
    "prepared_log_density",
    "PreparedLogDensity",
]

OBSERVABLES = ("F", "dC")
_UNITS = {"F": units.FORCE, "dC": units.CAPACITANCE}
_LOG_SQRT_2PI = 0.5 * math.log(2.0 * math.pi)
#: Largest (walkers, n) array of observations kept broadcast per shape (128 KiB), and
#: how many shapes (a lockstep run sends about ten numbers of walkers).
_CACHED_ELEMENTS = 1 << 14
_CACHED_SHAPES = 32


class LikelihoodError(UserError, ValueError):
    """An invalid likelihood specification (names the source, key and allowed values)."""


@dataclasses.dataclass(frozen=True)
class ObservableLikelihood:
    """Noise model of one observable.

    Attributes
    ----------
    observable : {"F", "dC"}
    family : {"normal", "student_t"}
    noise : {"absolute", "proportional"}
    sigma : float or None
        Fixed noise scale (SI for absolute noise, a fraction for proportional), or
        None when sampled.
    nu : float or None
        Student-t degrees of freedom when fixed; None when sampled or for "normal".
    nu_sampled : bool
    """

    observable: str
    family: str = "normal"
    noise: str = "absolute"
    sigma: float | None = None
    nu: float | None = None
    nu_sampled: bool = False

    def __post_init__(self) -> None:
        if self.observable not in OBSERVABLES:
            raise LikelihoodError(f"observable {self.observable!r}; allowed: {list(OBSERVABLES)}")
        if self.family not in ("normal", "student_t"):
            raise LikelihoodError(
                f"likelihood.{self.observable}.family = {self.family!r}; "
                "allowed: 'normal', 'student_t'"
            )
        if self.noise not in ("absolute", "proportional"):
            raise LikelihoodError(
                f"likelihood.{self.observable}.noise = {self.noise!r}; "
                "allowed: 'absolute', 'proportional'"
            )
        if self.sigma is not None and not (math.isfinite(self.sigma) and self.sigma > 0):
            raise LikelihoodError(
                f"likelihood.{self.observable}.sigma = {self.sigma!r}; must be positive and finite"
            )
        if self.family == "student_t":
            if not self.nu_sampled and (
                self.nu is None or not (math.isfinite(self.nu) and self.nu > 0)
            ):
                raise LikelihoodError(
                    f"likelihood.{self.observable}.nu = {self.nu!r}; "
                    "Student-t needs nu > 0 or 'sampled'"
                )
        elif self.nu is not None or self.nu_sampled:
            raise LikelihoodError(
                f"likelihood.{self.observable}.nu is set but family is 'normal'; "
                "nu needs 'student_t'"
            )

    @property
    def sigma_name(self) -> str:
        """Name of the noise-scale parameter (``sigma_F``, ``sigma_dC_rel``, ...)."""
        return f"sigma_{self.observable}" + ("_rel" if self.noise == "proportional" else "")

    @property
    def nu_name(self) -> str:
        """Name of the degrees-of-freedom parameter (``nu_F`` or ``nu_dC``)."""
        return f"nu_{self.observable}"

    def sampled_parameters(self) -> tuple[str, ...]:
        """Noise parameters this observable needs from the prior."""
        names = []
        if self.sigma is None:
            names.append(self.sigma_name)
        if self.family == "student_t" and self.nu_sampled:
            names.append(self.nu_name)
        return tuple(names)

    def describe(self) -> str:
        """One line for reports, e.g. ``F: Student-t (nu = 4), absolute noise, sigma sampled``."""
        family = "Gaussian" if self.family == "normal" else "Student-t"
        if self.family == "student_t":
            family += " (nu sampled)" if self.nu_sampled else f" (nu = {self.nu:g})"
        sigma = "sigma sampled" if self.sigma is None else f"sigma fixed at {self.sigma:.4g}"
        return f"{self.observable}: {family}, {self.noise} noise, {sigma}"

    def to_dict(self) -> dict[str, Any]:
        """Plain dict (for configs and reports)."""
        return dataclasses.asdict(self)


@dataclasses.dataclass(frozen=True)
class LikelihoodConfig:
    """The joint likelihood: one :class:`ObservableLikelihood` per observable used.

    An empty ``observables`` switches the likelihood off (the posterior is the prior).
    """

    observables: tuple[ObservableLikelihood, ...]

    def names(self) -> tuple[str, ...]:
        """Return the observables used, in order."""
        return tuple(o.observable for o in self.observables)

    def get(self, observable: str) -> ObservableLikelihood | None:
        """Return the model of ``observable``, or None when it is not used."""
        for o in self.observables:
            if o.observable == observable:
                return o
        return None

    def sampled_parameters(self) -> tuple[str, ...]:
        """Noise parameters needed from the prior, in a fixed order."""
        return tuple(p for o in self.observables for p in o.sampled_parameters())

    def to_dict(self) -> dict[str, Any]:
        """Plain dict, keyed by observable."""
        return {o.observable: o.to_dict() for o in self.observables}


#: The default for the paper's five points (README, "Why this likelihood"): the force
#: has one suspicious point (90 um, docs/paper.md §8), so a Student-t with nu = 4
#: (finite variance, heavy tails) keeps it from dragging mu0; nu is fixed because five
#: points cannot determine a tail weight. The capacitance points sit on a smooth trend
#: and are modelled as Gaussian. Both noise scales are unknown and sampled; absolute
#: noise, since the instrument's error is not known to scale with the signal.
DEFAULT_LIKELIHOOD = LikelihoodConfig(
    observables=(
        ObservableLikelihood("F", family="student_t", noise="absolute", nu=4.0),
        ObservableLikelihood("dC", family="normal", noise="absolute"),
    )
)

_OBS_KEYS = {"family", "noise", "sigma", "sigma_unit", "nu"}


def likelihood_from_mapping(table: Mapping[str, Any], *, source: str) -> LikelihoodConfig:
    """Parse a run file's ``[likelihood]`` table.

    ``[likelihood] observables = ["F", "dC"]`` (default: both) selects what is used
    (``[]`` is refused: a run without a likelihood silently fits the prior, unless
    ``prior_only = true`` says that sampling the prior is the point, a check of the
    sampler); ``[likelihood.F]`` and ``[likelihood.dC]``
    set ``family``, ``noise``, ``sigma`` (``"sampled"`` or a number in ``sigma_unit``;
    proportional noise takes a fraction), ``sigma_unit`` and ``nu`` (a number or
    ``"sampled"``). Unspecified keys take :data:`DEFAULT_LIKELIHOOD`'s values.

    Raises
    ------
    LikelihoodError
        Unknown keys or values, naming ``source`` and what is allowed.
    """
    allowed_top = {"observables", "prior_only", *OBSERVABLES}
    unknown = sorted(set(table) - allowed_top)
    if unknown:
        raise LikelihoodError(
            f"{source}: unknown key(s) {unknown} in [likelihood]; allowed: {sorted(allowed_top)}"
        )
    observables = table.get("observables", list(OBSERVABLES))
    if not isinstance(observables, list) or any(o not in OBSERVABLES for o in observables):
        raise LikelihoodError(
            f"{source}: likelihood.observables = {observables!r}; "
            f"allowed: a list drawn from {list(OBSERVABLES)}"
        )
    prior_only = table.get("prior_only", False)
    if not isinstance(prior_only, bool):
        raise LikelihoodError(
            f"{source}: likelihood.prior_only = {prior_only!r}: must be true or false"
        )
    if prior_only and observables:
        raise LikelihoodError(
            f"{source}: likelihood.prior_only = true with observables = {observables!r}; "
            "sampling the prior needs observables = []"
        )
    if not observables and not prior_only:
        raise LikelihoodError(
            f"{source}: likelihood.observables = []: a run needs at least one observable "
            f"from {list(OBSERVABLES)} (with none, the 'posterior' is the prior and nothing "
            "is learned from the data; to sample the prior on purpose add prior_only = true)"
        )
    if len(set(observables)) != len(observables):
        raise LikelihoodError(
            f"{source}: likelihood.observables = {observables!r} repeats an entry"
        )
    result = []
    for name in OBSERVABLES:
        sub = table.get(name, {})
        if not isinstance(sub, Mapping):
            raise LikelihoodError(f"{source}: likelihood.{name} must be a table")
        bad = sorted(set(sub) - _OBS_KEYS)
        if bad:
            raise LikelihoodError(
                f"{source}: unknown key(s) {bad} in [likelihood.{name}]; "
                f"allowed: {sorted(_OBS_KEYS)}"
            )
        if name not in observables:
            continue
        default = DEFAULT_LIKELIHOOD.get(name)
        family = sub.get("family", default.family)
        noise = sub.get("noise", default.noise)
        sigma = _sigma_from_table(sub, name, noise, source)
        nu_raw = sub.get("nu")
        if family == "student_t" and nu_raw is None:
            nu_raw = 4.0  # finite variance, heavy tails (see DEFAULT_LIKELIHOOD)
        nu_sampled = nu_raw == "sampled"
        if (
            nu_raw is not None
            and not nu_sampled
            and (isinstance(nu_raw, bool) or not isinstance(nu_raw, (int, float)))
        ):
            raise LikelihoodError(
                f"{source}: likelihood.{name}.nu = {nu_raw!r}; "
                "allowed: a positive number or 'sampled'"
            )
        try:
            result.append(
                ObservableLikelihood(
                    name,
                    family=family,
                    noise=noise,
                    sigma=sigma,
                    nu=None if nu_sampled or nu_raw is None else float(nu_raw),
                    nu_sampled=nu_sampled,
                )
            )
        except LikelihoodError as err:
            raise LikelihoodError(f"{source}: {err}") from None
    return LikelihoodConfig(observables=tuple(result))


def _sigma_from_table(sub: Mapping[str, Any], name: str, noise: str, source: str) -> float | None:
    """A ``[likelihood.NAME]`` table's fixed noise scale in SI (or a fraction); None if sampled.

    ``sigma`` is ``"sampled"`` (the default) or a positive number: in ``sigma_unit``
    for absolute noise, a fraction of the model (unit ``"1"``) for proportional noise.
    """
    sigma_raw = sub.get("sigma", "sampled")
    if sigma_raw == "sampled":
        return None
    if not isinstance(sigma_raw, (int, float)) or isinstance(sigma_raw, bool):
        raise LikelihoodError(
            f"{source}: likelihood.{name}.sigma = {sigma_raw!r}; "
            "allowed: 'sampled' or a positive number"
        )
    if noise == "absolute":
        unit = sub.get("sigma_unit")
        if unit not in _UNITS[name]:
            raise LikelihoodError(
                f"{source}: likelihood.{name}.sigma_unit = {unit!r}; "
                f"a fixed absolute sigma needs one of {list(_UNITS[name])}"
            )
        if not (math.isfinite(sigma_raw) and sigma_raw > 0):
            raise LikelihoodError(
                f"{source}: likelihood.{name}.sigma = {sigma_raw!r} {unit}: "
                "a fixed noise scale must be positive and finite"
            )
        return float(sigma_raw) * _UNITS[name][unit]
    if "sigma_unit" in sub and sub["sigma_unit"] != "1":
        raise LikelihoodError(
            f"{source}: likelihood.{name}.sigma_unit = {sub['sigma_unit']!r}; "
            "proportional noise is a fraction of the model, unit '1'"
        )
    if not (math.isfinite(sigma_raw) and sigma_raw > 0):
        raise LikelihoodError(
            f"{source}: likelihood.{name}.sigma = {sigma_raw!r} (a fraction of the "
            "model): a fixed noise scale must be positive and finite"
        )
    return float(sigma_raw)


def log_density(
    y: np.ndarray,
    mean: np.ndarray,
    family: str,
    noise: str,
    sigma: np.ndarray,
    nu: np.ndarray | float | None = None,
) -> np.ndarray:
    """Pointwise log density of observations ``y`` given the model ``mean``.

    Parameters
    ----------
    y : ndarray, shape (n,)
        Observations (SI).
    mean : ndarray, shape (walkers, n)
        Model predictions.
    family, noise : str
        See :class:`ObservableLikelihood`.
    sigma : ndarray, shape (walkers, 1) or scalar
        Noise scale (SI, or a fraction for proportional noise).
    nu : ndarray, shape (walkers, 1), scalar or None
        Student-t degrees of freedom.

    Returns
    -------
    ndarray, shape (walkers, n)
        Finite or ``-inf`` (a non-positive scale gives ``-inf``), never NaN.
    """
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        return prepared_log_density(y, family, noise)(mean, sigma, nu)


def prepared_log_density(
    y: np.ndarray,
    family: str,
    noise: str,
    *,
    sigma: float | None = None,
    nu: float | None = None,
) -> PreparedLogDensity:
    """Return :func:`log_density` for fixed data and noise model, constants precomputed.

    Parameters
    ----------
    y : ndarray, shape (n,)
        Observations (SI).
    family, noise : str
        See :class:`ObservableLikelihood`.
    sigma : float, optional
        A fixed noise scale; the returned function then ignores its ``sigma``.
    nu : float, optional
        A fixed Student-t ``nu``; the returned function then ignores its ``nu``.

    Returns
    -------
    PreparedLogDensity
        Called as ``(mean, sigma, nu)``, it returns what :func:`log_density` returns.
    """
    return PreparedLogDensity(y, family, noise, sigma=sigma, nu=nu)


class PreparedLogDensity:
    """:func:`log_density` of fixed observations, with the configuration's constants computed once.

    What depends only on the configuration is computed at construction: the
    Student-t normaliser ``log Gamma((nu + 1)/2) - log Gamma(nu/2) - log(nu pi)/2``
    of a fixed ``nu`` and the ``log sigma`` of a fixed absolute noise scale. For
    absolute noise ``sigma * ones_like(mean)`` is ``sigma`` exactly, so the division
    and the logarithm are taken per walker, ``(walkers, 1)``, not per observation.
    The operations are those of :func:`log_density` in the same order, so the values
    are identical (tests/test_speed_equivalence.py). Calls set no floating-point
    error state (a caller in a hot loop sets it once).

    Parameters
    ----------
    See :func:`prepared_log_density`.
    """

    def __init__(
        self,
        y: np.ndarray,
        family: str,
        noise: str,
        *,
        sigma: float | None = None,
        nu: float | None = None,
    ) -> None:
        self.y = np.asarray(y, dtype=float)
        self._y_full: dict[tuple[int, ...], np.ndarray] = {}
        self.student = family != "normal"
        self.absolute = noise != "proportional"
        self.fixed_sigma = None if sigma is None else float(sigma)
        self.fixed_nu = None if nu is None or not self.student else float(nu)
        with np.errstate(divide="ignore", invalid="ignore"):
            self.fixed_log_sigma = (
                np.log(self.fixed_sigma) if self.fixed_sigma is not None and self.absolute else None
            )
            if self.fixed_nu is not None:
                self.fixed_log_norm = (
                    math.lgamma(0.5 * (self.fixed_nu + 1.0))
                    - math.lgamma(0.5 * self.fixed_nu)
                    - 0.5 * np.log(self.fixed_nu * math.pi)
                )
                self.fixed_half_nu_plus_1 = 0.5 * (self.fixed_nu + 1.0)

    def unmasked(
        self,
        mean: np.ndarray,
        sigma: np.ndarray | float,
        nu: np.ndarray | float | None = None,
        *,
        out: np.ndarray | None = None,
        scratch: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray | float]:
        """Pointwise values before invalid ones are set to ``-inf``, and the scale.

        Where the scale is positive the values are finite, ``-inf`` or NaN (never
        ``+inf``), so a sum over observations is finite exactly when every term is.

        The elementwise passes write into one array (``out``, or a new one) instead of
        a temporary each: the same ufuncs in the same order on the same operands, so
        the values are those of the formula written out (tests/test_speed_equivalence.py).

        Parameters
        ----------
        mean, sigma, nu
            See :func:`log_density`.
        out : ndarray, optional
            Written with the values and returned; it must have the values' shape,
            ``(walkers, n)``, and may be ``mean`` itself (whose values are then lost:
            the posterior passes its predictions, which it reduces at once).
        scratch : ndarray, optional
            An array of the values' shape, not ``out``, for the normal density's one
            temporary (``-0.5 * z``); its contents are overwritten.

        Returns
        -------
        values : ndarray, shape (walkers, n)
            ``out`` when given.
        scale : ndarray or float
            ``sigma`` for absolute noise, ``sigma |mean|`` for proportional noise.
        """
        if self.fixed_sigma is not None:
            sigma = self.fixed_sigma
        # The scale is taken before ``out`` (possibly ``mean``) is written.
        if self.absolute:
            scale = sigma
            log_scale = self.fixed_log_sigma if self.fixed_sigma is not None else np.log(sigma)
        else:
            scale = sigma * np.abs(mean)
            log_scale = np.log(scale)
        y = self._y_full.get(mean.shape)
        if y is None:
            y = self.y
            if (
                mean.size <= _CACHED_ELEMENTS
                and len(self._y_full) < _CACHED_SHAPES
                and np.broadcast_shapes(self.y.shape, mean.shape) == mean.shape
            ):
                # The observations broadcast to (walkers, n) once per small shape: a
                # subtraction of equal shapes costs a third of one that broadcasts y
                # over the walkers when n is small; for large n the two cost the same.
                y = np.ascontiguousarray(np.broadcast_to(self.y, mean.shape))
                self._y_full[mean.shape] = y
        if out is None:
            out = np.empty(
                np.broadcast_shapes(
                    y.shape, mean.shape, np.shape(scale), np.shape(log_scale), np.shape(nu)
                )
            )
        # z = (y - mean) / scale, in ``out``.
        z = np.subtract(y, mean, out=out)
        np.divide(z, scale, out=z)
        if not self.student:
            # -0.5 * z * z - log_scale - _LOG_SQRT_2PI, left to right.
            half_z = np.multiply(-0.5, z, out=scratch)
            np.multiply(half_z, z, out=z)
            np.subtract(z, log_scale, out=z)
            return np.subtract(z, _LOG_SQRT_2PI, out=z), scale
        if self.fixed_nu is not None:
            # (log_norm - log_scale) - half_nu_plus_1 * log1p(z * z / nu): the first
            # difference is per walker, as Python evaluates it.
            lead = self.fixed_log_norm - log_scale
            nu = self.fixed_nu
            half_nu_plus_1 = self.fixed_half_nu_plus_1
        else:
            # Imported here, not at the top: a sampled nu (an array over walkers) is
            # rare, and scipy's import costs a run 0.1-0.3 s; a fixed nu uses math.lgamma.
            from scipy import special

            log_norm = (
                special.gammaln(0.5 * (nu + 1.0))
                - special.gammaln(0.5 * nu)
                - 0.5 * np.log(nu * math.pi)
            )
            lead = log_norm - log_scale
            half_nu_plus_1 = 0.5 * (nu + 1.0)
        np.multiply(z, z, out=z)
        np.divide(z, nu, out=z)
        np.log1p(z, out=z)
        np.multiply(half_nu_plus_1, z, out=z)
        return np.subtract(lead, z, out=z), scale

    def __call__(
        self, mean: np.ndarray, sigma: np.ndarray | float, nu: np.ndarray | float | None = None
    ) -> np.ndarray:
        """Pointwise log density, shape (walkers, n): finite or ``-inf``, never NaN."""
        out, scale = self.unmasked(mean, sigma, nu)
        return np.where(np.isfinite(out) & (scale > 0), out, -np.inf)
