"""The observation-noise model: one type for the likelihood, predictions, SBC and plan.

A new family is one subclass of :class:`Family` registered in :data:`FAMILIES`.
Noise-parameter names: ``sigma_F`` [N] / ``sigma_F_rel`` [-], ``nu_F``;
``sigma_dC`` [F] / ``sigma_dC_rel`` [-], ``nu_dC``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import special, stats

from bayes_tactile.inference.draws import Draws
from bayes_tactile.inference.priors.distributions import student_t_log_normaliser
from bayes_tactile.io.errors import UserError

Array = NDArray[np.float64]

NOISE_KINDS = ("absolute", "proportional")
OBSERVABLES = ("F", "dC")
#: Largest (walkers, n) array of observations kept broadcast per shape (128 KiB), and
#: how many shapes (a run sends a few numbers of walkers: one point in the MAP search,
#: a sub-step's split of every ensemble, all walkers).
_CACHED_ELEMENTS = 1 << 14
_CACHED_SHAPES = 32


class LikelihoodError(UserError, ValueError):
    """An invalid noise or likelihood specification (names the source, key and allowed values)."""


def check_positive(values: Array, name: str) -> None:
    """Raise ValueError naming the first entry of ``values`` that is not positive and finite."""
    bad = np.flatnonzero(~(np.isfinite(values) & (values > 0)))
    if bad.size:
        raise ValueError(f"{name}[{bad[0]}] = {values.flat[bad[0]]!r}: must be positive and finite")


class Family:
    """A standardised noise distribution ``eps`` (location 0, scale 1)."""

    name = ""
    label = ""  # for reports: "Gaussian", "Student-t"
    scale_label = ""  # what sigma is: "Gaussian sd", "Student-t scale"
    heavy_tailed = False
    shape: str | None = None
    #: The shape parameter a run file's table gets when it names none.
    default_shape: float | None = None

    def distribution(self, shape: ArrayLike | None) -> Any:
        """The standardised ``scipy.stats`` distribution (frozen)."""
        raise NotImplementedError

    def log_normaliser(self, shape: Any) -> Any:
        """``log`` of the standardised density at 0 (its normalising constant)."""
        return self.distribution(shape).logpdf(0.0)

    def log_pdf_into(
        self, z: Array, log_scale: Any, shape: Any, log_norm: Any, scratch: Array | None
    ) -> Array:
        """``log pdf(z) - log_scale`` written into ``z`` (``log_norm``: the normaliser)."""
        z[...] = self.distribution(shape).logpdf(z) - log_scale
        return z

    def rvs(self, rng: np.random.Generator, size: tuple[int, ...], shape: Any, out: Any) -> Array:
        """Standard draws of ``size`` (``out``: an array to draw into, where supported)."""
        return np.asarray(self.distribution(shape).rvs(size=size, random_state=rng))

    def cdf(self, z: ArrayLike, shape: Any) -> Array:
        """Standardised cdf."""
        return self.distribution(shape).cdf(z)

    def ppf(self, p: ArrayLike, shape: Any) -> Array:
        """Standardised quantile function."""
        return self.distribution(shape).ppf(p)


class _Normal(Family):
    name, label, scale_label = "normal", "Gaussian", "Gaussian sd"

    def distribution(self, shape: ArrayLike | None) -> Any:
        return stats.norm()

    def log_pdf_into(self, z, log_scale, shape, log_norm, scratch):
        # -0.5 * z * z - log_scale + log_norm, left to right.
        half_z = np.multiply(-0.5, z, out=scratch)
        np.multiply(half_z, z, out=z)
        np.subtract(z, log_scale, out=z)
        return np.add(z, log_norm, out=z)

    def rvs(self, rng, size, shape, out):
        return rng.standard_normal(size) if out is None else rng.standard_normal(out=out)

    def cdf(self, z, shape):
        return special.ndtr(z)

    def ppf(self, p, shape):
        return special.ndtri(p)


class _StudentT(Family):
    name, label, scale_label = "student_t", "Student-t", "Student-t scale"
    heavy_tailed = True
    shape = "nu"
    default_shape = 4.0  # finite variance, heavy tails (likelihood.DEFAULT_LIKELIHOOD)

    def distribution(self, shape: ArrayLike | None) -> Any:
        return stats.t(shape)

    def log_normaliser(self, shape):
        return student_t_log_normaliser(shape)

    def log_pdf_into(self, z, log_scale, shape, log_norm, scratch):
        # (log_norm - log_scale) - (nu + 1)/2 * log1p(z * z / nu).
        lead = log_norm - log_scale
        np.multiply(z, z, out=z)
        np.divide(z, shape, out=z)
        np.log1p(z, out=z)
        np.multiply(0.5 * (shape + 1.0), z, out=z)
        return np.subtract(lead, z, out=z)

    def rvs(self, rng, size, shape, out):
        shape = np.asarray(shape, dtype=float)
        if shape.size and np.all(shape == shape.flat[0]):
            # One nu (a fixed one): numpy's scalar loop draws the same stream as the
            # broadcast one, value by value.
            return rng.standard_t(float(shape.flat[0]), size=size)
        return rng.standard_t(np.broadcast_to(shape, size))

    def cdf(self, z, shape):
        return special.stdtr(shape, z)

    def ppf(self, p, shape):
        return special.stdtrit(shape, p)


#: The noise families by name; a new family is registered here.
FAMILIES: dict[str, Family] = {f.name: f for f in (_Normal(), _StudentT())}


def _allowed(values: Any) -> str:
    return ", ".join(repr(v) for v in values)


@dataclasses.dataclass(frozen=True)
class NoiseModel:
    """Observation noise of one observable: family, scale kind and fixed values."""

    observable: str | None = None
    family: str = "normal"
    noise: str = "absolute"
    sigma: float | None = None
    nu: float | None = None
    nu_sampled: bool = False

    def __post_init__(self) -> None:
        where = f"likelihood.{self.observable}" if self.observable else "NoiseModel"
        if self.observable is not None and self.observable not in OBSERVABLES:
            raise LikelihoodError(f"observable {self.observable!r}; allowed: {list(OBSERVABLES)}")
        if not isinstance(self.family, str) or self.family not in FAMILIES:
            raise LikelihoodError(
                f"{where}.family = {self.family!r}; allowed: {_allowed(FAMILIES)}"
            )
        if not isinstance(self.noise, str) or self.noise not in NOISE_KINDS:
            raise LikelihoodError(
                f"{where}.noise = {self.noise!r} (noise kind); allowed: {_allowed(NOISE_KINDS)}"
            )
        if self.sigma is not None and not (math.isfinite(self.sigma) and self.sigma > 0):
            raise LikelihoodError(f"{where}.sigma = {self.sigma!r}; must be positive and finite")
        if self.dist.shape is None:
            if self.nu is not None or self.nu_sampled:
                raise LikelihoodError(
                    f"{where}.nu is set but family is {self.family!r}; nu needs 'student_t'"
                )
            return
        if self.nu is None:
            object.__setattr__(self, "nu_sampled", True)
        elif self.nu_sampled or not (math.isfinite(self.nu) and self.nu > 0):
            raise LikelihoodError(
                f"{where}.nu = {self.nu!r}; {self.dist.label} needs nu > 0 or 'sampled'"
            )

    @property
    def dist(self) -> Family:
        """The standardised family of the noise."""
        return FAMILIES[self.family]

    @property
    def proportional(self) -> bool:
        """Whether the scale is ``sigma * |model|``."""
        return self.noise == "proportional"

    @property
    def sigma_name(self) -> str:
        """Name of the noise-scale parameter (``sigma_F``, ``sigma_dC_rel``, ...)."""
        return f"sigma_{self.observable_name}" + ("_rel" if self.proportional else "")

    @property
    def nu_name(self) -> str:
        """Name of the shape parameter (``nu_F`` or ``nu_dC``), for families with one."""
        return f"{self.dist.shape or 'nu'}_{self.observable_name}"

    @property
    def observable_name(self) -> str:
        """:attr:`observable`, which a model of a likelihood has (ValueError without one)."""
        if self.observable is None:
            raise ValueError("this noise model has no observable: its parameters have no name")
        return self.observable

    def sampled_parameters(self) -> tuple[str, ...]:
        """Noise parameters this observable needs from the prior."""
        names = []
        if self.sigma is None:
            names.append(self.sigma_name)
        if self.dist.shape is not None and self.nu_sampled:
            names.append(self.nu_name)
        return tuple(names)

    def fixed_parameters(self) -> dict[str, float]:
        """The noise parameters this model fixes, by name."""
        out = {}
        if self.sigma is not None:
            out[self.sigma_name] = float(self.sigma)
        if self.dist.shape is not None and self.nu is not None:
            out[self.nu_name] = float(self.nu)
        return out

    def describe(self) -> str:
        """One line for reports, e.g. ``F: Student-t (nu = 4), absolute noise, sigma sampled``."""
        family = self.dist.label
        if self.dist.shape is not None:
            family += " (nu sampled)" if self.nu_sampled else f" (nu = {self.nu:g})"
        sigma = "sigma sampled" if self.sigma is None else f"sigma fixed at {self.sigma:.4g}"
        return f"{self.observable}: {family}, {self.noise} noise, {sigma}"

    def to_dict(self) -> dict[str, Any]:
        """Plain dict (for configs and reports)."""
        return dataclasses.asdict(self)

    def parameters(self, draws: Mapping[str, ArrayLike]) -> tuple[Array, Array | None]:
        """Per-draw scale and shape, shape (ndraws,) each: fixed values or the draws'."""
        draws = Draws.of(draws, model=False)
        if self.sigma is not None:
            sigma = np.full(draws.size, float(self.sigma))
            check_positive(sigma, self.sigma_name)
        else:
            sigma = draws[self.sigma_name]
        if self.dist.shape is None:
            return sigma, None
        if self.nu is not None:
            nu = np.full(draws.size, float(self.nu))
            check_positive(nu, self.nu_name)
        else:
            nu = draws[self.nu_name]
        return sigma, nu

    def scale(self, mean: Any, sigma: Any) -> Any:
        """The noise's scale: ``sigma`` (absolute) or ``sigma * |mean|`` (proportional)."""
        return sigma * np.abs(mean) if self.proportional else sigma

    def log_density(
        self, y: ArrayLike, mean: ArrayLike, sigma: ArrayLike, nu: Array | float | None = None
    ) -> Array:
        """Log density of observations ``y`` given the model ``mean``, broadcast."""
        mean = np.asarray(mean, dtype=float)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            return self.prepare(y)(mean, np.asarray(sigma, dtype=float), nu)

    def prepare(
        self, y: ArrayLike, *, sigma: float | None = None, nu: float | None = None
    ) -> PreparedLogDensity:
        """:meth:`log_density` of fixed observations ``y``, the fixed constants computed once."""
        return PreparedLogDensity(self, y, sigma=sigma, nu=nu)

    def rvs(
        self,
        rng: np.random.Generator,
        mean: ArrayLike,
        sigma: ArrayLike,
        nu: ArrayLike | None = None,
        *,
        out: Array | None = None,
    ) -> Array:
        """New observations around ``mean``: ``mean + sd * eps``."""
        if not isinstance(rng, np.random.Generator):
            raise TypeError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
        mean = np.asarray(mean, dtype=float)
        scale = self.scale(mean, _per_draw(sigma, mean, "sigma"))
        nu = self._nu(nu)
        shape = None if nu is None else _per_draw(nu, mean, "nu")
        eps = self.dist.rvs(rng, mean.shape, shape, out)
        if not (isinstance(eps, np.ndarray) and eps.ndim):
            return mean + scale * eps
        # mean + scale * eps in place: the same two roundings, without the temporaries.
        eps *= scale
        eps += mean
        return eps

    def cdf(self, y: ArrayLike, mean: ArrayLike, sigma: ArrayLike, nu: Any = None) -> Array:
        """Probability that a new observation is at most ``y``, per draw (broadcast)."""
        mean = np.asarray(mean, dtype=float)
        return self.dist.cdf((np.asarray(y) - mean) / self.scale(mean, sigma), self._nu(nu))

    def ppf(self, p: ArrayLike, mean: ArrayLike, sigma: ArrayLike, nu: Any = None) -> Array:
        """Quantile ``p`` of a new observation, per draw (broadcast)."""
        mean = np.asarray(mean, dtype=float)
        return mean + self.scale(mean, sigma) * self.dist.ppf(p, self._nu(nu))

    def _nu(self, nu: Any) -> Any:
        if self.dist.shape is None:
            return None
        nu = self.nu if nu is None else nu
        if nu is None:
            raise ValueError(f"family {self.family!r} needs nu (degrees of freedom)")
        return nu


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


