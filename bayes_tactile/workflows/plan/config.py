"""The plan file (TOML, e.g. ``runs/plan-next.toml``; docs/howto/plan-next-measurement.md).

::

    name = "plan-next"
    [belief]                        # exactly one of run = "DIR" / prior = "FILE or name"
    run = "paper-table1"            # (prior = with sensor = and optional [belief.likelihood])
    [candidates]                    # units "um", "mm" or "m"; depths = [...] or
    units = "um"                    # start, stop, count
    depths = [10, 20, 30]
    [budget]
    readings = 8                    # repeats of a depth allowed
    [target]                        # parameters = ["mu0", "q_eps_r", "gamma"] (EIG), or
    # force_interval = {range = [0.5, 4.0], forces = 4, level = 0.90}   (plan/decision.py)
    [monte_carlo]                   # outer, inner, max_outer, max_se_fraction, seed,
    outer = 1000                    # threads, min_ess
    [designs]                       # the next sensor (plan/designs.py): assumptions,
    assumptions = ["transfer", "trend"]   # trend_sd, outer, inner, [[designs.list]],
    [designs.calibration]           # [designs.sweep] as compare's, [designs.calibration]
    units = "um"                    # as [candidates]
    depths = [30, 60, 90]
    [spec]                          # forces in N, capacitance_noise in fF
    force_range = [0.5, 4.0]        # resolution, capacitance_noise, dynamic_range,
    resolution = 0.05               # sensitivity_fraction

A file may hold [designs] and [spec] alone, without [candidates] and [budget]. Every
refusal is a :class:`PlanConfigError` naming the file, the key, the value as written
(depths in the file's unit) and what is allowed.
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
from bayes_tactile.inference.priors.files import SHIPPED_PRIORS
from bayes_tactile.io.errors import ConfigError
from bayes_tactile.io.limits import NESTED_MC_BYTES, check_memory
from bayes_tactile.io.toml import check_keys, get_float, get_int, get_str, get_table, read_toml
from bayes_tactile.physics.design import U_OVER_H_MAX, SensorDesign, SensorSpec
from bayes_tactile.physics.units import LENGTH, QUANTITIES, capacitance_noise_problem
from bayes_tactile.workflows.compare.config import (
    DesignChanges,
    read_designs,
    read_sweep,
    sweep_changes,
    sweep_label,
)

#: The identifiable combinations an EIG is about (docs/paper.md §5, §6).
TARGETS = ("mu0", "q_eps_r", "gamma")
_TOP = {"name", "description", "belief", "candidates", "budget", "target", "monte_carlo"}
_TOP |= {"designs", "spec"}
#: How q and gamma reach an uncalibrated design (:mod:`bayes_tactile.workflows.plan.designs`).
ASSUMPTIONS = ("transfer", "trend")
#: Readings beyond this make the O(budget x candidates x N x M) cost a mistake, not a plan.
MAX_READINGS = 200


class PlanConfigError(ConfigError):
    """An invalid plan file (names the file, the key, the value and what is allowed)."""


@dataclasses.dataclass(frozen=True)
class ForceInterval:
    """The decision target: the mean width of the ``level`` force read-back over a range, N."""

    force_range: tuple[float, float]
    forces: int = 4
    level: float = 0.90


@dataclasses.dataclass(frozen=True)
class Spec:
    """A sensor specification in SI (N, F): ``[spec]`` of docs/howto/plan-next-measurement.md."""

    force_range: tuple[float, float]
    resolution: float
    capacitance_noise: float
    dynamic_range: float
    sensitivity_fraction: float = 0.5


@dataclasses.dataclass(frozen=True)
class DesignsConfig:
    """``[designs]`` and ``[spec]``; ``designs`` and ``base`` set by :func:`resolve_designs`."""

    changes: tuple[tuple[str, DesignChanges], ...]
    spec: Spec
    calibration_depths: tuple[float, ...]
    calibration_units: str
    assumptions: tuple[str, ...]
    trend_sd: float
    outer: int
    inner: int
    designs: tuple[tuple[str, SensorDesign], ...] = ()
    base: SensorSpec | None = None


@dataclasses.dataclass(frozen=True)
class PlanConfig:
    """A validated plan file; depths in metres, the unit as written kept for messages."""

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
    designs: DesignsConfig | None = None
    force_interval: ForceInterval | None = None
    min_ess: float = 100.0


def _err(source: str, message: str) -> PlanConfigError:
    return PlanConfigError(f"{source}: {message}")


def _table(
    parent: dict[str, Any], key: str, source: str, where: str, allowed, required=()
) -> tuple[dict[str, Any], dict[str, Any]]:
    """Table ``key`` of ``parent`` with its keys checked, and the getters' keywords."""
    table = get_table(parent, key, source=source, error=PlanConfigError)
    kw: dict[str, Any] = {"source": source, "table": where, "error": PlanConfigError}
    check_keys(table, allowed, required=required, **kw)
    return table, kw


