"""The plan file (TOML, e.g. ``runs/plan-next.toml``): what is known, what may be measured.

::

    name = "plan-next"
    description = "..."
    [belief]                        # what is known now: exactly one of run / prior
    run = "paper-table1"            # a finished run directory, relative to this file
    # prior = "weakly-informative"  # a sensor not yet measured: a prior file or name,
    # sensor = "../sensors/paper-20um.toml"   # with its sensor file
    # [belief.likelihood]           # prior only: the run file's [likelihood] keys
    [candidates]
    units = "um"                    # "um" or "mm"
    depths = [10, 20, 30]           # or start = 10, stop = 200, count = 20
    [budget]
    readings = 8                    # repeats of a depth allowed
    [target]
    parameters = ["mu0", "q_eps_r", "gamma"]
    [monte_carlo]
    outer = 1000                    # N, outer draws
    inner = 1000                    # M, inner draws
    max_outer = 2000                # N doubles up to this while a step is unresolved
    max_se_fraction = 0.25          # resolved: SE(best - runner-up) <= 0.25 (best - runner-up)
    seed = 2027
    threads = 2                     # candidates evaluated in parallel (the result is the same)

Every refusal is a :class:`PlanConfigError` naming the file, the key, the value as
written (depths in the file's unit) and what is allowed.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np

from bayes_tactile.inference.likelihood import (
    DEFAULT_LIKELIHOOD,
    LikelihoodConfig,
    likelihood_from_mapping,
)
from bayes_tactile.io.errors import UserError
from bayes_tactile.io.toml import (
    check_keys,
    get_float,
    get_int,
    get_str,
    get_table,
    read_toml,
)
from bayes_tactile.physics.design import U_OVER_H_MAX, SensorDesign

__all__ = ["PlanConfigError", "PlanConfig", "load_plan_config", "check_depths", "TARGETS"]

#: The target parameters an EIG can be about: the identifiable combinations
#: (docs/paper.md §5, §6): mu0 = C1 - C2 from the force, q*eps_r and gamma from eq. 12.
TARGETS = ("mu0", "q_eps_r", "gamma")
_UNITS = {"um": 1e-6, "mm": 1e-3}
_TOP = {"name", "description", "belief", "candidates", "budget", "target", "monte_carlo"}
#: Readings beyond this make the O(budget x candidates x N x M) cost a mistake, not a plan.
MAX_READINGS = 200


class PlanConfigError(UserError, ValueError):
    """An invalid plan file (names the file, the key, the value and what is allowed)."""


@dataclasses.dataclass(frozen=True)
class PlanConfig:
    """A validated plan file; depths in SI (metres), the unit as written kept for messages."""

    name: str
    description: str
    source: str
    run: str | None
    prior: str | None
    sensor: str | None
    likelihood: LikelihoodConfig
    depths: tuple[float, ...]
    units: str
    readings: int
    targets: tuple[str, ...]
    outer: int
    inner: int
    max_outer: int
    max_se_fraction: float
    seed: int
    threads: int = 2

    @property
    def depths_in_units(self) -> tuple[float, ...]:
        """The candidate depths in the file's unit."""
        return tuple(d / _UNITS[self.units] for d in self.depths)


def _err(source: str, message: str) -> PlanConfigError:
    return PlanConfigError(f"{source}: {message}")


def _belief(doc: dict[str, Any], source: str, base: Path) -> tuple[Any, ...]:
    table = get_table(doc, "belief", source=source, error=PlanConfigError)
    check_keys(
        table,
        {"run", "prior", "sensor", "likelihood"},
        source=source,
        table="belief",
        error=PlanConfigError,
    )
    has_run, has_prior = "run" in table, "prior" in table
    if has_run == has_prior:
        raise _err(
            source,
            "[belief] needs exactly one of run = (a finished run directory) or prior = (a prior "
            f"file or name, with sensor =); got {sorted({'run', 'prior'} & set(table))}",
        )
    if has_run:
        bad = sorted(set(table) & {"sensor", "likelihood"})
        if bad:
            raise _err(source, f"[belief] {bad} only go with prior = (a run has its own)")
        run = get_str(table, "run", source=source, table="belief", error=PlanConfigError)
        return str((base / run).resolve()), None, None, DEFAULT_LIKELIHOOD
    from bayes_tactile.inference.priors import SHIPPED_PRIORS

    prior = get_str(table, "prior", source=source, table="belief", error=PlanConfigError)
    if prior not in SHIPPED_PRIORS:
        prior = str((base / prior).resolve())
    sensor = get_str(table, "sensor", source=source, table="belief", error=PlanConfigError)
    likelihood_table = get_table(table, "likelihood", source=source, error=PlanConfigError)
    try:
        likelihood = (
            likelihood_from_mapping(likelihood_table, source=source)
            if likelihood_table
            else DEFAULT_LIKELIHOOD
        )
    except ValueError as err:
        raise PlanConfigError(str(err).replace("[likelihood", "[belief.likelihood")) from None
    return None, prior, str((base / sensor).resolve()), likelihood


