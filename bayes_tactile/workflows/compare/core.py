"""Compare sensor designs under posterior uncertainty: which sensor should be built next.

A comparison file (TOML, e.g. ``runs/compare-gaps.toml``)::

    name = "compare-gaps"
    mode = "transfer"                 # "transfer", "separate" or "joint"
    [calibration]
    run = "paper-table1"              # transfer: a run directory, relative to this file
    [metrics]
    low_force = 0.5                   # N
    force_range = [0.5, 4.0]          # N
    sensitivity_fraction = 0.5
    force_at = 2.0                    # N
    capacitance_noise = 0.05          # fF
    [[designs]]
    label = "D_e = 20 um"
    units = "um"                      # lengths below in um
    D_e = 20                          # any SensorDesign field; the rest from the paper
    run = "..."                       # separate mode: this design's calibrated run directory
    data = "..."                      # joint mode: this design's dataset
    [sweep]                           # optional, transfer mode only
    field = "D_e"
    units = "um"
    values = [10, 20, 50, 100]
    [joint]                           # joint mode only
    prior = "weakly-informative"
    pooling = "none"                  # or "partial"
    [joint.sampler]                   # SamplerSettings keys

What transfers between designs, named in every output:

* ``transfer``: the material (C1, C2) and the capacitance correction (q, gamma) are
  carried over from one calibrated design. The paper's Fig. 12 shows q and gamma
  change with the gap, so this is an assumption, flagged as such.
* ``separate``: each design has its own calibration run; nothing is shared.
* ``joint``: one fit over the designs' data with shared C1, C2 and design-specific
  q, gamma (optionally partially pooled), :mod:`bayes_tactile.inference.multi_design`.
"""

from __future__ import annotations

import dataclasses
import json
import math
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

from bayes_tactile import __version__
from bayes_tactile.io.files import atomic_write_json, directory_lock, move_aside
from bayes_tactile.physics.design import SensorDesign, design_from_mapping
from bayes_tactile.workflows.compare.metrics import DesignMetrics, MetricSettings, design_metrics
from bayes_tactile.workflows.config import ConfigError, SamplerSettings

__all__ = [
    "CompareConfig",
    "DesignSpec",
    "load_compare_config",
    "compare",
    "CompareResult",
]

MODES = ("transfer", "separate", "joint")
_TOP = {
    "name",
    "description",
    "mode",
    "calibration",
    "metrics",
    "designs",
    "sweep",
    "joint",
    "draws",
    "seed",
}
_DESIGN_EXTRA = {"label", "run", "data"}
METRIC_INFO = {
    "sensitivity_low": ("sensitivity dC/dF at low force", 1e15, "fF/N"),
    "sensitivity_mean": ("mean sensitivity over the range", 1e15, "fF/N"),
    "dynamic_range_force": (
        "dynamic range: force where\nsensitivity fell to the set fraction",
        1.0,
        "N",
    ),
    "dC_at_force": ("capacitance decrease C0 - C\nat the set force", 1e15, "fF"),
    "force_resolution": ("force resolution at the set\nforce and capacitance noise", 1e3, "mN"),
}
COMPARE_FILES = [
    "comparison.json",
    "index.html",
    "metrics.csv",
    "pairwise.csv",
    "ranking.csv",
    "sweep.csv",
    "figures",
]


@dataclasses.dataclass(frozen=True)
class DesignSpec:
    """One design of a comparison: its label, geometry and (mode-dependent) run or data."""

    label: str
    design: SensorDesign
    run: str | None = None
    data: str | None = None


@dataclasses.dataclass(frozen=True)
class CompareConfig:
    """A validated comparison file."""

    name: str
    description: str
    mode: str
    source: str
    calibration_run: str | None
    designs: tuple[DesignSpec, ...]
    metrics: MetricSettings
    sweep_field: str | None
    sweep_values: tuple[float, ...]
    sweep_units: str
    joint_prior: str | None
    joint_pooling: str
    joint_likelihood: dict[str, Any]
    joint_sampler: SamplerSettings | None
    draws: int
    seed: int


def _err(source: str, message: str) -> ConfigError:
    return ConfigError(f"{source}: {message}")