def _within(source: str, key: str, value: Any, ok: bool, allowed: str) -> None:
    if not ok:
        raise _err(source, f"{key} = {value!r}: must lie in {allowed}")


def _belief(doc: dict[str, Any], source: str, base: Path) -> tuple[Any, ...]:
    table, kw = _table(doc, "belief", source, "belief", {"run", "prior", "sensor", "likelihood"})
    if ("run" in table) == ("prior" in table):
        raise _err(
            source,
            "[belief] needs exactly one of run = (a finished run directory) or prior = (a prior "
            f"file or name, with sensor =); got {sorted({'run', 'prior'} & set(table))}",
        )
    if "run" in table:
        bad = sorted(set(table) & {"sensor", "likelihood"})
        if bad:
            raise _err(source, f"[belief] {bad} only go with prior = (a run has its own)")
        return str((base / get_str(table, "run", **kw)).resolve()), None, None, DEFAULT_LIKELIHOOD
    prior = get_str(table, "prior", **kw)
    if prior not in SHIPPED_PRIORS:
        prior = str((base / prior).resolve())
    sensor = get_str(table, "sensor", **kw)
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


def depth_list(table: dict[str, Any], source: str, where: str) -> tuple[tuple[float, ...], str]:
    """Sorted depths (metres) and their unit as written, of a ``[candidates]``-like table."""
    kw: dict[str, Any] = {"source": source, "table": where, "error": PlanConfigError}
    allowed = {"units", "depths", "start", "stop", "count"}
    check_keys(table, allowed, required=("units",), **kw)
    units = get_str(table, "units", choices=LENGTH, **kw)
    if "depths" in table:
        if set(table) & {"start", "stop", "count"}:
            raise _err(source, f"[{where}] give depths = [...] or start/stop/count, not both")
        raw = table["depths"]
        if not isinstance(raw, list) or not raw:
            raise _err(source, f"{where}.depths = {raw!r}: must be a non-empty list of numbers")
        for i, v in enumerate(raw):
            if (
                isinstance(v, bool)
                or not isinstance(v, int | float)
                or not np.isfinite(v)
                or v <= 0
            ):
                raise _err(
                    source, f"{where}.depths[{i}] = {v!r} {units}: must be a positive number"
                )
        values = [float(v) for v in raw]
        if len(set(values)) != len(values):
            raise _err(source, f"{where}.depths = {raw!r} {units}: repeats a depth")
    else:
        start = get_float(table, "start", minimum=0.0, **kw)
        stop = get_float(table, "stop", **kw)
        count = get_int(table, "count", minimum=1, maximum=1000, **kw)
        if start <= 0 or stop <= start:
            raise _err(
                source, f"{where}.start = {start!r}, stop = {stop!r} {units}: need 0 < start < stop"
            )
        values = list(np.linspace(start, stop, count))
    return tuple(sorted(v * LENGTH[units] for v in values)), units