def _depths(doc: dict[str, Any], source: str) -> tuple[tuple[float, ...], str]:
    table = get_table(doc, "candidates", source=source, error=PlanConfigError)
    check_keys(
        table,
        {"units", "depths", "start", "stop", "count"},
        source=source,
        table="candidates",
        required=("units",),
        error=PlanConfigError,
    )
    units = get_str(
        table, "units", source=source, table="candidates", choices=_UNITS, error=PlanConfigError
    )
    if "depths" in table:
        if set(table) & {"start", "stop", "count"}:
            raise _err(source, "[candidates] give depths = [...] or start/stop/count, not both")
        raw = table["depths"]
        if not isinstance(raw, list) or not raw:
            raise _err(source, f"candidates.depths = {raw!r}: must be a non-empty list of numbers")
        values = []
        for i, v in enumerate(raw):
            if (
                isinstance(v, bool)
                or not isinstance(v, int | float)
                or not np.isfinite(v)
                or v <= 0
            ):
                raise _err(
                    source, f"candidates.depths[{i}] = {v!r} {units}: must be a positive number"
                )
            values.append(float(v))
        if len(set(values)) != len(values):
            raise _err(source, f"candidates.depths = {raw!r} {units}: repeats a depth")
    else:
        kw = {"source": source, "table": "candidates", "error": PlanConfigError}
        start = get_float(table, "start", minimum=0.0, **kw)
        stop = get_float(table, "stop", **kw)
        count = get_int(table, "count", minimum=1, maximum=1000, **kw)
        if start <= 0 or stop <= start:
            raise _err(
                source,
                f"candidates.start = {start!r}, stop = {stop!r} {units}: need 0 < start < stop",
            )
        values = list(np.linspace(start, stop, count))
    return tuple(sorted(v * _UNITS[units] for v in values)), units


def _monte_carlo(doc: dict[str, Any], source: str) -> tuple[int, int, int, float, int, int]:
    table = get_table(doc, "monte_carlo", source=source, error=PlanConfigError)
    check_keys(
        table,
        {"outer", "inner", "max_outer", "max_se_fraction", "seed", "threads"},
        source=source,
        table="monte_carlo",
        error=PlanConfigError,
    )
    kw = {"source": source, "table": "monte_carlo", "error": PlanConfigError}
    outer = get_int(table, "outer", default=1000, minimum=10, maximum=100_000, **kw)
    inner = get_int(table, "inner", default=1000, minimum=10, maximum=100_000, **kw)
    max_outer = get_int(table, "max_outer", default=2 * outer, minimum=outer, maximum=400_000, **kw)
    fraction = get_float(table, "max_se_fraction", default=0.25, **kw)
    if not 0 < fraction <= 1:
        raise _err(source, f"monte_carlo.max_se_fraction = {fraction!r}: must lie in (0, 1]")
    seed = get_int(table, "seed", default=2027, minimum=0, **kw)
    threads = get_int(table, "threads", default=2, minimum=1, maximum=64, **kw)
    return outer, inner, max_outer, fraction, seed, threads


def load_plan_config(path: str | Path) -> PlanConfig:
    """Read and validate a plan file.

    Raises
    ------
    PlanConfigError
        Unreadable file, unknown key, a value of the wrong type or range, both or
        neither of run/prior, an unsupported target.
    """
    path = Path(path)
    source = str(path)
    doc = read_toml(path, what="plan file", error=PlanConfigError)
    check_keys(doc, _TOP, source=source, required=("name",), error=PlanConfigError)
    name = get_str(doc, "name", source=source, error=PlanConfigError)
    if "/" in name or name.startswith("."):
        raise _err(source, f"name = {name!r}: a plain name is needed (it names the output folder)")
    description = str(doc.get("description", ""))
    run, prior, sensor, likelihood = _belief(doc, source, path.resolve().parent)
    depths, units = _depths(doc, source)
    budget = get_table(doc, "budget", source=source, error=PlanConfigError)
    check_keys(
        budget,
        {"readings"},
        source=source,
        table="budget",
        required=("readings",),
        error=PlanConfigError,
    )
    readings = get_int(
        budget,
        "readings",
        source=source,
        table="budget",
        minimum=1,
        maximum=MAX_READINGS,
        error=PlanConfigError,
    )
    target = get_table(doc, "target", source=source, error=PlanConfigError)
    check_keys(target, {"parameters"}, source=source, table="target", error=PlanConfigError)
    params = target.get("parameters", list(TARGETS))
    if not isinstance(params, list) or sorted(params) != sorted(TARGETS):
        # A subset would make the others nuisance parameters entering the mean, an
        # O(N M candidates) forward evaluation per step; not supported yet.
        raise _err(source, f"target.parameters = {params!r}: allowed: {list(TARGETS)} (all three)")
    outer, inner, max_outer, fraction, seed, threads = _monte_carlo(doc, source)
    return PlanConfig(
        name=name,
        description=description,
        source=source,
        run=run,
        prior=prior,
        sensor=sensor,
        likelihood=likelihood,
        depths=depths,
        units=units,
        readings=readings,
        targets=TARGETS,
        outer=outer,
        inner=inner,
        max_outer=max_outer,
        max_se_fraction=fraction,
        seed=seed,
        threads=threads,
    )


def check_depths(cfg: PlanConfig, design: SensorDesign) -> None:
    """Refuse candidate depths outside the model's domain ``0 < U < 0.8893 H`` of ``design``.

    Raises
    ------
    PlanConfigError
        Naming the file, the depth as written and the largest allowed, in the file's unit.
    """
    scale = _UNITS[cfg.units]
    limit = U_OVER_H_MAX * design.H
    for i, depth in enumerate(cfg.depths):
        if not depth < limit:
            raise _err(
                cfg.source,
                f"candidates depth {depth / scale:g} {cfg.units} (sorted #{i + 1}) is outside the "
                f"model's domain: need 0 < depth < {U_OVER_H_MAX:.4f} H = {limit / scale:g} "
                f"{cfg.units} for this sensor",
            )
