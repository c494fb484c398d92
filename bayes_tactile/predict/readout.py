"""Using a calibrated sensor: the force behind a capacitance reading, and the reading at a force.

These are :func:`bayes_tactile.predict.core.predict_force_from_dC` and
:func:`~bayes_tactile.predict.core.predict_dC_from_force` applied to a run directory, with
units and the sign convention handled at the door. For a notebook::

    from bayes_tactile.predict.readout import force_from_capacitance
    p = force_from_capacitance("runs/paper-table1", 3.0)          # C0 - C = 3 fF
    p.median, p.interval                                          # newtons
    force_from_capacitance("runs/paper-table1", -3.0, signed=True)  # the same reading

Sign convention
---------------
This in-plane sensor *loses* capacitance under load (eq. 12 gives ``C - C0 < 0``;
docs/paper.md §4). A reading is given, by default, as the size of the change, the
decrease ``C0 - C``, a positive number, as Table 1 lists it. With ``signed=True`` it
is ``C - C0`` (negative). A negative value without ``signed=True``, or a positive one
with it, would be a capacitance increase the model cannot produce; it is refused
with a message that shows both ways of writing the reading, never silently flipped.
Capacitance outputs are always the decrease ``C0 - C``.
"""

from __future__ import annotations

import dataclasses
import math
import os
from typing import Any

import numpy as np

from bayes_tactile.physics import model
from bayes_tactile.predict import core as predict
from bayes_tactile.workflows.rundir import Run, load_run

__all__ = [
    "CAPACITANCE_UNITS",
    "FORCE_UNITS",
    "Prediction",
    "force_from_capacitance",
    "capacitance_from_force",
]

#: Units accepted for a capacitance change (factor to farads).
CAPACITANCE_UNITS = {"F": 1.0, "pF": 1e-12, "fF": 1e-15, "aF": 1e-18}
#: Units accepted for a force (factor to newtons).
FORCE_UNITS = {"N": 1.0, "mN": 1e-3}

_DISPLAY = {"force": ("N", 1.0), "capacitance": ("fF", 1e15)}

#: Least share of the posterior draws that must reach a force for a capacitance
#: prediction: the others cannot produce it within 0 < U <= U_max, and the rest alone
#: would give a prediction conditional on, say, only the softest sensors.
MIN_REACHING = 0.99


@dataclasses.dataclass(frozen=True)
class Prediction:
    """A posterior predictive of one quantity from a run, in display units.

    Attributes
    ----------
    quantity : {"force", "capacitance"}
        The predicted quantity: the applied force (N), or the capacitance decrease
        ``C0 - C`` of a new reading (fF).
    unit : str
        ``"N"`` or ``"fF"``.
    median, lower, upper : float
        Median and central ``level`` interval, in ``unit``.
    level : float
    given : dict
        What was given: ``quantity``, ``value`` and ``unit`` as typed, the
        ``convention`` of a capacitance, and ``value_si`` (newtons, or ``C - C0`` in
        farads).
    predictive : bayes_tactile.predict.core.Predictive
        The samples behind it, SI units (a capacitance as ``C - C0``).
    run_name : str
    converged : bool
        Whether the run's sampler converged; predictions from a run that did not
        are not trustworthy.
    seed : int
    """

    quantity: str
    unit: str
    median: float
    lower: float
    upper: float
    level: float
    given: dict[str, Any]
    predictive: predict.Predictive
    run_name: str
    converged: bool
    seed: int

    @property
    def interval(self) -> tuple[float, float]:
        """Central ``level`` interval ``(lower, upper)`` in :attr:`unit`."""
        return self.lower, self.upper

    def to_dict(self) -> dict[str, Any]:
        """Plain data for JSON (no samples)."""
        p = self.predictive
        return {
            "run": self.run_name,
            "converged": self.converged,
            "given": dict(self.given),
            "quantity": self.quantity,
            "unit": self.unit,
            "level": self.level,
            "median": self.median,
            "lower": self.lower,
            "upper": self.upper,
            "si": {
                "quantity": p.quantity,
                "unit": p.unit,
                "median": p.median,
                "lower": p.lower,
                "upper": p.upper,
            },
            "n_draws": p.n_draws,
            "n_draws_reaching": p.n_draws_reaching,
            "n_samples": int(p.samples.size),
            "seed": self.seed,
        }


def _as_run(run: Run | str | os.PathLike[str]) -> Run:
    return run if isinstance(run, Run) else load_run(run)


def _factor(unit: str, table: dict[str, float], what: str) -> float:
    try:
        return table[unit]
    except KeyError:
        raise ValueError(f"unit {unit!r} for a {what}; allowed: {list(table)}") from None


def _finite(value: float, what: str) -> float:
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{what} = {value!r} is not a finite number")
    return value


def _rng(run: Run, seed: int | None) -> tuple[np.random.Generator, int]:
    seed = int(run.summary.get("seed", 0)) if seed is None else int(seed)
    return np.random.default_rng(np.random.SeedSequence([seed, 5])), seed