def _monte_carlo(doc: dict[str, Any], source: str) -> dict[str, Any]:
    allowed = {"outer", "inner", "max_outer", "max_se_fraction", "seed", "threads", "min_ess"}
    table, kw = _table(doc, "monte_carlo", source, "monte_carlo", allowed)
    outer = get_int(table, "outer", default=1000, minimum=10, maximum=100_000, **kw)
    inner = get_int(table, "inner", default=1000, minimum=10, maximum=100_000, **kw)
    max_outer = get_int(table, "max_outer", default=2 * outer, minimum=outer, maximum=400_000, **kw)
    fraction = get_float(table, "max_se_fraction", default=0.25, **kw)
    _within(source, "monte_carlo.max_se_fraction", fraction, 0 < fraction <= 1, "(0, 1]")
    seed = get_int(table, "seed", default=2027, minimum=0, **kw)
    threads = get_int(table, "threads", default=2, minimum=1, maximum=64, **kw)
    # Each thread evaluates a candidate over inner x outer pairs of draws (up to max_outer).
    check_memory(
        f"{source}: monte_carlo.inner x max_outer x threads",
        inner * max_outer * threads,
        bytes_each=NESTED_MC_BYTES,
        what="pairs of draws of the nested Monte Carlo",
        low=100,
        error=PlanConfigError,
    )
    min_ess = get_float(table, "min_ess", default=100.0, minimum=1.0, **kw)
    if min_ess > inner:
        given = "" if "min_ess" in table else " (the default)"
        raise _err(
            source,
            f"monte_carlo.min_ess = {min_ess:g}{given}: must be at most inner = {inner} (the "
            "ESS of M reweighted draws is at most M)",
        )
    return {
        "outer": outer,
        "inner": inner,
        "max_outer": max_outer,
        "max_se_fraction": fraction,
        "seed": seed,
        "threads": threads,
        "min_ess": min_ess,
    }


def load_plan_config(path: str | Path) -> PlanConfig:
    """Read and validate a plan file (:class:`PlanConfigError` for any fault)."""
    path = Path(path)
    source = str(path)
    doc = read_toml(path, what="plan file", error=PlanConfigError)
    check_keys(doc, _TOP, source=source, required=("name",), error=PlanConfigError)
    name = get_str(doc, "name", source=source, error=PlanConfigError)
    if "/" in name or name.startswith("."):
        raise _err(source, f"name = {name!r}: a plain name is needed (it names the output folder)")
    run, prior, sensor, likelihood = _belief(doc, source, path.resolve().parent)
    designs = _designs(doc, source, path)
    if designs is not None and not set(doc) & {"candidates", "budget"}:
        depths: tuple[float, ...] = ()  # the next sensor only
        units, readings = "um", 0
    else:
        candidates = get_table(doc, "candidates", source=source, error=PlanConfigError)
        depths, units = depth_list(candidates, source, "candidates")
        budget, kw = _table(doc, "budget", source, "budget", {"readings"}, ("readings",))
        readings = get_int(budget, "readings", minimum=1, maximum=MAX_READINGS, **kw)
    return PlanConfig(
        name=name,
        description=str(doc.get("description", "")),
        source=source,
        run=run,
        prior=prior,
        sensor=sensor,
        likelihood=likelihood,
        depths=depths,
        units=units,
        readings=readings,
        targets=TARGETS,
        designs=designs,
        force_interval=_target(doc, source),
        **_monte_carlo(doc, source),
    )