class PreparedLogDensity:
    """A noise model's log density of fixed observations, its fixed constants computed once."""

    def __init__(
        self,
        model: NoiseModel,
        y: ArrayLike,
        *,
        sigma: float | None = None,
        nu: float | None = None,
    ) -> None:
        self.model = model
        self.family = model.dist
        self.y = np.asarray(y, dtype=float)
        self._y_full: dict[tuple[int, ...], np.ndarray] = {}
        self.absolute = not model.proportional
        sigma = model.sigma if model.sigma is not None else sigma
        nu = model.nu if model.nu is not None else nu
        self.fixed_sigma = None if sigma is None else float(sigma)
        self.fixed_nu = None if nu is None or self.family.shape is None else float(nu)
        with np.errstate(divide="ignore", invalid="ignore"):
            self.fixed_log_sigma = (
                np.log(self.fixed_sigma) if self.fixed_sigma is not None and self.absolute else None
            )
        self.fixed_log_norm = (
            self.family.log_normaliser(self.fixed_nu)
            if self.family.shape is None or self.fixed_nu is not None
            else None
        )

    def unmasked(
        self,
        mean: np.ndarray,
        sigma: np.ndarray | float | None,
        nu: np.ndarray | float | None = None,
        *,
        out: np.ndarray | None = None,
        scratch: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray | float]:
        """Pointwise values before invalid ones are set to ``-inf``, and the scale."""
        if self.fixed_sigma is not None:
            sigma = self.fixed_sigma
        assert sigma is not None  # given unless the model fixes it
        # The scale is taken before ``out`` (possibly ``mean``) is written.
        if self.absolute:
            scale = sigma
            log_scale = self.fixed_log_sigma if self.fixed_sigma is not None else np.log(sigma)
        else:
            scale = sigma * np.abs(mean)
            log_scale = np.log(scale)
        if self.fixed_log_norm is not None:
            nu, log_norm = self.fixed_nu, self.fixed_log_norm
        else:
            log_norm = self.family.log_normaliser(nu)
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
                # over the walkers when n is small.
                y = np.ascontiguousarray(np.broadcast_to(self.y, mean.shape))
                self._y_full[mean.shape] = y
        if out is None:
            factors = (scale, log_scale, nu)
            shapes = [np.shape(f) for f in factors if f is not None]
            out = np.empty(np.broadcast_shapes(y.shape, mean.shape, *shapes))
        # z = (y - mean) / scale, in ``out``.
        z = np.subtract(y, mean, out=out)
        np.divide(z, scale, out=z)
        return self.family.log_pdf_into(z, log_scale, nu, log_norm, scratch), scale

    def __call__(
        self,
        mean: np.ndarray,
        sigma: np.ndarray | float | None,
        nu: np.ndarray | float | None = None,
    ) -> np.ndarray:
        """Pointwise log density, shape (walkers, n): finite or ``-inf``, never NaN."""
        out, scale = self.unmasked(mean, sigma, nu)
        return np.where(np.isfinite(out) & (scale > 0), out, -np.inf)


