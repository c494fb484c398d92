"""A finished run directory read back: summary, configuration, posterior, chains.

:func:`load_run` is the one place that reads what :func:`bayes_tactile.workflows.run.run`
wrote (``summary.json``, ``config.json``, ``posterior.nc``, ``chain.h5``); the
report and the prediction commands work on the :class:`Run` it returns, and so can
a notebook::

    from bayes_tactile.workflows.rundir import load_run
    run = load_run("runs/paper-table1")
    draws = run.draws()              # {"mu0": (ndraws,), "q": ..., ...}, SI units

Everything is in SI units and ``dC`` is ``C - C0`` (negative for this sensor), as in
the run directory.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from bayes_tactile.data.dataset import Dataset, dataset_from_arrays, load_dataset
from bayes_tactile.inference.likelihood import LikelihoodConfig, ObservableLikelihood
from bayes_tactile.io.errors import UserError
from bayes_tactile.physics.design import SensorDesign
from bayes_tactile.workflows.posterior_file import fixed_parameters, to_si

__all__ = ["Run", "RunDirectoryError", "load_run", "LINEAR_PARAMETERS"]

#: Parameters the sampler moves on their natural scale; every other sampled
#: parameter (q, sigma_*, nu_*) is stored in ``chain.h5`` as its logarithm
#: (:class:`bayes_tactile.inference.posterior.LogPosterior`, ``sampler_names``).
LINEAR_PARAMETERS = ("C1", "C2", "gamma")

_REQUIRED = ("summary.json", "config.json", "posterior.nc")


class RunDirectoryError(UserError, ValueError):
    """A run directory that is missing files or whose files disagree (names the file)."""


@dataclasses.dataclass(frozen=True, eq=False)
class Run:
    """A finished calibration run.

    Attributes
    ----------
    path : Path
        The run directory.
    summary : mapping
        ``summary.json``.
    config : mapping
        ``config.json`` (the resolved configuration).
    design : SensorDesign
    likelihood : LikelihoodConfig
    dataset : Dataset
        The data the run was fitted to (SI; ``dC`` as ``C - C0``).
    idata : arviz.InferenceData
        ``posterior.nc``, loaded into memory.
    messages : tuple of str
        What the loader noticed (a data or prior file changed since the run, ...).
    """

    path: Path
    summary: Mapping[str, Any]
    config: Mapping[str, Any]
    design: SensorDesign
    likelihood: LikelihoodConfig
    dataset: Dataset
    idata: Any
    messages: tuple[str, ...] = ()

    @property
    def name(self) -> str:
        """The run's name (from the run file)."""
        return str(self.summary.get("name") or self.config.get("name") or self.path.name)

    @property
    def converged(self) -> bool:
        """Whether the sampler's convergence criterion was met (``summary.json``)."""
        return bool(self.summary.get("converged", False))

    @property
    def parameter_names(self) -> tuple[str, ...]:
        """Parameters of the posterior group, in file order, then the fixed ones."""
        names = [str(n) for n in self.idata.posterior.data_vars]
        return tuple(names + [n for n in fixed_parameters(self.idata) if n not in names])

    def draws(
        self, names: Sequence[str] | None = None, max_draws: int | None = None
    ) -> dict[str, np.ndarray]:
        """Posterior draws, flattened over ensembles: ``{name: ndarray, shape (ndraws,)}``, SI.

        Parameters
        ----------
        names : sequence of str, optional
            Default: every variable of the posterior group.
        max_draws : int, optional
            Keep at most this many, evenly spaced through the ensembles (every
            ensemble contributes alike; deterministic, no random generator needed).

        A fixed parameter (stored in ``constant_data``) comes as its value repeated.
        """
        return _flatten(self.idata.posterior, names, max_draws, fixed_parameters(self.idata))

    def prior_draws(self, names: Sequence[str] | None = None) -> dict[str, np.ndarray]:
        """Draws of the prior stored with the run, ``{name: ndarray, shape (ndraws,)}``, SI."""
        if "prior" not in self.idata.groups():
            return {}
        return _flatten(self.idata.prior, names, None, fixed_parameters(self.idata))

    def chains(self) -> tuple[list[np.ndarray], tuple[str, ...]]:
        """Every step of every ensemble from ``chain.h5``, on the natural scale (SI).

        Returns
        -------
        chains : list of ndarray, shape (steps, walkers, ndim)
            One per ensemble, burn-in included.
        names : tuple of str
            The sampled parameters (columns).

        Raises
        ------
        RunDirectoryError
            ``chain.h5`` missing, unreadable, of another shape, or not the chain
            behind ``posterior.nc`` (checked on the first kept draw of each ensemble).
        """
        import emcee

        path = self.path / "chain.h5"
        names = tuple(self.summary["sampled"])
        if not path.is_file():
            raise RunDirectoryError(f"{path}: no chain file (traces need it)")
        log_scale = np.array([n not in LINEAR_PARAMETERS for n in names])
        chains = []
        for k in range(int(self.summary["ensembles"])):
            try:
                backend = emcee.backends.HDFBackend(str(path), name=f"ensemble_{k}", read_only=True)
                raw = backend.get_chain()
            except (OSError, KeyError, AttributeError, ValueError) as err:
                raise RunDirectoryError(f"{path}: cannot read ensemble_{k} ({err})") from None
            if raw.ndim != 3 or raw.shape[2] != len(names):
                raise RunDirectoryError(
                    f"{path}: ensemble_{k} has shape {raw.shape}; "
                    f"expected (steps, walkers, {len(names)})"
                )
            with np.errstate(over="ignore"):
                chains.append(np.where(log_scale, np.exp(np.where(log_scale, raw, 0.0)), raw))
        self._check_chains(chains, names, path)
        return chains, names

    def _check_chains(self, chains: list[np.ndarray], names: tuple[str, ...], path: Path) -> None:
        burn = int(self.summary["burn_in"])
        post = self.idata.posterior
        for k, chain in enumerate(chains):
            if chain.shape[0] <= burn:
                raise RunDirectoryError(
                    f"{path}: ensemble_{k} has {chain.shape[0]} steps, burn-in is {burn}"
                )
            first = chain[burn, 0]
            fixed = fixed_parameters(self.idata)
            stored = np.array(
                [fixed[n] if n in fixed else float(to_si(post[n])[k, 0]) for n in names]
            )
            if not np.allclose(first, stored, rtol=1e-9, atol=0.0):
                raise RunDirectoryError(
                    f"{path}: ensemble_{k} does not match posterior.nc (first kept draw "
                    f"{dict(zip(names, first.tolist(), strict=True))} vs "
                    f"{dict(zip(names, stored.tolist(), strict=True))})"
                )