def _target(doc: dict[str, Any], source: str) -> ForceInterval | None:
    """``[target]``: None for the parameters (EIG), else the force interval."""
    target, _ = _table(doc, "target", source, "target", {"parameters", "force_interval"})
    if "force_interval" not in target:
        params = target.get("parameters", list(TARGETS))
        if (
            not isinstance(params, list)
            or not all(isinstance(p, str) for p in params)
            or sorted(params) != sorted(TARGETS)
        ):
            # A subset would make the others nuisance parameters entering the mean, an
            # O(N M candidates) forward evaluation per step; not supported.
            raise _err(
                source, f"target.parameters = {params!r}: allowed: {list(TARGETS)} (all three)"
            )
        return None
    if "parameters" in target:
        raise _err(
            source,
            "[target] give parameters = [...] (EIG) or force_interval = {...} (the read-back "
            "width), not both: greedy selection maximises one utility",
        )
    where = "target.force_interval"
    allowed = {"range", "forces", "level"}
    table, kw = _table(target, "force_interval", source, where, allowed, ("range",))
    pair = _force_pair(table["range"], source, f"{where}.range")
    forces = get_int(table, "forces", default=4, minimum=1, maximum=50, **kw)
    level = get_float(table, "level", default=0.90, **kw)
    _within(source, f"{where}.level", level, 0.5 <= level < 1, "[0.5, 1)")
    return ForceInterval(pair, forces, level)


def _designs(doc: dict[str, Any], source: str, path: Path) -> DesignsConfig | None:
    """``[designs]`` and ``[spec]`` (both or neither)."""
    if "designs" not in doc and "spec" not in doc:
        return None
    if "designs" not in doc or "spec" not in doc:
        given, missing = ("designs", "spec") if "designs" in doc else ("spec", "designs")
        raise _err(source, f"[{given}] needs [{missing}]: designs are ranked against a spec")
    allowed = {"assumptions", "trend_sd", "outer", "inner", "list", "sweep", "calibration"}
    table, kw = _table(doc, "designs", source, "designs", allowed, ("calibration",))
    if not set(table) & {"list", "sweep"}:
        raise _err(source, "[designs] needs [[designs.list]] tables, a [designs.sweep], or both")
    try:
        designs = _design_list(table, source, path.resolve().parent)
    except PlanConfigError:
        raise
    except ConfigError as err:  # compare's reader: the same message, the plan's class
        raise PlanConfigError(str(err)) from None
    assumptions = table.get("assumptions", list(ASSUMPTIONS))
    if (
        not isinstance(assumptions, list)
        or not assumptions
        or not all(isinstance(a, str) for a in assumptions)
        or not set(assumptions) <= set(ASSUMPTIONS)
        or len(set(assumptions)) != len(assumptions)
    ):
        raise _err(
            source,
            f"designs.assumptions = {assumptions!r}: allowed: a list of distinct values "
            f"from {list(ASSUMPTIONS)}",
        )
    trend_sd = get_float(table, "trend_sd", default=1.0, minimum=0.0, maximum=10.0, **kw)
    outer = get_int(table, "outer", default=500, minimum=10, maximum=100_000, **kw)
    inner = get_int(table, "inner", default=500, minimum=10, maximum=100_000, **kw)
    calibration = get_table(table, "calibration", source=source, error=PlanConfigError)
    depths, units = depth_list(calibration, source, "designs.calibration")
    spec = _spec(doc, source)
    return DesignsConfig(
        tuple(designs), spec, depths, units, tuple(assumptions), trend_sd, outer, inner
    )


def _design_list(
    table: dict[str, Any], source: str, folder: Path
) -> list[tuple[str, DesignChanges]]:
    """``[[designs.list]]`` then ``[designs.sweep]``, by compare's readers."""
    designs: list[tuple[str, DesignChanges]] = []
    if "list" in table:
        listed = read_designs(table["list"], source, folder=folder, where="designs.list")
        designs += [(label, changes) for label, changes, _ in listed]
    if "sweep" in table:
        sweep = get_table(table, "sweep", source=source, error=PlanConfigError)
        field, values, units = read_sweep(sweep, source, where="designs.sweep")
        for v in values:
            label = sweep_label(field, v, units)
            if any(label == seen for seen, _ in designs):
                raise _err(
                    source,
                    f"designs.sweep value {v:g} gives the label {label!r}, already a "
                    "[[designs.list]] label: drop one of them",
                )
            where = f"{source} [designs.sweep] {field} = {v:g}"
            designs.append((label, sweep_changes(field, v, units, source=where)))
    return designs


