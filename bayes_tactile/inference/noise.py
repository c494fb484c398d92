"""The one observation-noise model: its parameters, its density and its simulation.

An observable ``X`` in ``("F", "dC")`` is measured as ``model + sd * eps`` with
``eps`` standard normal or standard Student-t (``nu`` degrees of freedom) and
``sd = sigma`` (absolute, the observable's SI unit) or ``sd = sigma * |model|``
(proportional). The likelihood of the calibration
(:func:`bayes_tactile.inference.likelihood.log_density`), the predictive draws of new
readings (bands, read-back, posterior predictive checks) and the data simulated for
SBC all use this module.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bayes_tactile.inference.draws import draw_vector, n_draws

__all__ = [
    "FAMILIES",
    "NOISE_KINDS",
    "OBSERVABLES",
    "NoiseModel",
    "resolve_noise_model",
    "noise_parameters",
    "observation_noise",
    "reading_log_density",
    "check_positive",
]

Array = NDArray[np.float64]

FAMILIES = ("normal", "student_t")
NOISE_KINDS = ("absolute", "proportional")
OBSERVABLES = ("F", "dC")


def check_positive(values: Array, name: str) -> None:
    """Raise ValueError naming the first entry of ``values`` that is not positive and finite."""
    bad = np.flatnonzero(~(np.isfinite(values) & (values > 0)))
    if bad.size:
        raise ValueError(f"{name}[{bad[0]}] = {values.flat[bad[0]]!r}: must be positive and finite")


@dataclasses.dataclass(frozen=True)
class NoiseModel:
    """Observation noise of one observable.

    Parameters
    ----------
    family : {"normal", "student_t"}
        ``student_t`` has location the model value, scale ``sd`` below and ``nu``
        degrees of freedom (``scipy.stats.t(df=nu, scale=sd)``); its standard
        deviation is ``sd * sqrt(nu / (nu - 2))`` for ``nu > 2``.
    noise : {"absolute", "proportional"}
        ``sd = sigma`` (the observable's SI unit) or ``sd = sigma * |model|``.
    sigma : float, optional
        A fixed noise scale; None takes ``sigma_X`` / ``sigma_X_rel`` from the draws.
    nu : float, optional
        Fixed degrees of freedom; None takes ``nu_X`` from the draws.

    Raises
    ------
    ValueError
        Unknown family or noise kind, non-positive ``sigma`` or ``nu``.
    """

    family: str = "normal"
    noise: str = "absolute"
    sigma: float | None = None
    nu: float | None = None

    def __post_init__(self) -> None:
        if self.family not in FAMILIES:
            raise ValueError(f"noise family {self.family!r}; allowed: {list(FAMILIES)}")
        if self.noise not in NOISE_KINDS:
            raise ValueError(f"noise kind {self.noise!r}; allowed: {list(NOISE_KINDS)}")
        for name in ("sigma", "nu"):
            value = getattr(self, name)
            if value is not None and not (np.isfinite(value) and value > 0):
                raise ValueError(f"NoiseModel.{name} = {value!r}: must be positive and finite")

    def sigma_name(self, observable: str) -> str:
        """Name of the noise scale in the draws: ``sigma_X`` or ``sigma_X_rel``."""
        return f"sigma_{observable}" + ("_rel" if self.noise == "proportional" else "")


def resolve_noise_model(
    draws: Mapping[str, ArrayLike], observable: str, likelihood: Any
) -> NoiseModel:
    """The :class:`NoiseModel` of ``observable``: given, or inferred from the draws' names."""
    if observable not in OBSERVABLES:
        raise ValueError(f"observable {observable!r}; allowed: {list(OBSERVABLES)}")
    spec = likelihood
    if isinstance(likelihood, Mapping) and observable in likelihood:
        spec = likelihood[observable]
    elif not isinstance(likelihood, Mapping) and callable(getattr(likelihood, "get", None)):
        # A configuration holding one model per observable (likelihood.LikelihoodConfig).
        spec = likelihood.get(observable)
        if spec is None:
            raise ValueError(f"the likelihood has no noise model for {observable}")
    if isinstance(spec, NoiseModel):
        return spec
    if isinstance(spec, Mapping) and not (set(spec) & set(OBSERVABLES)):
        return NoiseModel(**spec)
    if hasattr(spec, "family") and hasattr(spec, "noise"):
        # Any object with the same fields (likelihood.ObservableLikelihood).
        return NoiseModel(
            family=spec.family,
            noise=spec.noise,
            sigma=getattr(spec, "sigma", None),
            nu=getattr(spec, "nu", None),
        )
    if spec is not None and not isinstance(spec, Mapping):
        raise TypeError(
            f"likelihood must be a NoiseModel, a mapping of its fields, or a mapping "
            f"{{'F': ..., 'dC': ...}} of those; got {type(likelihood).__name__}"
        )
    # Infer from the parameter names of the draws.
    absolute, relative = f"sigma_{observable}", f"sigma_{observable}_rel"
    if absolute in draws and relative in draws:
        raise ValueError(
            f"draws have both {absolute!r} and {relative!r}; pass likelihood= to choose"
        )
    if absolute not in draws and relative not in draws:
        raise KeyError(
            f"no noise parameter for {observable}: the draws have neither {absolute!r} nor "
            f"{relative!r}; pass likelihood=NoiseModel(sigma=...) for a fixed noise"
        )
    return NoiseModel(
        family="student_t" if f"nu_{observable}" in draws else "normal",
        noise="proportional" if relative in draws else "absolute",
    )


def noise_parameters(
    draws: Mapping[str, ArrayLike], observable: str, likelihood: Any = None
) -> tuple[NoiseModel, Array, Array | None]:
    """Noise model and per-draw scale and degrees of freedom of one observable.

    Parameters
    ----------
    draws : mapping of str to ndarray, shape (ndraws,)
    observable : {"F", "dC"}
    likelihood : NoiseModel, mapping, LikelihoodConfig or None
        A :class:`NoiseModel` (or a mapping of its fields, or any object with
        ``family``, ``noise``, ``sigma`` and ``nu`` attributes such as
        ``likelihood.ObservableLikelihood``), a mapping ``{"F": ..., "dC": ...}`` of
        those or an object whose ``get(observable)`` returns one (such as
        ``likelihood.LikelihoodConfig``), or None to infer the model from the names in
        the draws (``sigma_X_rel`` means proportional, ``nu_X`` means Student-t).

    Returns
    -------
    noise : NoiseModel
    sigma : ndarray, shape (ndraws,)
        Newtons or farads (absolute), or a fraction (proportional).
    nu : ndarray, shape (ndraws,), or None
        Degrees of freedom (Student-t only).

    Raises
    ------
    KeyError
        A needed noise parameter is missing from the draws.
    """
    noise = resolve_noise_model(draws, observable, likelihood)
    size = n_draws(draws)
    if noise.sigma is not None:
        sigma = np.full(size, float(noise.sigma))
    else:
        sigma = draw_vector(draws, noise.sigma_name(observable))
    nu = None
    if noise.family == "student_t":
        if noise.nu is not None:
            nu = np.full(size, float(noise.nu))
        else:
            nu = draw_vector(draws, f"nu_{observable}")
    check_positive(sigma, noise.sigma_name(observable))
    if nu is not None:
        check_positive(nu, f"nu_{observable}")
    return noise, sigma, nu


def observation_noise(
    rng: np.random.Generator,
    mean: ArrayLike,
    family: str,
    noise: str,
    sigma: ArrayLike,
    nu: ArrayLike | None = None,
    *,
    out: Array | None = None,
) -> Array:
    """Draw new observations around ``mean``: ``mean + sd * eps``.

    Parameters
    ----------
    rng : numpy.random.Generator
    mean : array_like, shape (ndraws, n)
        Model values (any unit); NaN entries stay NaN.
    family : {"normal", "student_t"}
        ``eps`` is standard normal or standard Student-t with ``nu`` degrees of freedom.
    noise : {"absolute", "proportional"}
        ``sd = sigma`` or ``sd = sigma * |mean|``.
    sigma : array_like, shape (ndraws,) or scalar
        Per-draw noise scale (unit of ``mean`` if absolute, a fraction if proportional).
    nu : array_like, shape (ndraws,) or scalar, optional
        Degrees of freedom, required for ``student_t``.
    out : ndarray, optional
        A float64 C-contiguous array of ``mean``'s shape, not ``mean``: the normal
        draws are written into it (``Generator.standard_normal(out=...)``: the same
        stream) and the result is it; ignored for Student-t (numpy draws those into a
        new array).

    Returns
    -------
    ndarray, shape of ``mean``

    Raises
    ------
    ValueError
        Unknown family or noise kind, shapes that do not match, non-positive scale
        or degrees of freedom, ``nu`` missing for Student-t.
    """
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    mean = np.asarray(mean, dtype=float)
    if family not in FAMILIES:
        raise ValueError(f"noise family {family!r}; allowed: {list(FAMILIES)}")
    if noise not in NOISE_KINDS:
        raise ValueError(f"noise kind {noise!r}; allowed: {list(NOISE_KINDS)}")
    sigma_b = _per_draw(sigma, mean, "sigma")
    if noise == "absolute":
        scale = np.broadcast_to(sigma_b, mean.shape)
    else:
        scale = sigma_b * np.abs(mean)
    if family == "normal":
        eps = rng.standard_normal(mean.shape) if out is None else rng.standard_normal(out=out)
    else:
        if nu is None:
            raise ValueError("family 'student_t' needs nu (degrees of freedom)")
        nu_b = _per_draw(nu, mean, "nu")
        if nu_b.size and np.all(nu_b == nu_b.flat[0]):
            # One nu (a fixed one): numpy's scalar loop draws the same stream as the
            # broadcast one, value by value, 15 % faster.
            eps = rng.standard_t(float(nu_b.flat[0]), size=mean.shape)
        else:
            eps = rng.standard_t(np.broadcast_to(nu_b, mean.shape))
    if not (isinstance(eps, np.ndarray) and eps.ndim):
        return mean + scale * eps
    # mean + scale * eps in place: the same two roundings, without the temporaries.
    eps *= scale
    eps += mean
    return eps


def _per_draw(values: ArrayLike, mean: Array, name: str) -> Array:
    values = np.asarray(values, dtype=float)
    if values.ndim == 0:
        out = values
    elif values.ndim == 1 and mean.ndim >= 1 and values.shape[0] == mean.shape[0]:
        out = values.reshape((-1,) + (1,) * (mean.ndim - 1))
    else:
        raise ValueError(
            f"{name} has shape {values.shape}; expected a scalar or (ndraws,) = "
            f"({mean.shape[0] if mean.ndim else 1},) to match mean {mean.shape}"
        )
    check_positive(np.atleast_1d(out).ravel(), name)
    return out


def reading_log_density(
    y: float, mean: Array, noise: NoiseModel, sigma: Array, nu: Array | None
) -> Array:
    """Log density of reading ``y`` given ``mean`` (ndraws, n), up to per-draw constants."""
    scale = sigma[:, None] * (np.abs(mean) if noise.noise == "proportional" else 1.0)
    with np.errstate(divide="ignore"):
        log_scale = np.log(scale)
        z2 = ((y - mean) / scale) ** 2
    if noise.family == "normal":
        return -log_scale - 0.5 * z2
    assert nu is not None
    return -log_scale - 0.5 * (nu[:, None] + 1.0) * np.log1p(z2 / nu[:, None])