def reading_to_si(value: float, unit: str = "fF", *, signed: bool = False) -> float:
    """Convert a capacitance reading to ``C - C0`` in farads, refusing an ambiguous sign.

    Parameters
    ----------
    value : float
        The decrease ``C0 - C`` (default, positive) or, with ``signed``, ``C - C0``.
    unit : {"F", "pF", "fF", "aF"}
    signed : bool

    Raises
    ------
    ValueError
        A value of the sign that would mean a capacitance increase, or zero.
    """
    value = _finite(value, "capacitance change")
    factor = _factor(unit, CAPACITANCE_UNITS, "capacitance change")
    size = abs(value)
    if value == 0:
        raise ValueError(
            "a capacitance change of 0 means no load; the model's force does not vanish as "
            "U -> 0 (eq. 7), so it has no force to give"
        )
    if not signed and value < 0:
        raise ValueError(
            f"capacitance change {value:g} {unit} is negative, but it is read as the decrease "
            f"C0 - C (positive for this sensor, as Table 1 lists it). If the capacitance fell by "
            f"{size:g} {unit}, give {size:g}; to give the signed change C - C0 = {value:g} {unit}, "
            "add --signed (signed=True)"
        )
    if signed and value > 0:
        raise ValueError(
            f"signed capacitance change C - C0 = {value:g} {unit} is positive: an increase, which "
            f"this sensor cannot produce under a normal load (eq. 12). If the capacitance fell by "
            f"{size:g} {unit}, give C - C0 = {-size:g} with --signed, or {size:g} without it"
        )
    return (value if signed else -value) * factor


def force_from_capacitance(
    run: Run | str | os.PathLike[str],
    value: float,
    *,
    unit: str = "fF",
    signed: bool = False,
    level: float = 0.90,
    seed: int | None = None,
    U_max: float | None = None,
) -> Prediction:
    """Posterior predictive of the applied force behind one capacitance reading.

    Parameters
    ----------
    run : Run or path
        A run directory or a loaded :class:`~bayes_tactile.workflows.rundir.Run`.
    value : float
        The reading: the decrease ``C0 - C`` (positive), or ``C - C0`` with ``signed``.
    unit : {"fF", "pF", "aF", "F"}
    signed : bool
        Read ``value`` as ``C - C0``.
    level : float
        Probability of the central interval.
    seed : int, optional
        Default: the run's seed (so the same call gives the same numbers).
    U_max : float, metres, optional
        Upper end of the force prior's range (default ``0.5 H``, see
        :func:`bayes_tactile.predict.core.predict_force_from_dC`).

    Returns
    -------
    Prediction
        ``quantity = "force"``, newtons.

    Raises
    ------
    ValueError
        Ambiguous sign, unknown unit, a reading outside the calibrated curves' range.
    """
    run = _as_run(run)
    dC = reading_to_si(value, unit, signed=signed)
    rng, seed = _rng(run, seed)
    try:
        p = predict.predict_force_from_dC(
            run.draws(), run.design, dC, rng, run.likelihood, U_max=U_max, level=level
        )
    except ValueError as err:
        shown = f"C - C0 = {value:g}" if signed else f"C0 - C = {value:g}"
        raise ValueError(f"reading {shown} {unit}: {err}") from None
    given = {
        "quantity": "capacitance change",
        "value": float(value),
        "unit": unit,
        "convention": "C - C0" if signed else "C0 - C",
        "value_si": dC,
        "unit_si": "F (C - C0)",
    }
    return Prediction(
        "force", "N", p.median, p.lower, p.upper, p.level, given, p, run.name, run.converged, seed
    )


def capacitance_from_force(
    run: Run | str | os.PathLike[str],
    value: float,
    *,
    unit: str = "N",
    level: float = 0.90,
    seed: int | None = None,
    U_max: float | None = None,
) -> Prediction:
    """Posterior predictive of a new capacitance reading at a known applied force.

    Parameters
    ----------
    run : Run or path
    value : float
        Applied force, compression positive.
    unit : {"N", "mN"}
    level, seed, U_max
        As :func:`force_from_capacitance`.

    Returns
    -------
    Prediction
        ``quantity = "capacitance"``: the decrease ``C0 - C`` in fF (the quantiles
        of ``C - C0`` flipped).

    Raises
    ------
    ValueError
        Unknown unit, or a force that fewer than :data:`MIN_REACHING` of the draws
        can produce within ``0 < U <= U_max`` (the force does not vanish as U -> 0,
        eq. 7).
    """
    run = _as_run(run)
    force = _finite(value, "force") * _factor(unit, FORCE_UNITS, "force")
    rng, seed = _rng(run, seed)
    p = predict.predict_dC_from_force(
        run.draws(), run.design, force, rng, run.likelihood, U_max=U_max, level=level
    )
    if p.n_draws_reaching < MIN_REACHING * p.n_draws:
        share = p.n_draws_reaching / p.n_draws
        mu0 = predict.mu0_draws(run.draws(["mu0"]) if "mu0" in run.parameter_names else run.draws())
        H = run.design.H
        F0 = float(np.median(mu0)) * float(model.force_per_mu0(np.array([1e-6 * H]), run.design)[0])
        raise ValueError(
            f"F = {value:g} {unit}: only {100 * share:.3g}% of the posterior draws produce this "
            f"force within 0 < U <= U_max (at least {100 * MIN_REACHING:g}% needed). The model's "
            f"force does not vanish as U -> 0 (eq. 7: F(0+) = {F0:.3g} N at the posterior median "
            "mu0), so smaller forces are outside its range; larger ones need a larger U_max"
        )
    scale = _DISPLAY["capacitance"][1]
    given = {
        "quantity": "force",
        "value": float(value),
        "unit": unit,
        "value_si": force,
        "unit_si": "N",
    }
    # C0 - C = -(C - C0): the lower quantile of the decrease is minus the upper of C - C0.
    return Prediction(
        "capacitance",
        "fF",
        -p.median * scale,
        -p.upper * scale,
        -p.lower * scale,
        p.level,
        given,
        p,
        run.name,
        run.converged,
        seed,
    )