def load_compare_config(path: str | Path) -> CompareConfig:
    """Read and validate a comparison file.

    Raises
    ------
    ConfigError
        Unknown keys, a wrong mode, a non-physical design (field and reason named),
        or a run/data entry the mode needs but lacks.
    """
    path = Path(path)
    source = str(path)
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"{path}: comparison file not found") from None
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{path}: invalid TOML: {err}") from None
    base = path.resolve().parent
    unknown = sorted(set(doc) - _TOP)
    if unknown:
        raise _err(source, f"unknown key(s) {unknown}; allowed: {sorted(_TOP)}")
    name = doc.get("name")
    if not isinstance(name, str) or not name or "/" in name or name.startswith("."):
        raise _err(
            source, f"name = {name!r}: a plain name is needed (it names the output directory)"
        )
    mode = doc.get("mode", "transfer")
    if mode not in MODES:
        raise _err(source, f"mode = {mode!r}; allowed: {list(MODES)}")

    metrics_table = dict(doc.get("metrics", {}))
    allowed_metrics = {f.name for f in dataclasses.fields(MetricSettings)}
    bad = sorted(set(metrics_table) - allowed_metrics)
    if bad:
        raise _err(source, f"unknown key(s) {bad} in [metrics]; allowed: {sorted(allowed_metrics)}")
    if "capacitance_noise" in metrics_table:
        metrics_table["capacitance_noise"] = float(metrics_table["capacitance_noise"]) * 1e-15  # fF
    if "force_range" in metrics_table:
        metrics_table["force_range"] = tuple(metrics_table["force_range"])
    try:
        metrics = MetricSettings(**metrics_table)
    except (ValueError, TypeError) as err:
        raise _err(source, str(err)) from None

    designs = []
    tables = doc.get("designs", [])
    if not isinstance(tables, list) or not tables:
        raise _err(source, "needs at least one [[designs]] table")
    labels = set()
    for i, table in enumerate(tables):
        where = f"designs[{i}]"
        if not isinstance(table, dict):
            raise _err(source, f"{where} must be a table")
        label = table.get("label", f"design {i + 1}")
        if label in labels:
            raise _err(source, f"{where}.label = {label!r} is used twice")
        labels.add(label)
        geometry = {k: v for k, v in table.items() if k not in _DESIGN_EXTRA}
        try:
            design = design_from_mapping(geometry, source=f"{source} {where}")
        except ValueError as err:
            raise ConfigError(str(err)) from None
        run = table.get("run")
        data = table.get("data")
        if mode == "separate" and not run:
            raise _err(
                source,
                f"{where} ({label!r}): mode 'separate' needs 'run', "
                "this design's calibrated run directory",
            )
        if mode == "joint" and not data:
            raise _err(
                source, f"{where} ({label!r}): mode 'joint' needs 'data', this design's dataset"
            )

        def resolve(v):
            return None if v is None else (v if v == "paper-table1" else str((base / v).resolve()))

        designs.append(DesignSpec(label, design, resolve(run), resolve(data)))

    calibration_run = None
    if mode == "transfer":
        calibration = doc.get("calibration", {})
        if "run" not in calibration:
            raise _err(
                source, "mode 'transfer' needs [calibration] run = <calibrated run directory>"
            )
        calibration_run = str((base / calibration["run"]).resolve())

    sweep = doc.get("sweep")
    sweep_field, sweep_values, sweep_units = None, (), "m"
    if sweep is not None:
        if mode != "transfer":
            raise _err(
                source, "[sweep] needs mode 'transfer': swept designs have no data of their own"
            )
        bad = sorted(set(sweep) - {"field", "values", "units"})
        if bad:
            raise _err(
                source, f"unknown key(s) {bad} in [sweep]; allowed: ['field', 'units', 'values']"
            )
        sweep_field = sweep.get("field")
        if sweep_field not in SensorDesign.__dataclass_fields__:
            raise _err(
                source,
                f"sweep.field = {sweep_field!r}; "
                f"allowed: {list(SensorDesign.__dataclass_fields__)}",
            )
        sweep_values = tuple(float(v) for v in sweep.get("values", []))
        if len(sweep_values) < 2:
            raise _err(source, "sweep.values needs at least two values")
        sweep_units = sweep.get("units", "m")
        for v in sweep_values:  # every swept design must be physical
            try:
                design_from_mapping(
                    {"units": sweep_units, sweep_field: v},
                    source=f"{source} [sweep] {sweep_field} = {v}",
                )
            except ValueError as err:
                raise ConfigError(str(err)) from None

    joint = doc.get("joint", {})
    joint_sampler = None
    if mode == "joint":
        bad = sorted(set(joint) - {"prior", "pooling", "likelihood", "sampler"})
        if bad:
            raise _err(
                source,
                f"unknown key(s) {bad} in [joint]; "
                "allowed: ['likelihood', 'pooling', 'prior', 'sampler']",
            )
        try:
            joint_sampler = SamplerSettings(**joint.get("sampler", {}))
        except (ConfigError, TypeError) as err:
            raise _err(source, f"[joint.sampler]: {err}") from None
    draws = doc.get("draws", 4000)
    seed = doc.get("seed", 2018)
    if not isinstance(draws, int) or draws < 100:
        raise _err(source, f"draws = {draws!r}: an integer >= 100 is needed")
    return CompareConfig(
        name=name,
        description=str(doc.get("description", "")),
        mode=mode,
        source=source,
        calibration_run=calibration_run,
        designs=tuple(designs),
        metrics=metrics,
        sweep_field=sweep_field,
        sweep_values=sweep_values,
        sweep_units=sweep_units,
        joint_prior=joint.get("prior", "weakly-informative") if mode == "joint" else None,
        joint_pooling=joint.get("pooling", "none"),
        joint_likelihood=dict(joint.get("likelihood", {})),
        joint_sampler=joint_sampler,
        draws=draws,
        seed=seed,
    )