def resolve_designs(cfg: PlanConfig, sensor: SensorSpec) -> PlanConfig:
    """``cfg`` with every design of ``[designs]`` on ``sensor``, the belief's sensor."""
    if cfg.designs is None:
        return cfg
    try:
        designs = tuple((label, c.on(sensor)) for label, c in cfg.designs.changes)
    except ConfigError as err:
        raise PlanConfigError(str(err)) from None
    resolved = dataclasses.replace(cfg.designs, designs=designs, base=sensor)
    return dataclasses.replace(cfg, designs=resolved)


def _force_pair(pair: Any, source: str, key: str) -> tuple[float, float]:
    """A force range ``[a, b]`` in N as written, ``0 < a < b``."""
    if not (
        isinstance(pair, list)
        and len(pair) == 2
        and all(isinstance(v, int | float) and not isinstance(v, bool) for v in pair)
        and 0 < pair[0] < pair[1]
        and np.isfinite(pair[1])
    ):
        raise _err(source, f"{key} = {pair!r}: must be two forces [a, b] in N, 0 < a < b")
    return float(pair[0]), float(pair[1])


def _spec(doc: dict[str, Any], source: str) -> Spec:
    """``[spec]``: forces in N, the capacitance noise in fF (stored in F)."""
    keys = ("force_range", "resolution", "capacitance_noise", "dynamic_range")
    table, kw = _table(doc, "spec", source, "spec", {*keys, "sensitivity_fraction"}, keys)
    pair = _force_pair(table["force_range"], source, "spec.force_range")
    resolution = get_float(table, "resolution", **kw)
    noise = get_float(table, "capacitance_noise", **kw)
    dynamic = get_float(table, "dynamic_range", minimum=0.0, **kw)
    fraction = get_float(table, "sensitivity_fraction", default=0.5, **kw)
    if not resolution > 0:
        raise _err(source, f"spec.resolution = {table['resolution']!r} N: must be positive")
    problem = capacitance_noise_problem(noise)
    if problem:
        raise _err(source, f"spec.capacitance_noise = {table['capacitance_noise']!r} fF: {problem}")
    _within(source, "spec.sensitivity_fraction", fraction, 0 < fraction < 1, "(0, 1)")
    return Spec(pair, resolution, noise * QUANTITIES["capacitance"]["fF"], dynamic, fraction)


def check_depths(cfg: PlanConfig, design: SensorDesign) -> None:
    """Refuse candidate depths outside the model's domain ``0 < U < 0.8893 H`` of ``design``."""
    _check_domain(cfg.source, "candidates", cfg.depths, cfg.units, design, "this sensor")


def check_design_depths(cfg: PlanConfig) -> None:
    """Refuse calibration depths of ``[designs.calibration]`` outside any design's domain."""
    if cfg.designs is None:
        return
    d = cfg.designs
    for label, design in d.designs:
        depths, units = d.calibration_depths, d.calibration_units
        _check_domain(cfg.source, "designs.calibration", depths, units, design, f"design {label!r}")


def _check_domain(source, where, depths, units, design, what) -> None:
    scale = LENGTH[units]
    limit = U_OVER_H_MAX * design.H
    for i, depth in enumerate(depths):
        if not depth < limit:
            raise _err(
                source,
                f"{where} depth {depth / scale:g} {units} (sorted #{i + 1}) is outside the "
                f"model's domain: need 0 < depth < {U_OVER_H_MAX:.4f} H = {limit / scale:g} "
                f"{units} for {what}",
            )
