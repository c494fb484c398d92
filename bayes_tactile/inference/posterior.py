"""The log-posterior: prior + joint likelihood, vectorised over walkers.

The sampler sees ``u = (C1, C2, log q, gamma, log sigma..., log nu...)``: positive
parameters on the log scale, with the Jacobian in the density; results are reported
on the natural scale.
"""

from __future__ import annotations

import threading
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from bayes_tactile.data.measurements import Dataset
from bayes_tactile.inference.likelihood import LikelihoodConfig, discrepancy_name
from bayes_tactile.inference.noise import BaselineDensity
from bayes_tactile.physics import model, parameters
from bayes_tactile.physics.design import SensorDesign

MATERIAL_PARAMETERS = parameters.MATERIAL
_NOISE_ORDER = parameters.NOISE
#: Walkers x data points per block of the log-posterior: (walkers, n) temporaries of
#: this many float64 (256 KiB) stay in a core's cache.
_BLOCK_ELEMENTS = 1 << 15
#: Sets of (walkers, n) buffers kept per LogPosterior (each at most 3 x 256 KiB).
_CACHED_BUFFERS = 16


def derived_quantities(values: Mapping[str, ArrayLike], eps_r: float) -> dict[str, np.ndarray]:
    """``mu0 = C1 - C2``, ``C10 = C1/2``, ``C01 = -C2/2`` (eq. 15) and ``q * eps_r``."""
    C1 = np.asarray(values["C1"], dtype=float)
    C2 = np.asarray(values["C2"], dtype=float)
    return {
        "mu0": C1 - C2,
        "C10": 0.5 * C1,
        "C01": -0.5 * C2,
        "q_eps_r": np.asarray(values["q"], dtype=float) * eps_r,
    }


def sampler_to_natural(u: np.ndarray, log_scale: np.ndarray) -> np.ndarray:
    """Sampler coordinates (..., ndim) to natural parameters: ``exp`` where ``log_scale``."""
    u = np.asarray(u, dtype=float)
    with np.errstate(over="ignore"):
        return np.where(log_scale, np.exp(np.where(log_scale, u, 0.0)), u)