# -- posterior draws ------------------------------------------------------------------


def _read_run(run_dir: str) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    import arviz as az

    run_dir = Path(run_dir)
    summary_path = run_dir / "summary.json"
    if not summary_path.exists():
        raise ValueError(
            f"{run_dir}: no finished run here (summary.json missing); run `bayes-tactile run` first"
        )
    summary = json.loads(summary_path.read_text(encoding="utf-8"))
    post = az.from_netcdf(run_dir / "posterior.nc").posterior
    draws = {n: post[n].values.ravel() for n in ("C1", "C2", "mu0", "q", "gamma") if n in post}
    return draws, summary


def _subsample(
    draws: dict[str, np.ndarray], n: int, rng: np.random.Generator
) -> dict[str, np.ndarray]:
    size = next(iter(draws.values())).size
    idx = rng.choice(size, size=min(n, size), replace=False)
    return {k: v[idx] for k, v in draws.items()}


def _joint_draws(
    cfg: CompareConfig, out_dir: Path, messages: list[str]
) -> tuple[list[dict[str, np.ndarray]], dict]:
    from bayes_tactile.data.dataset import load_dataset
    from bayes_tactile.inference.likelihood import DEFAULT_LIKELIHOOD, likelihood_from_mapping
    from bayes_tactile.inference.multi_design import JointLogPosterior
    from bayes_tactile.inference.priors import load_prior
    from bayes_tactile.inference.sampler import burn_and_thin, run_ensembles

    prior = load_prior(cfg.joint_prior)
    likelihood = (
        likelihood_from_mapping(cfg.joint_likelihood, source=f"{cfg.source} [joint.likelihood]")
        if cfg.joint_likelihood
        else DEFAULT_LIKELIHOOD
    )
    members = [(load_dataset(spec.data), spec.design) for spec in cfg.designs]
    target = JointLogPosterior(members, prior, likelihood, pooling=cfg.joint_pooling)
    fingerprint = json.dumps(
        {
            "data": [m[0].sha256 for m in members],
            "designs": [m[1].to_dict() for m in members],
            "prior": prior.sha256,
            "pooling": cfg.joint_pooling,
            "likelihood": likelihood.to_dict(),
            "sampler": dataclasses.asdict(cfg.joint_sampler),
            "version": __version__,
        },
        sort_keys=True,
    )
    result = run_ensembles(
        target,
        target.sampler_names,
        target.sample_prior,
        cfg.joint_sampler,
        mode_objective=target.mode_objective,
        checkpoint=out_dir / "joint-chain.h5",
        fingerprint=_sha(fingerprint),
    )
    burn, thin = burn_and_thin(result.tau)
    kept = np.concatenate([c.chain[burn::thin].reshape(-1, target.ndim) for c in result.chains])
    theta = target.to_natural(kept)
    col = {n: theta[:, i] for i, n in enumerate(target.names)}
    per_design = []
    for d in range(target.n_designs):
        draws = {"C1": col["C1"], "C2": col["C2"], "mu0": col["C1"] - col["C2"]}
        for name in ("q", "gamma"):
            draws[name] = col[f"{name}[{d}]"]
        per_design.append(draws)
    info = {
        "converged": bool(result.converged),
        "steps": int(result.steps),
        "tau_max": float(np.max(result.tau)),
        "pooling": cfg.joint_pooling,
        "parameters": {
            n: {
                "q05": float(np.quantile(col[n], 0.05)),
                "q50": float(np.median(col[n])),
                "q95": float(np.quantile(col[n], 0.95)),
                "sd": float(np.std(col[n], ddof=1)),
            }
            for n in target.names
        },
        "mu0_sd": float(np.std(col["C1"] - col["C2"], ddof=1)),
    }
    if not result.converged:
        messages.append(
            f"the joint fit did NOT converge in {result.steps} steps "
            f"(tau_max {info['tau_max']:.1f})"
        )
    return per_design, info