def resolve_noise_model(
    draws: Mapping[str, ArrayLike], observable: str, likelihood: Any
) -> NoiseModel:
    """The :class:`NoiseModel` of ``observable``, attached to it."""
    if observable not in OBSERVABLES:
        raise ValueError(f"observable {observable!r}; allowed: {list(OBSERVABLES)}")
    spec = likelihood
    if isinstance(likelihood, Mapping) and observable in likelihood:
        spec = likelihood[observable]
    elif not isinstance(likelihood, (Mapping, NoiseModel)) and hasattr(likelihood, "get"):
        spec = likelihood.get(observable)
        if spec is None:
            raise ValueError(f"the likelihood has no noise model for {observable}")
    if isinstance(spec, Mapping) and not (set(spec) & set(OBSERVABLES)):
        spec = NoiseModel(**spec)
    if isinstance(spec, NoiseModel):
        if spec.observable == observable:
            return spec
        return dataclasses.replace(spec, observable=observable)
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
    family = next(
        (f.name for f in FAMILIES.values() if f.shape and f"{f.shape}_{observable}" in draws),
        "normal",
    )
    return NoiseModel(
        observable, family=family, noise="proportional" if relative in draws else "absolute"
    )


def noise_parameters(
    draws: Mapping[str, ArrayLike], observable: str, likelihood: Any = None
) -> tuple[NoiseModel, Array, Array | None]:
    """Noise model of one observable and its per-draw scale and shape."""
    noise = resolve_noise_model(draws, observable, likelihood)
    return (noise, *noise.parameters(draws))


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
    """:meth:`NoiseModel.rvs` of the model ``NoiseModel(family=family, noise=noise)``."""
    return NoiseModel(family=family, noise=noise).rvs(rng, mean, sigma, nu, out=out)