def natural_to_sampler(theta: np.ndarray, log_scale: np.ndarray) -> np.ndarray:
    """Natural parameters (..., ndim) to sampler coordinates: ``log`` where ``log_scale``."""
    theta = np.asarray(theta, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(log_scale, np.log(np.where(log_scale, theta, 1.0)), theta)


class LogPosterior:
    """Unnormalised log-posterior of the calibration problem."""

    def __init__(
        self,
        dataset: Dataset,
        design: SensorDesign,
        prior: Any,
        likelihood: LikelihoodConfig,
    ) -> None:
        self.dataset = dataset
        self.design = design
        self.prior = prior
        self.likelihood = likelihood
        for obs in likelihood.names():
            if getattr(dataset, obs) is None:
                raise ValueError(
                    f"{dataset.source}: the likelihood uses {obs} but the data have no {obs} column"
                )
        U = model.check_displacement(dataset.U, design.H, name=f"{dataset.source}: U")
        needed = likelihood.sampled_parameters()
        prior.require(needed, prior.source)

        prior_free = set(prior.free_names)
        fixed: dict[str, float] = {k: float(v) for k, v in prior.fixed_values.items()}
        names = [p for p in MATERIAL_PARAMETERS if p in prior_free]
        names += [p for p in _NOISE_ORDER if p in needed and p in prior_free]
        for noise in likelihood.observables:
            fixed.update(noise.fixed_parameters())
        self.names: tuple[str, ...] = tuple(names)
        self.fixed = fixed
        self.ndim = len(self.names)
        self.log_scale = np.array([n not in parameters.LINEAR for n in self.names])
        self._linear_rows = ~self.log_scale[:, None]
        self.sampler_names = tuple(
            f"log_{n}" if log else n for n, log in zip(self.names, self.log_scale, strict=True)
        )
        # Data-only factors (computed once per dataset).
        self.U = U
        self._K = model.force_per_mu0(U, design)
        self._plate, self._log_ratio = model.capacitance_basis(U, design)
        self._y = {
            obs: np.asarray(getattr(dataset, obs), dtype=float) for obs in likelihood.names()
        }
        # Each observable's log density with its fixed sigma / nu constants.
        self._column = {name: i for i, name in enumerate(self.names)}
        self._densities = [
            (
                obs,
                obs.prepare(
                    self._y[obs.observable_name],
                    sigma=self.fixed.get(obs.sigma_name),
                    nu=self.fixed.get(obs.nu_name) if obs.dist.shape is not None else None,
                ),
            )
            for obs in likelihood.observables
        ]
        self._eps_r = float(design.eps_r)
        # Per observable: (name, density, sigma, nu (None: normal), whether the sampled
        # absolute scale's positivity is checked), parameters as rows or fixed values.
        self._plan = [
            (
                obs.observable_name,
                density,
                self._ref(obs.sigma_name),
                self._ref(obs.nu_name) if obs.dist.shape is not None else None,
                density.absolute and obs.sigma is None,
            )
            for obs, density in self._densities
        ]
        self._buffer_cache: dict[tuple[int, int], tuple[np.ndarray, ...]] = {}
        self.baseline: BaselineDensity | None = None
        if "dC" in self._y and dataset.capacitance == "C":
            dC = likelihood.get("dC")
            assert dC is not None  # the likelihood uses dC
            self.baseline = BaselineDensity(dC, dataset, likelihood.baseline)
            self._baseline_sigma = self._ref(dC.sigma_name)
        self._model_refs = {
            name: self._ref(name)
            for name in MATERIAL_PARAMETERS
            if name in self._column or name in self.fixed
        }
        # Model discrepancy: the observables whose prediction is scaled by (1 + delta).
        self._discrepancy = {obs: discrepancy_name(obs) for obs in likelihood.discrepancy}
        for name in self._discrepancy.values():
            self._model_refs[name] = self._ref(name)

    def unpack(self, theta: np.ndarray) -> dict[str, np.ndarray]:
        """Split ``theta`` (walkers, ndim) into ``{name: (walkers, 1)}``, fixed ones as scalars."""
        theta = np.atleast_2d(np.asarray(theta, dtype=float))
        values: dict[str, Any] = {name: theta[:, i : i + 1] for i, name in enumerate(self.names)}
        for name, value in self.fixed.items():
            values.setdefault(name, value)
        return values

    def pack(self, values: Mapping[str, Any]) -> np.ndarray:
        """Inverse of :meth:`unpack`: ``{name: (m,)}`` to an ``(m, ndim)`` array."""
        return np.column_stack(
            [np.asarray(values[name], dtype=float).ravel() for name in self.names]
        )

    def _predictions(
        self, get, buffers: tuple[np.ndarray, ...] | None = None
    ) -> dict[str, np.ndarray]:
        """Model ``F`` and ``dC``; with ``buffers`` (F, dC, scratch) written into them."""
        # No error state here: callers set it (overflow ends as -inf downstream).
        out = {}
        if "F" in self._y:
            mu0 = np.asarray(get("C1")) - np.asarray(get("C2"))
            out["F"] = np.multiply(mu0, self._K, out=None if buffers is None else buffers[0])
        if "dC" in self._y:
            q_eps_r = np.asarray(get("q")) * self._eps_r
            out["dC"] = model.capacitance_from_basis(
                (self._plate, self._log_ratio),
                q_eps_r,
                get("gamma"),
                out=None if buffers is None else buffers[1],
                scratch=None if buffers is None else buffers[2],
            )
        for observable, name in self._discrepancy.items():
            # In place: the prediction is this call's (or the caller's buffer).
            out[observable] *= 1.0 + np.asarray(get(name))
        return out

    def predictions(self, values: Mapping[str, Any]) -> dict[str, np.ndarray]:
        """Model ``F`` (N) and ``dC`` (F, ``C - C0``) at the data displacements, (walkers, n)."""
        with np.errstate(over="ignore", invalid="ignore"):
            return self._predictions(values.__getitem__)

    def _summed_log_likelihood(self, columns: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """Joint log-likelihood per walker before invalid rows are set to -inf."""
        buffers = self._buffers(columns.shape[1])
        pred = self._predictions(self._getter(columns), buffers)
        total = None
        ok = None
        for observable, density, sigma_ref, nu_ref, check_scale in self._plan:
            sigma = self._param(columns, sigma_ref)
            nu = None if nu_ref is None else self._param(columns, nu_ref)
            mean = pred[observable]
            extra = None
            if observable == "dC" and self.baseline is not None:
                # Before the density overwrites the predictions.
                extra = self.baseline.log_correction(mean, sigma)
            if density.absolute:
                # The predictions are this call's and reduced below: the values overwrite
                # them (scratch: the normal density's one temporary).
                if buffers is None:
                    values, scale = density.unmasked(mean, sigma, nu)
                else:
                    values, scale = density.unmasked(mean, sigma, nu, out=mean, scratch=buffers[2])
                if check_scale:
                    assert isinstance(scale, np.ndarray)  # a sampled absolute scale
                    positive = scale[:, 0] > 0
                    ok = positive if ok is None else ok & positive
            else:
                values = density(mean, sigma, nu)
            row = np.add.reduce(values, axis=1)  # values.sum(axis=1), without its wrapper
            if extra is not None:
                row = row + extra
            # 0 + first sum (as log_likelihood starts from zeros): only -0.0 differs.
            total = row + 0.0 if total is None else total + row
        if total is None:
            total = np.zeros(columns.shape[1])
        return total, ok

    def _buffers(self, m: int) -> tuple[np.ndarray, ...] | None:
        """Four ``(m, n)`` arrays kept per thread and number of walkers, or None."""
        key = (threading.get_ident(), m)
        found = self._buffer_cache.get(key)
        if found is None and len(self._buffer_cache) < _CACHED_BUFFERS:
            shape = (m, self.U.size)
            found = (np.empty(shape), np.empty(shape), np.empty(shape), np.empty(shape))
            self._buffer_cache[key] = found
        return found

    @property
    def block_walkers(self) -> int:
        """Walkers per block of a many-walker call: ``(walkers, n)`` float64 of 256 KiB."""
        return max(1, _BLOCK_ELEMENTS // max(1, self.U.size))

    def pointwise_into(
        self,
        theta: np.ndarray,
        log_likelihood: Mapping[str, np.ndarray] | None = None,
        offsets: np.ndarray | None = None,
    ) -> dict[str, np.ndarray]:
        """Model predictions of ``theta`` and, into ``log_likelihood``, the pointwise values."""
        with np.errstate(all="ignore"):
            columns = self._columns(theta)
            param = self._param
            buffers = self._buffers(columns.shape[1])
            pred = self._predictions(self._getter(columns), buffers)
            if offsets is not None and "dC" in pred:
                pred["dC"] += offsets
            if log_likelihood is None:
                return pred
            for observable, density, sigma_ref, nu_ref, _ in self._plan:
                sigma = param(columns, sigma_ref)
                nu = None if nu_ref is None else param(columns, nu_ref)
                if buffers is None:
                    values, scale = density.unmasked(pred[observable], sigma, nu)
                else:
                    values, scale = density.unmasked(
                        pred[observable], sigma, nu, out=buffers[3], scratch=buffers[2]
                    )
                # density(...)'s np.where(finite & scale > 0, values, -inf), in place
                # (and skipped where every value is kept: the usual case).
                ok = np.isfinite(values)
                ok &= scale > 0
                if not ok.all():
                    np.copyto(values, -np.inf, where=~ok)
                log_likelihood[observable][...] = values
            return pred

    def _getter(self, columns: np.ndarray) -> Any:
        """The model parameters of ``(ndim, walkers)`` columns by name, for :meth:`_predictions`."""
        refs = self._model_refs
        return lambda name: self._param(columns, refs[name])

    @staticmethod
    def _param(columns: np.ndarray, ref: tuple[int | None, Any]) -> Any:
        """``_get`` of a planned parameter: ``(walkers, 1)`` view of its row, or its value."""
        i, value = ref
        return columns[i][:, None] if i is not None else value

    def _ref(self, name: str) -> tuple[int | None, Any]:
        """Where ``_get`` finds ``name``: its row, or (None, its fixed value)."""
        i = self._column.get(name)
        return (i, None) if i is not None else (None, self.fixed[name])

    @staticmethod
    def _columns(theta: np.ndarray) -> np.ndarray:
        # One contiguous (ndim, walkers) copy: every column below is contiguous.
        return np.ascontiguousarray(np.atleast_2d(np.asarray(theta, dtype=float)).T)

    def pointwise_log_likelihood(
        self, theta: np.ndarray, offsets: np.ndarray | None = None
    ) -> dict[str, np.ndarray]:
        """Log-likelihood of each observation, ``{observable: (walkers, n)}``; -inf, never NaN."""
        n = (np.atleast_2d(theta).shape[0], self.U.size)
        out = {name: np.empty(n) for name in self._y}
        self.pointwise_into(theta, out, offsets)
        return out

    def baseline_draws(
        self, theta: np.ndarray, rng: np.random.Generator
    ) -> tuple[np.ndarray, np.ndarray]:
        """One draw of each test's baseline parameters per row of natural ``theta``."""
        if self.baseline is None:
            raise ValueError(
                f"{self.dataset.source}: no baseline parameters (not an absolute C file)"
            )
        with np.errstate(all="ignore"):
            columns = self._columns(theta)
            f = self._predictions(self._getter(columns))["dC"]
            sigma = self._param(columns, self._baseline_sigma)
        beta = self.baseline.draw(rng, f, sigma)
        return beta, self.baseline.offsets(beta)

    def log_likelihood(self, theta: np.ndarray) -> np.ndarray:
        """Joint log-likelihood, shape (walkers,)."""
        with np.errstate(all="ignore"):
            total, ok = self._summed_log_likelihood(self._columns(theta))
            ok = np.isfinite(total) if ok is None else ok & np.isfinite(total)
        return np.where(ok, total, -np.inf)

    def _log_prior_columns(self, columns: np.ndarray) -> np.ndarray:
        return self.prior.log_density(columns.T, self.names)

    def log_prior(self, theta: np.ndarray) -> np.ndarray:
        """Log prior density of the sampled parameters (plus the mu0 > 0 constraint), (walkers,)."""
        with np.errstate(all="ignore"):
            return self._log_prior_columns(self._columns(theta))

    def to_natural(self, u: np.ndarray) -> np.ndarray:
        """Sampler coordinates ``u`` (..., ndim) to natural parameters (SI)."""
        return sampler_to_natural(u, self.log_scale)

    def to_sampler(self, theta: np.ndarray) -> np.ndarray:
        """Natural parameters (..., ndim) to sampler coordinates (log of the positive ones)."""
        return natural_to_sampler(theta, self.log_scale)

    def _check_columns(self, x: np.ndarray) -> None:
        if x.ndim != 2 or x.shape[-1] != self.ndim:
            raise ValueError(f"theta has {x.shape[-1]} columns, expected {self.ndim} {self.names}")

    def __call__(self, u: np.ndarray) -> np.ndarray:
        """Log-posterior density of the sampler coordinates ``u`` (walkers, ndim) or (ndim,)."""
        u = np.asarray(u, dtype=float)
        single = u.ndim == 1
        u = np.atleast_2d(u)
        self._check_columns(u)
        with np.errstate(all="ignore"):
            jacobian = np.add.reduce(np.where(self.log_scale, u, 0.0), axis=1)
            out = self._natural(self._sampler_columns(u), jacobian)
        return out[0] if single else out

    def _sampler_columns(self, u: np.ndarray) -> np.ndarray:
        """Natural ``(ndim, walkers)`` columns of sampler coordinates ``u`` (walkers, ndim)."""
        columns = np.ascontiguousarray(u.T)
        theta = np.exp(columns)
        np.copyto(theta, columns, where=self._linear_rows)
        return theta

    def mode_objective(self, u: np.ndarray) -> np.ndarray:
        """Log-posterior density of the natural parameters at ``to_natural(u)`` (no Jacobian)."""
        u = np.atleast_2d(np.asarray(u, dtype=float))
        self._check_columns(u)
        with np.errstate(all="ignore"):
            return self._natural(self._sampler_columns(u))

    def _natural(self, columns: np.ndarray, jacobian: np.ndarray | None = None) -> np.ndarray:
        """Log-posterior of natural ``(ndim, walkers)`` columns, plus ``jacobian`` if given."""
        m = columns.shape[1]
        rows = self.block_walkers
        if m <= rows:
            return self._natural_columns(columns, jacobian)
        # Blocks of walkers keep the (walkers, n) temporaries in cache; no value changes.
        return np.concatenate(
            [
                self._natural_columns(
                    np.ascontiguousarray(columns[:, i : i + rows]),
                    None if jacobian is None else jacobian[i : i + rows],
                )
                for i in range(0, m, rows)
            ]
        )

    def _natural_columns(
        self, columns: np.ndarray, jacobian: np.ndarray | None = None
    ) -> np.ndarray:
        # Every row is evaluated, then masked: one finiteness test of the sum drops an
        # invalid prior or likelihood; the Jacobian, added after it, is finite or -inf.
        lp = self._log_prior_columns(columns)
        ll, ok_scale = self._summed_log_likelihood(columns)
        total = lp + ll
        ok = np.isfinite(total)
        if ok_scale is not None:
            ok &= ok_scale
        if jacobian is not None:
            total += jacobian
        return np.where(ok, total, -np.inf)

    def natural_log_posterior(self, theta: np.ndarray) -> np.ndarray:
        """Log-posterior of natural ``theta`` (walkers, ndim) or (ndim,); -inf, never NaN."""
        theta = np.asarray(theta, dtype=float)
        single = theta.ndim == 1
        theta = np.atleast_2d(theta)
        self._check_columns(theta)
        # Extreme proposals overflow harmlessly to inf/-inf and end as -inf.
        with np.errstate(all="ignore"):
            result = self._natural(self._columns(theta))
        return result[0] if single else result

    def describe(self) -> dict[str, Any]:
        """Names, fixed values and the likelihood, for summaries."""
        return {
            "sampled": list(self.names),
            "fixed": dict(self.fixed),
            "likelihood": self.likelihood.to_dict(),
        }