def _sha(text: str) -> str:
    import hashlib

    return hashlib.sha256(text.encode()).hexdigest()


# -- the comparison -------------------------------------------------------------------


@dataclasses.dataclass
class CompareResult:
    """What :func:`compare` computed and where it wrote it."""

    directory: Path
    mode: str
    metrics: dict[str, DesignMetrics]
    summary: dict[str, Any]
    messages: list[str]


def _quantiles(x: np.ndarray) -> tuple[float, float, float]:
    return float(np.quantile(x, 0.05)), float(np.median(x)), float(np.quantile(x, 0.95))


def _pair_probability(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.mean(a > b))


def compute_comparison(
    cfg: CompareConfig, out_dir: Path | None = None
) -> tuple[dict[str, DesignMetrics], dict, list[str], dict]:
    """Draws per design, their metrics and the summary.

    No files are written except the joint checkpoint.
    """
    rng = np.random.default_rng(cfg.seed)
    messages: list[str] = []
    provenance: dict[str, Any] = {}
    per_design: dict[str, dict[str, np.ndarray]] = {}
    if cfg.mode == "transfer":
        draws, summary = _read_run(cfg.calibration_run)
        draws = _subsample(draws, cfg.draws, rng)
        provenance["calibration"] = {
            "run": cfg.calibration_run,
            "data_sha256": summary.get("data_sha256"),
            "prior_sha256": summary.get("prior_sha256"),
            "converged": summary.get("converged"),
        }
        if not summary.get("converged", False):
            messages.append(f"the calibration run {cfg.calibration_run} did NOT converge")
        messages.append(
            "ASSUMPTION (transfer mode): q and gamma calibrated on one design are carried over to "
            "every design; the paper's Fig. 12 shows they change with the electrode gap "
            "(q = 2.52, 2.10, 0.42; gamma = -0.27, -0.07, 0.13 for D_e = 20, 50, 100 um), so "
            "differences between designs are those of the parallel-plate geometry alone"
        )
        for spec in cfg.designs:
            per_design[spec.label] = draws
    elif cfg.mode == "separate":
        hashes = {}
        loaded = {spec.label: _read_run(spec.run) for spec in cfg.designs}
        # The same number of draws for every design, so draws can be paired.
        n = min([cfg.draws] + [next(iter(d.values())).size for d, _ in loaded.values()])
        for spec in cfg.designs:
            draws, summary = loaded[spec.label]
            per_design[spec.label] = _subsample(draws, n, rng)
            hashes[spec.label] = (
                summary.get("data_sha256"),
                summary.get("prior_sha256"),
                summary.get("likelihood"),
            )
            if not summary.get("converged", False):
                messages.append(f"the run of {spec.label!r} ({spec.run}) did NOT converge")
            provenance[spec.label] = {
                "run": spec.run,
                "data_sha256": hashes[spec.label][0],
                "prior_sha256": hashes[spec.label][1],
            }
        if len({h[1] for h in hashes.values()}) > 1:
            messages.append(
                "the designs were calibrated under DIFFERENT prior files; "
                "differences may reflect the priors"
            )
        if len({json.dumps(h[2], sort_keys=True) for h in hashes.values()}) > 1:
            messages.append("the designs were calibrated under DIFFERENT likelihoods")
        if len({h[0] for h in hashes.values()}) < len(hashes):
            messages.append("two or more designs were calibrated on the SAME data set")
        messages.append(
            "separate mode: each design calibrated on its own data; "
            "posteriors are independent across designs"
        )
    else:
        assert out_dir is not None
        draws_list, info = _joint_draws(cfg, out_dir, messages)
        provenance["joint"] = info
        for spec, draws in zip(cfg.designs, draws_list, strict=True):
            per_design[spec.label] = _subsample(draws, cfg.draws, rng)
        messages.append(
            f"joint mode: shared C1, C2 across designs; q and gamma per design "
            f"({'partially pooled' if cfg.joint_pooling == 'partial' else 'independent priors'})"
        )

    metrics = {
        spec.label: design_metrics(per_design[spec.label], spec.design, cfg.metrics, spec.label)
        for spec in cfg.designs
    }
    labels = [spec.label for spec in cfg.designs]
    table = {
        label: {
            name: dict(zip(("q05", "q50", "q95"), _quantiles(v), strict=True))
            for name, v in m.as_dict().items()
        }
        for label, m in metrics.items()
    }
    for label, m in metrics.items():
        table[label]["dynamic_range_force"]["censored_fraction"] = float(
            np.mean(m.dynamic_range_censored)
        )
    # Pairwise probabilities on the mean sensitivity. In transfer and joint mode the
    # designs share draws, so the comparison is per draw; in separate mode the
    # posteriors are independent, and pairing by index is a draw from their product.
    pairwise = {
        a: {
            b: _pair_probability(metrics[a].sensitivity_mean, metrics[b].sensitivity_mean)
            for b in labels
            if b != a
        }
        for a in labels
    }
    stack = np.vstack([metrics[label].sensitivity_mean for label in labels])
    best = np.bincount(np.argmax(stack, axis=0), minlength=len(labels)) / stack.shape[1]
    order = sorted(labels, key=lambda lab: -table[lab]["sensitivity_mean"]["q50"])
    ranking = [
        {
            "rank": i + 1,
            "design": lab,
            "sensitivity_mean_q50_fF_per_N": table[lab]["sensitivity_mean"]["q50"] * 1e15,
            "P_best": float(best[labels.index(lab)]),
        }
        for i, lab in enumerate(order)
    ]
    summary = {"metrics": table, "pairwise": pairwise, "ranking": ranking}

    sweep = None
    if cfg.sweep_field:
        base = per_design[labels[0]]
        sweep = {
            "field": cfg.sweep_field,
            "units": cfg.sweep_units,
            "values": list(cfg.sweep_values),
            "quantiles": {},
        }
        rows = {name: [] for name in METRIC_INFO}
        for v in cfg.sweep_values:
            design = design_from_mapping(
                {"units": cfg.sweep_units, cfg.sweep_field: v},
                source=f"sweep {cfg.sweep_field} = {v}",
            )
            m = design_metrics(
                base, design, cfg.metrics, f"{cfg.sweep_field} = {v:g} {cfg.sweep_units}"
            )
            for name, values in m.as_dict().items():
                rows[name].append(np.quantile(values, [0.05, 0.25, 0.5, 0.75, 0.95]))
        sweep["quantiles"] = {name: np.array(r).T.tolist() for name, r in rows.items()}
        summary["sweep"] = sweep
    summary["provenance"] = provenance
    return metrics, summary, messages, per_design