def _flatten(
    group: Any,
    names: Sequence[str] | None,
    max_draws: int | None,
    fixed: Mapping[str, float] | None = None,
) -> dict[str, np.ndarray]:
    """Draws of ``group`` in SI (``si_factor`` applied), fixed parameters repeated."""
    fixed = dict(fixed or {})
    present = [str(n) for n in group.data_vars]
    if names is None:
        names = present + [n for n in fixed if n not in present]
    names = list(names)
    missing = [n for n in names if n not in group and n not in fixed]
    if missing:
        raise KeyError(f"no {missing} among {present + list(fixed)}")
    size = int(np.prod([group.sizes[d] for d in ("chain", "draw")]))
    out = {
        str(n): to_si(group[n]).reshape(-1) if n in group else np.full(size, fixed[n])
        for n in names
    }
    if max_draws is not None and out:
        size = next(iter(out.values())).size
        if max_draws < size:
            keep = np.unique(np.linspace(0, size - 1, int(max_draws)).round().astype(int))
            out = {n: v[keep] for n, v in out.items()}
    return out


def _read_json(path: Path) -> dict[str, Any]:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as err:
        raise RunDirectoryError(f"{path}: not valid JSON ({err})") from None


def _likelihood(table: Mapping[str, Any], source: Path) -> LikelihoodConfig:
    try:
        return LikelihoodConfig(
            observables=tuple(ObservableLikelihood(**dict(spec)) for spec in table.values())
        )
    except TypeError as err:
        raise RunDirectoryError(
            f"{source}: likelihood is not in the run writer's format ({err})"
        ) from None


def _dataset(
    config: Mapping[str, Any], summary: Mapping[str, Any], idata: Any, messages: list[str]
) -> Dataset:
    """Return the fitted data: the data file when unchanged, else the arrays in posterior.nc."""
    name = str(config.get("dataset", "data"))
    expected = summary.get("data_sha256")
    try:
        dataset = load_dataset(name)
    except (ValueError, OSError) as err:
        messages.append(
            f"data file {name} cannot be read now ({err}); using the data stored in posterior.nc"
        )
    else:
        if expected is None or dataset.sha256 == expected:
            return dataset
        messages.append(
            f"data file {name} changed since the run (sha256 {dataset.sha256[:12]}... vs "
            f"{str(expected)[:12]}...); using the data stored in posterior.nc"
        )
    observed = idata.observed_data
    U = np.asarray(idata.constant_data["U"].values, dtype=float)
    columns = {k: np.asarray(observed[k].values, dtype=float) for k in ("F", "dC") if k in observed}
    return dataset_from_arrays(U, columns.get("F"), columns.get("dC"), name=Path(name).stem)


def load_run(path: str | Path) -> Run:
    """Read a finished run directory.

    Parameters
    ----------
    path : path
        A directory written by ``bayes-tactile run`` (it holds ``summary.json``).

    Returns
    -------
    Run

    Raises
    ------
    RunDirectoryError
        (a ``ValueError``) the directory does not exist or lacks ``summary.json``,
        ``config.json`` or ``posterior.nc`` (an unfinished run has no summary), or a
        file is unreadable; the message names the file.
    """
    import arviz as az

    root = Path(path)
    if not root.is_dir():
        raise RunDirectoryError(f"{root}: no such run directory")
    for name in _REQUIRED:
        if not (root / name).is_file():
            hint = (
                " (the run has not finished: run it again to resume)"
                if name == "summary.json"
                else ""
            )
            raise RunDirectoryError(f"{root}: missing {name}{hint}")
    summary = _read_json(root / "summary.json")
    config = _read_json(root / "config.json")
    try:
        design = SensorDesign(**config["design"])
    except (KeyError, TypeError) as err:
        raise RunDirectoryError(f"{root / 'config.json'}: no usable [design] ({err})") from None
    likelihood = _likelihood(config.get("likelihood", {}), root / "config.json")
    try:
        idata = az.from_netcdf(str(root / "posterior.nc"), engine="h5netcdf")
    except (OSError, ValueError) as err:
        raise RunDirectoryError(f"{root / 'posterior.nc'}: cannot read ({err})") from None
    messages: list[str] = []
    dataset = _dataset(config, summary, idata, messages)
    return Run(
        path=root,
        summary=summary,
        config=config,
        design=design,
        likelihood=likelihood,
        dataset=dataset,
        idata=idata,
        messages=tuple(messages),
    )