@dataclasses.dataclass(frozen=True)
class BaselineConfig:
    """How the baseline ``C0`` of an absolute-capacitance file enters the likelihood."""

    zero_noise: float | None = None
    drift: bool = False
    prior_sd: float | None = None

    def describe(self) -> str:
        """One line for the echo and reports."""
        noise = (
            "the capacitance noise (sigma_dC)"
            if self.zero_noise is None
            else f"a stated sd of {self.zero_noise * 1e15:.4g} fF"
        )
        prior = (
            "a flat prior"
            if self.prior_sd is None
            else f"a Gaussian prior of sd {self.prior_sd * 1e15:.4g} fF about the zero readings"
        )
        drift = ", plus a linear drift per test in reading order" if self.drift else ""
        return (
            f"C0 of each test a parameter ({prior}{drift}), its zero reading(s) observations "
            f"of it with {noise}; integrated out exactly in the likelihood, drawn per draw"
        )

    def to_dict(self) -> dict[str, Any]:
        """Plain dict (SI)."""
        return dataclasses.asdict(self)


class BaselineDensity:
    """The unknown baselines of an absolute-``C`` dataset, integrated out of the likelihood.

    Gaussian and linear in each test's baseline parameters, so the marginal likelihood
    is closed-form (docs/explanation/likelihood.md); :meth:`conditional` draws them.
    """

    def __init__(self, model: NoiseModel, dataset: Any, config: BaselineConfig) -> None:
        if model.family != "normal" or model.proportional:
            raise LikelihoodError(
                f"{dataset.source}: an absolute 'C' column has an unknown baseline C0 per test, "
                "integrated out of a Gaussian likelihood: likelihood.dC needs family = "
                f"'normal' and noise = 'absolute' (got {model.family!r}, {model.noise!r}); "
                "or give the change as a 'dC' column"
            )
        self.model = model
        self.config = config
        tests = list(dataset.zero_readings)
        self.tests = tuple(int(t) for t in tests)
        T, p = len(tests), 2 if config.drift else 1
        self.p = p
        test = dataset.test if dataset.test is not None else np.full(dataset.n, tests[0])
        where = {t: i for i, t in enumerate(tests)}
        index = np.array([where[int(t)] for t in test])
        origin = {t: int(dataset.zero_order[t].min()) for t in tests}
        s = np.array([dataset.order[i] - origin[int(t)] for i, t in enumerate(test)], float)
        # G: (n, T * p), row i holds a_i in its test's columns.
        G = np.zeros((dataset.n, T * p))
        G[np.arange(dataset.n), index * p] = 1.0
        if p == 2:
            G[np.arange(dataset.n), index * p + 1] = s
        self._G = G
        self._yG = np.asarray(dataset.dC, dtype=float) @ G
        self._GL = np.einsum("ni,nj->ij", G, G).reshape(T, p, T, p)[
            np.arange(T), :, np.arange(T), :
        ]
        z = []
        GZ = np.zeros((T, p, p))
        Zb = np.zeros((T, p))
        for i, t in enumerate(tests):
            values = np.asarray(dataset.zero_readings[t], dtype=float) - dataset.baseline[t]
            a = np.ones((values.size, p))
            if p == 2:
                a[:, 1] = dataset.zero_order[t] - origin[t]
            GZ[i] = a.T @ a
            Zb[i] = a.T @ values
            z.append(values)
        self.zeros = np.concatenate(z)
        self.means = np.array([dataset.baseline[t] for t in tests])
        self._GZ, self._Zb = GZ, Zb
        self._prior_precision = np.zeros((p, p))
        self._prior_norm = 0.0
        if config.prior_sd is not None:
            self._prior_precision[0, 0] = 1.0 / config.prior_sd**2
            self._prior_norm = -0.5 * T * math.log(2 * math.pi * config.prior_sd**2)
        # The Gaussian integral's (2 pi)^(p/2) per test, the prior's normaliser and the
        # normal family's normaliser of each zero reading.
        k = self.zeros.size
        self._ZZ = float(self.zeros @ self.zeros)
        self._constant = (
            0.5 * T * p * math.log(2 * math.pi)
            + self._prior_norm
            + k * float(model.dist.log_normaliser(None))
        )

    def _system(self, f: Array, sigma: Any) -> tuple[Array, Array, Array | float]:
        """``M`` (walkers, T, p, p), ``b`` (walkers, T, p) and the zero readings' sd."""
        sigma = np.asarray(sigma, dtype=float).reshape(-1, 1)
        sigma_z = sigma if self.config.zero_noise is None else self.config.zero_noise
        w, wz = 1.0 / (sigma * sigma), 1.0 / (sigma_z * sigma_z)
        T, p = len(self.tests), self.p
        w4 = w[:, :, None, None]
        wz4 = wz[:, :, None, None] if isinstance(wz, np.ndarray) else wz
        M = w4 * self._GL + wz4 * self._GZ + self._prior_precision
        wz3 = wz[:, :, None] if isinstance(wz, np.ndarray) else wz
        b = (w * (self._yG - f @ self._G)).reshape(-1, T, p) + wz3 * self._Zb
        return M, b, sigma_z

    @staticmethod
    def _solve(M: Array, b: Array) -> tuple[Array, Array, Array]:
        """``M^-1 b``, ``M^-1`` and ``log det M`` of (.., p, p) systems with p = 1 or 2."""
        if M.shape[-1] == 1:
            inv = 1.0 / M
            return inv[..., 0] * b, inv, np.log(M[..., 0, 0])
        a, c, d = M[..., 0, 0], M[..., 0, 1], M[..., 1, 1]
        det = a * d - c * c
        inv = np.stack([np.stack([d, -c], -1), np.stack([-c, a], -1)], -2) / det[..., None, None]
        return np.einsum("...ij,...j->...i", inv, b), inv, np.log(det)

    def log_correction(self, f: Array, sigma: Any) -> Array:
        """What the baselines add to the loading points' summed log density, per walker."""
        M, b, sigma_z = self._system(f, sigma)
        mean, _, log_det_t = self._solve(M, b)
        quad = np.einsum("wti,wti->w", b, mean)
        zeros = -0.5 * self._ZZ / (sigma_z * sigma_z) - self.zeros.size * np.log(sigma_z)
        return np.ravel(zeros) + 0.5 * quad - 0.5 * log_det_t.sum(axis=1) + self._constant

    def conditional(self, f: Array, sigma: Any) -> tuple[Array, Array]:
        """Mean (walkers, T, p) and covariance (walkers, T, p, p) of ``beta`` given the rest."""
        M, b, _ = self._system(f, sigma)
        mean, cov, _ = self._solve(M, b)
        return mean, cov

    def draw(self, rng: np.random.Generator, f: Array, sigma: Any) -> Array:
        """One draw of ``beta`` (walkers, T, p) from its conditional per walker."""
        mean, cov = self.conditional(f, sigma)
        chol = np.linalg.cholesky(cov)
        eps = rng.standard_normal(mean.shape)
        return mean + np.einsum("...ij,...j->...i", chol, eps)

    def offsets(self, beta: Array) -> Array:
        """The baseline term ``a_i . beta_t`` at every loading point, (walkers, n)."""
        return beta.reshape(beta.shape[0], -1) @ self._G.T

    def C0(self, beta: Array) -> Array:
        """Each test's ``C0`` (walkers, T), farads: the zero readings' mean plus the offset."""
        return self.means + beta[..., 0]
