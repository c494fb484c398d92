"""What the package understood of a run's inputs: the short echo printed before it starts.

The sensor's geometry in micrometres and its eps_r with the source, the data's ranges
in the file's own units, the tests, points and unloading rows, how dC's sign was read,
and the likelihood and the prior in one line each: a new user's mistakes (a wrong
unit, a flipped sign, the wrong file) show before the sampler runs.
:func:`understood` gives it as ``{label: text}`` for a report; :func:`echo_lines`
formats it.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from bayes_tactile.data.measurements import Dataset
from bayes_tactile.physics import parameters, units
from bayes_tactile.physics.design import SensorDesign, SensorSpec

if TYPE_CHECKING:
    from bayes_tactile.workflows.config import RunConfig

#: The echo's first line.
ECHO_HEADING = "This is what I understood:"

#: Fields in the order of the paper's Fig. 5 description (section 3.1).
GEOMETRY_ORDER = ("H", "L_p", "w_p", "T_e", "T_p", "S_b", "D_e", "D_p", "w_e")


def _range(dataset: Dataset, column: str, values: np.ndarray) -> str:
    low, high = float(np.min(values)), float(np.max(values))
    lo, (hi, unit) = dataset.quote(column, low).split()[0], dataset.quote(column, high).split()
    return f"{lo} to {hi} {unit}"


def _capacitance_as_written(dataset: Dataset) -> str:
    """The capacitance column's range as the file wrote it (sign convention undone)."""
    assert dataset.dC is not None  # called for data with a capacitance column
    if dataset.capacitance == "C":
        assert dataset.baseline is not None  # an absolute C column has its baselines
        tests = dataset.test if dataset.test is not None else np.ones(dataset.n, dtype=int)
        C = dataset.dC + np.array([dataset.baseline[int(t)] for t in tests])
        return "C " + _range(dataset, "dC", C) + " as written (loading, U > 0)"
    convention = dataset.metadata.get("dC_convention")
    written = units.signed_change(dataset.dC, convention or "C - C0")
    note = f" as written ({convention})" if convention else ""
    return "dC " + _range(dataset, "dC", written) + note


def _sign_line(dataset: Dataset) -> str:
    assert dataset.dC is not None  # called for data with a capacitance column
    if dataset.capacitance == "C":
        assert dataset.zero_readings is not None  # an absolute C column has them
        baselines = ", ".join(
            f"test {test}: {dataset.quote('dC', c0)}"
            + (f" (mean of {n} readings)" if (n := dataset.zero_readings[test].size) > 1 else "")
            for test, c0 in (dataset.baseline or {}).items()
        )
        return (
            "absolute C; dC = C - C0 per test, C0 measured by the zero-displacement "
            f"reading(s) ({baselines}); the zero rows are not loading points"
        )
    convention = dataset.metadata.get("dC_convention")
    if convention is None:
        return "dC as C - C0 (eq. 12's sign)"
    sign = "negative" if np.median(dataset.dC) < 0 else "positive"
    return (
        f"the file's dC is {convention} (dC_convention line); fitted as C - C0, "
        f"{sign} here; eq. 12 gives C - C0 < 0 for this in-plane sensor"
    )


def geometry_line(design: SensorDesign) -> str:
    """Every length of ``design`` in micrometres, in the order of Fig. 5's description."""
    return ", ".join(f"{name} {getattr(design, name) * 1e6:.6g}" for name in GEOMETRY_ORDER) + " um"


def understood_inputs(
    sensor: SensorSpec,
    dataset: Dataset,
    *,
    likelihood: str,
    prior: str,
) -> dict[str, str]:
    """What a fit of ``dataset`` with ``sensor`` will use, as ``{label: one line}``.

    ``likelihood`` and ``prior`` are one line each; force and capacitance lines only
    when the data have them.
    """
    design = sensor.design
    out: dict[str, str] = {
        "sensor": f"{sensor.name} ({sensor.source})",
        "geometry": geometry_line(design),
        "eps_r": f"{design.eps_r:.6g} ({sensor.eps_r_source})",
        "data": f"{dataset.name} ({dataset.source})",
    }
    points = f"{dataset.n} loading points in {dataset.n_tests} test(s)"
    distinct = int(np.unique(dataset.U).size)
    if distinct < dataset.n:
        points += f" at {distinct} depths (repeats are independent observations)"
    if dataset.unloading is not None:
        points += f"; {dataset.unloading.n} unloading points kept for the report, not fitted"
    out["points"] = points
    out["depth"] = "U " + _range(dataset, "U", dataset.U)
    if dataset.F is not None:
        out["force"] = "F " + _range(dataset, "F", dataset.F)
    if dataset.dC is not None:
        out["capacitance"] = _capacitance_as_written(dataset)
        out["dC sign"] = _sign_line(dataset)
    out["likelihood"] = likelihood
    out["prior"] = prior
    return out


def understood(cfg: RunConfig, dataset: Dataset, prior: Any | None = None) -> dict[str, str]:
    """:func:`understood_inputs` of a run; with ``prior``, its title and sampled parameters."""
    used = [obs.describe() for obs in cfg.likelihood.observables]
    likelihood = "; ".join(used) if used else "none: the prior is sampled (prior_only)"
    prior_line = Path(cfg.prior).stem
    if prior is not None:
        title = prior.metadata.get("title") if prior.metadata else None
        free = set(prior.free_names)
        sampled = [p for p in parameters.MATERIAL if p in free]
        sampled += [p for p in cfg.likelihood.sampled_parameters() if p in free]
        fixed = sorted(set(prior.fixed_values))
        prior_line = f"{title or prior_line}; sampled: {', '.join(sampled)}"
        prior_line += f"; fixed: {', '.join(fixed)}" if fixed else ""
    info = understood_inputs(cfg.sensor, dataset, likelihood=likelihood, prior=prior_line)
    if dataset.capacitance == "C" and "dC" in cfg.likelihood.names():
        info = {
            **{k: v for k, v in info.items() if k != "prior"},
            "baseline": cfg.likelihood.baseline.describe(),
            "prior": info["prior"],
        }
    return info


def echo_lines(info: dict[str, str]) -> list[str]:
    """The echo as aligned ``label: text`` lines under a heading."""
    width = max(len(label) for label in info)
    return [ECHO_HEADING] + [f"  {label.ljust(width)}  {text}" for label, text in info.items()]