def compare(
    config: str | Path | CompareConfig, *, out: str | Path | None = None, force: bool = False
) -> CompareResult:
    """Run a comparison and write its report, tables and figures.

    Raises
    ------
    bayes_tactile.workflows.run.ResultExistsError
        A finished comparison is in the output directory and ``force`` is false.
    ValueError
        Invalid configuration or a design outside the model's validity.
    """
    from bayes_tactile.workflows.run import ResultExistsError

    cfg = config if isinstance(config, CompareConfig) else load_compare_config(config)
    out_dir = Path(out) if out is not None else Path(cfg.source).resolve().parent / cfg.name
    with directory_lock(out_dir):
        if (out_dir / "comparison.json").exists():
            if not force:
                raise ResultExistsError(
                    f"{out_dir}: holds a finished comparison; pass --force to move it aside"
                )
            move_aside(out_dir, COMPARE_FILES)
        metrics, summary, messages, per_design = compute_comparison(cfg, out_dir)
        summary.update(
            {
                "name": cfg.name,
                "mode": cfg.mode,
                "messages": messages,
                "source": cfg.source,
                "version": __version__,
            }
        )
        from bayes_tactile.workflows.compare.report import write_comparison_outputs

        write_comparison_outputs(cfg, out_dir, metrics, summary, per_design)
        atomic_write_json(out_dir / "comparison.json", _jsonable(summary))
    return CompareResult(out_dir, cfg.mode, metrics, summary, messages)


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, np.generic):
        return _jsonable(obj.item())
    return obj
