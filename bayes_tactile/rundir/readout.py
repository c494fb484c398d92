"""Using a calibrated sensor: the force behind a capacitance reading, and the reading at a force.

:mod:`bayes_tactile.predict.core` applied to a run directory, with units and the sign
convention handled at the door. The sensor loses capacitance under load (eq. 12); a
reading is by default the decrease ``C0 - C`` (positive, as Table 1), with
``signed=True`` it is ``C - C0``. A sign that would mean an increase is refused, never
flipped. Capacitance outputs are always the decrease ``C0 - C``.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import os
import re
import warnings
from collections.abc import Iterable, Iterator, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from bayes_tactile.data.csv_reader import read_number
from bayes_tactile.io.errors import UserError
from bayes_tactile.io.toml import read_bounded
from bayes_tactile.physics import model, units
from bayes_tactile.predict import core as predict
from bayes_tactile.predict.batch import ForceReadout
from bayes_tactile.rundir import display
from bayes_tactile.rundir.read import Run, load_run

if TYPE_CHECKING:
    import pandas as pd

__all__ = [
    "EXTRAPOLATION_MARGIN",
    "MIN_REACHING",
    "noise_floor",
    "ReadoutError",
    "forces_from_capacitances",
    "capacitances_from_forces",
    "read_values_csv",
    "iter_values_csv",
    "iter_forces_from_capacitances",
    "iter_capacitances_from_forces",
    "STREAM_CHUNK",
    "COLUMNS",
    "ExtrapolationWarning",
    "CAPACITANCE_UNITS",
    "FORCE_UNITS",
    "Prediction",
    "force_from_capacitance",
    "capacitance_from_force",
]

#: Units accepted for a capacitance change (factor to farads).
CAPACITANCE_UNITS = units.CAPACITANCE
#: Units accepted for a force (factor to newtons).
FORCE_UNITS = units.FORCE

_DISPLAY = {"force": units.display("N"), "capacitance": units.display("F")}

#: Least share of the posterior draws whose mean curve must reach the given value
#: (a reading or a force) within 0 < U <= U_max, in both directions.
MIN_REACHING = 0.99
#: A prediction is flagged as extrapolated when its median displacement lies outside
#: the calibration data's depths by more than this share of their span.
EXTRAPOLATION_MARGIN = 0.05


class ReadoutError(UserError, ValueError):
    """A reading or force the calibrated sensor cannot turn into a prediction."""


class ExtrapolationWarning(UserWarning):
    """A prediction whose displacement lies outside the depths the run was calibrated on."""


@dataclasses.dataclass(frozen=True, repr=False)
class Prediction(display.Headline):
    """A posterior predictive of one quantity from a run, in display units.

    ``quantity`` is ``"force"`` (N) or ``"capacitance"`` (the decrease ``C0 - C``, fF);
    ``median``, ``lower``, ``upper`` the median and central ``level`` interval in
    ``unit``; ``given`` what was given (as typed, and ``value_si``); ``predictive`` the
    SI samples behind it; ``coverage`` the share of draws reaching the given value;
    ``calibrated_U`` the calibration data's depth range (m); ``extrapolated`` whether
    the median displacement lies outside it.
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
    coverage: float = 1.0
    calibrated_U: tuple[float, float] = (math.nan, math.nan)
    extrapolated: bool = False

    def _headline(self) -> tuple[dict[str, Any], list[tuple[str, ...]], tuple[str, ...]]:
        g = self.given
        given = f"{g.get('quantity')} {g.get('value'):g} {g.get('unit')}"
        if g.get("convention"):
            given += f" ({g['convention']})"
        fields = {
            "run": self.run_name,
            "given": given,
            "converged": self.converged,
            "extrapolated": self.extrapolated,
        }
        quantity = "force" if self.quantity == "force" else "capacitance decrease C0 - C"
        row = (quantity, f"{self.median:.4g}", f"[{self.lower:.4g}, {self.upper:.4g}]", self.unit)
        header = ("quantity", "median", f"{100 * self.level:g}% interval", "unit")
        return fields, [row], header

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
            "coverage": self.coverage,
            "calibrated_U_um": [1e6 * u for u in self.calibrated_U],
            "median_U_um": 1e6 * float(np.median(p.U)),
            "extrapolated": self.extrapolated,
        }

    def warning(self) -> str | None:
        """One line saying the prediction is an extrapolation, or None."""
        if not self.extrapolated:
            return None
        lo, hi = (1e6 * u for u in self.calibrated_U)
        return (
            f"{self.given['quantity']} {self.given['value']:g} {self.given['unit']} means a "
            f"depth of about {1e6 * float(np.median(self.predictive.U)):.3g} um, outside the "
            f"calibration data's {lo:.3g}-{hi:.3g} um: the model is extrapolated"
        )


def _as_run(run: Run | str | os.PathLike[str]) -> Run:
    return run if isinstance(run, Run) else load_run(run)


def calibrated_depths(run: Run) -> tuple[float, float]:
    """Smallest and largest displacement of the run's calibration data, metres."""
    U = np.asarray(run.dataset.U, dtype=float)
    return float(U.min()), float(U.max())


def is_extrapolated(U: float, calibrated: tuple[float, float]) -> bool:
    """Whether depth ``U`` lies outside ``calibrated`` by more than the margin."""
    lo, hi = calibrated
    margin = EXTRAPOLATION_MARGIN * (hi - lo)
    return not lo - margin <= U <= hi + margin


def _check_coverage(p: predict.Predictive, shown: str, run: Run) -> float:
    """The one coverage rule of both directions: at least MIN_REACHING of the draws."""
    share = p.n_draws_reaching / p.n_draws
    if share >= MIN_REACHING:
        return share
    if p.quantity == "F":
        hint = (
            "the reading is beyond what most calibrated curves reach for 0 < U <= U_max "
            "(a larger U_max extends it, if the sensor was pressed that deep)"
        )
    else:
        mu0 = run.draws().mu0
        F0 = float(np.median(mu0)) * float(
            model.force_per_mu0(np.array([1e-6 * run.design.H]), run.design)[0]
        )
        hint = (
            "the model's force does not vanish as U -> 0 (eq. 7: F(0+) = "
            f"{F0:.3g} N at the posterior median mu0), so smaller forces are outside its "
            "range; larger ones need a larger U_max"
        )
    raise ReadoutError(
        f"{shown}: only {100 * share:.3g}% of the posterior draws ({p.n_draws_reaching} of "
        f"{p.n_draws}) reach this value within 0 < U <= U_max (at least "
        f"{100 * MIN_REACHING:g}% needed); {hint}"
    )


def noise_floor(run: Run, level: float = 0.90) -> float | None:
    """Half-width (F) of the central ``level`` interval of a reading at zero change.

    The posterior median over the draws; None when the noise is proportional to the
    change or the run has no capacitance likelihood.
    """
    noise = run.likelihood.get("dC")
    if noise is None or noise.proportional:
        return None
    sigma, nu = noise.parameters(run.draws())
    return float(np.median(noise.ppf(0.5 + level / 2, 0.0, sigma, nu)))


def _check_above_noise(floor: float | None, dC: float, level: float, shown: str) -> None:
    """Refuse a reading within ``floor`` (:func:`noise_floor`) of no change, naming it."""
    if floor is not None and abs(dC) <= floor:
        raise ReadoutError(
            f"{shown}: within the capacitance noise: at zero change {100 * level:g}% of "
            f"readings fall within +-{floor * 1e15:.3g} fF (the run's dC noise, posterior "
            "median), so this reading cannot be told from no load; the smallest reading "
            f"this calibration resolves at the {100 * level:g}% level is {floor * 1e15:.3g} fF"
        )


def _finish(prediction: Prediction, run: Run, p: predict.Predictive, shown: str) -> Prediction:
    coverage = _check_coverage(p, shown, run)
    lo, hi = calibrated_depths(run)
    median_U = float(np.median(p.U))
    out = dataclasses.replace(
        prediction,
        coverage=coverage,
        calibrated_U=(lo, hi),
        extrapolated=is_extrapolated(median_U, (lo, hi)),
    )
    message = out.warning()
    if message is not None:
        warnings.warn(message, ExtrapolationWarning, stacklevel=3)
    return out


def _factor(unit: str, table: Mapping[str, float], what: str) -> float:
    try:
        return table[unit]
    except KeyError:
        raise ReadoutError(f"unit {unit!r} for a {what}; allowed: {list(table)}") from None


def _finite(value: float, what: str) -> float:
    value = float(value)
    if not math.isfinite(value):
        raise ReadoutError(f"{what} = {value!r} is not a finite number")
    return value


def _rng(run: Run, seed: int | None) -> tuple[np.random.Generator, int]:
    seed = int(run.summary.get("seed", 0)) if seed is None else int(seed)
    return np.random.default_rng(np.random.SeedSequence([seed, 5])), seed


def reading_to_si(value: float, unit: str = "fF", *, signed: bool = False) -> float:
    """A reading (``C0 - C``, or ``C - C0`` if ``signed``) as ``C - C0`` in farads.

    Zero, and a sign that would mean an increase, are refused.
    """
    value = _finite(value, "capacitance change")
    factor = _factor(unit, CAPACITANCE_UNITS, "capacitance change")
    size = abs(value)
    if value == 0:
        raise ReadoutError(
            "a capacitance change of 0 means no load; the model's force does not vanish as "
            "U -> 0 (eq. 7), so it has no force to give"
        )
    if not signed and value < 0:
        raise ReadoutError(
            f"capacitance change {value:g} {unit} is negative, but it is read as the decrease "
            f"C0 - C (positive for this sensor, as Table 1 lists it). If the capacitance fell by "
            f"{size:g} {unit}, give {size:g}; to give the signed change C - C0 = {value:g} {unit}, "
            "add --signed (signed=True)"
        )
    if signed and value > 0:
        raise ReadoutError(
            f"signed capacitance change C - C0 = {value:g} {unit} is positive: an increase, which "
            f"this sensor cannot produce under a normal load (eq. 12). If the capacitance fell by "
            f"{size:g} {unit}, give C - C0 = {-size:g} with --signed, or {size:g} without it"
        )
    return units.signed_change(value, "C - C0" if signed else "C0 - C") * factor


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

    ``value``: the decrease ``C0 - C`` (positive), or ``C - C0`` with ``signed``;
    ``level``: of the central interval; ``seed``: default the run's; ``U_max``: upper
    end of the force prior's range (default ``0.5 H``). Raises :class:`ReadoutError`
    for an ambiguous sign, an unknown unit, a reading outside the calibrated curves'
    range or within the noise of zero change (:func:`noise_floor`).
    """
    run = _as_run(run)
    dC = reading_to_si(value, unit, signed=signed)
    convention = "C - C0" if signed else "C0 - C"
    shown = f"reading {convention} = {value:g} {unit}"
    _check_above_noise(noise_floor(run, level), dC, level, shown)
    rng, seed = _rng(run, seed)
    try:
        p = predict.predict_force_from_dC(
            run.draws(), run.design, dC, rng, run.likelihood, U_max=U_max, level=level
        )
    except ValueError as err:
        raise ReadoutError(f"{shown}: {err}") from None
    given = {
        "quantity": "capacitance change",
        "value": float(value),
        "unit": unit,
        "convention": convention,
        "value_si": dC,
        "unit_si": "F (C - C0)",
    }
    prediction = Prediction(
        "force", "N", p.median, p.lower, p.upper, p.level, given, p, run.name, run.converged, seed
    )
    return _finish(prediction, run, p, shown)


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

    ``value``: compression positive; the rest as :func:`force_from_capacitance`. The
    prediction is the decrease ``C0 - C`` in fF. Raises :class:`ReadoutError` for an
    unknown unit or a force fewer than ``MIN_REACHING`` of the draws produce.
    """
    run = _as_run(run)
    force = _finite(value, "force") * _factor(unit, FORCE_UNITS, "force")
    rng, seed = _rng(run, seed)
    try:
        p = predict.predict_dC_from_force(
            run.draws(), run.design, force, rng, run.likelihood, U_max=U_max, level=level
        )
    except ValueError as err:
        raise ReadoutError(f"F = {value:g} {unit}: {err}") from None
    scale = _DISPLAY["capacitance"][1]
    given = {
        "quantity": "force",
        "value": float(value),
        "unit": unit,
        "value_si": force,
        "unit_si": "N",
    }
    # C0 - C = -(C - C0): the lower quantile of the decrease is minus the upper of C - C0.
    prediction = Prediction(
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
    return _finish(prediction, run, p, f"F = {value:g} {unit}")


# --------------------------------------------------------------------------- batches


def read_values_csv(path: str | os.PathLike[str]) -> tuple[str, str, list[float]]:
    """``(quantity, unit, values)`` of a file of readings headed ``dC [UNIT]`` or ``F [UNIT]``.

    ``#`` lines and blank lines are skipped; every other line holds one finite number.
    """
    quantity, unit, values = iter_values_csv(path)
    return quantity, unit, list(values)


#: Largest readings file (bytes): a recorded trace of a few million readings.
MAX_READINGS_BYTES = 50_000_000


def _lines(text: str) -> Iterator[tuple[int, str]]:
    """``(line number, line)`` of ``text``, one at a time (no list of every line)."""
    start, number = 0, 0
    while start < len(text):
        end = text.find("\n", start)
        end = len(text) if end < 0 else end
        number += 1
        yield number, text[start:end]
        start = end + 1


def iter_values_csv(path: str | os.PathLike[str]) -> tuple[str, str, Iterator[float]]:
    """:func:`read_values_csv` with the values given one at a time (the header checked at once)."""
    data = read_bounded(Path(path), MAX_READINGS_BYTES, what="readings file", error=ReadoutError)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as err:
        raise ReadoutError(f"{path}: not UTF-8 text ({err})") from None
    del data
    rows = (
        (number, line.strip())
        for number, line in _lines(text)
        if line.strip() and not line.lstrip().startswith("#")
    )
    first = next(rows, None)
    if first is None:
        raise ReadoutError(f"{path}: no header; the first line must be 'dC [fF]' or 'F [N]'")
    number, header = first
    match = re.fullmatch(r"(dC|F)\s*\[\s*(\w+)\s*\]", header.strip().strip('"'))
    units = {"dC": CAPACITANCE_UNITS, "F": FORCE_UNITS}
    if match is None or match.group(2) not in units[match.group(1)]:
        raise ReadoutError(
            f"{path}: line {number}: header {header!r}; allowed: 'dC [UNIT]' with UNIT one of "
            f"{list(CAPACITANCE_UNITS)}, or 'F [UNIT]' with UNIT one of {list(FORCE_UNITS)}"
        )
    second = next(rows, None)
    if second is None:
        raise ReadoutError(f"{path}: no readings below the header")

    def values() -> Iterator[float]:
        for number, line in itertools.chain([second], rows):
            try:
                yield read_number(line)
            except ValueError as err:
                raise ReadoutError(f"{path}: line {number}: {line!r} {err}") from None

    return match.group(1), match.group(2), values()


def _row(value: float, unit: str, level: float) -> dict[str, Any]:
    return {"value": value, "unit": unit, "level": level, "status": "ok", "reason": ""}


#: The columns of a batch of predictions, in order: the table's and the rows' of
#: ``bayes-tactile predict --dC-file/--force-file`` (its CSV).
COLUMNS = (
    "value",
    "unit",
    "convention",
    "median",
    "lower",
    "upper",
    "level",
    "coverage",
    "median_U_um",
    "extrapolated",
    "method",
    "ess",
    "status",
    "reason",
)
#: The columns of a batch of forces the capacitance direction has not.
_FORCE_ONLY = ("convention", "method", "ess")


def _table(rows: Iterable[dict[str, Any]], unit: str, predicted: str) -> pd.DataFrame:
    """The rows as a ``pandas.DataFrame``, index ``reading``, units in ``attrs["units"]``."""
    import pandas as pd

    columns = [c for c in COLUMNS if predicted == "N" or c not in _FORCE_ONLY]
    table = pd.DataFrame.from_records(list(rows), columns=columns)
    table.index.name = "reading"
    table.attrs["units"] = {
        "value": unit,
        "median": predicted,
        "lower": predicted,
        "upper": predicted,
        "median_U_um": "um",
    }
    return table


def forces_from_capacitances(
    run: Run | str | os.PathLike[str],
    values: Iterable[float],
    *,
    unit: str = "fF",
    signed: bool = False,
    level: float = 0.90,
    seed: int | None = None,
) -> pd.DataFrame:
    """The force behind each of many capacitance readings: a table, one row each.

    A ``pandas.DataFrame`` of the :data:`COLUMNS` (index ``reading``; units in
    ``attrs["units"]``), from :class:`bayes_tactile.predict.batch.ForceReadout`. A
    reading the coverage rule refuses, or one within the noise of zero
    (:func:`noise_floor`), has ``status = "refused"`` and the reason.
    """
    rows = iter_forces_from_capacitances(
        run, values, unit=unit, signed=signed, level=level, seed=seed
    )
    return _table(rows, unit, "N")


#: Readings predicted together by the streaming read-outs (their rows are then given).
STREAM_CHUNK = 4096


def iter_forces_from_capacitances(
    run: Run | str | os.PathLike[str],
    values: Iterable[float],
    *,
    unit: str = "fF",
    signed: bool = False,
    level: float = 0.90,
    seed: int | None = None,
) -> Iterator[dict[str, Any]]:
    """:func:`forces_from_capacitances` one row at a time, :data:`STREAM_CHUNK` readings at once."""
    run = _as_run(run)
    rng, _ = _rng(run, seed)
    readout = ForceReadout(run.draws(), run.design, run.likelihood, rng)
    calibrated = calibrated_depths(run)
    floor = noise_floor(run, level)
    for chunk in _chunks(values, STREAM_CHUNK):
        yield from _force_rows(readout, rng, calibrated, floor, chunk, unit, signed, level)


def _chunks(values: Iterable[float], size: int) -> Iterator[list[float]]:
    iterator = iter(values)
    while chunk := list(itertools.islice(iterator, size)):
        yield chunk


def _force_rows(
    readout: ForceReadout,
    rng: np.random.Generator,
    calibrated: Any,
    floor: float | None,
    values: list[float],
    unit: str,
    signed: bool,
    level: float,
) -> list[dict[str, Any]]:
    rows: list[dict[str, Any]] = []
    accepted: dict[int, float] = {}  # row -> C - C0 of each reading the coverage rule keeps
    for value in values:
        row = _row(value, unit, level) | {"convention": "C - C0" if signed else "C0 - C"}
        try:
            y = reading_to_si(value, unit, signed=signed)
            _check_above_noise(floor, y, level, f"reading {row['convention']} = {value:g} {unit}")
            coverage = readout.coverage(y)
            row["coverage"] = coverage
            if coverage < MIN_REACHING:
                raise ReadoutError(
                    f"only {100 * coverage:.3g}% of the posterior draws reach this reading "
                    f"(at least {100 * MIN_REACHING:g}% needed)"
                )
        except ReadoutError as err:
            row |= {"status": "refused", "reason": str(err)}
        else:
            accepted[len(rows)] = y
        rows.append(row)
    predicted = readout.predict_many(list(accepted.values()), rng, level=level)
    for index, b in zip(accepted, predicted, strict=True):
        rows[index] |= {
            "median": b.median,
            "lower": b.lower,
            "upper": b.upper,
            "median_U_um": 1e6 * b.median_U,
            "extrapolated": is_extrapolated(b.median_U, calibrated),
            "ess": b.ess,
            "method": b.method,
        }
    return rows


def capacitances_from_forces(
    run: Run | str | os.PathLike[str],
    values: Iterable[float],
    *,
    unit: str = "N",
    level: float = 0.90,
    seed: int | None = None,
) -> pd.DataFrame:
    """The capacitance decrease ``C0 - C`` (fF) expected at each of many forces: a table.

    A ``pandas.DataFrame`` as :func:`forces_from_capacitances` gives, one row per force
    (``median``, ``lower``, ``upper`` in fF; no ``convention``, ``method``, ``ess``).
    """
    rows = iter_capacitances_from_forces(run, values, unit=unit, level=level, seed=seed)
    return _table(rows, unit, "fF")


def iter_capacitances_from_forces(
    run: Run | str | os.PathLike[str],
    values: Iterable[float],
    *,
    unit: str = "N",
    level: float = 0.90,
    seed: int | None = None,
) -> Iterator[dict[str, Any]]:
    """:func:`capacitances_from_forces` one row at a time (bounded memory for any number)."""
    run = _as_run(run)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ExtrapolationWarning)  # the row carries the flag
        for value in values:
            row = _row(value, unit, level)
            try:
                p = capacitance_from_force(run, value, unit=unit, level=level, seed=seed)
            except ReadoutError as err:
                yield row | {"status": "refused", "reason": str(err)}
                continue
            yield (
                row
                | {
                    "median": p.median,
                    "lower": p.lower,
                    "upper": p.upper,
                    "coverage": p.coverage,
                    "median_U_um": 1e6 * float(np.median(p.predictive.U)),
                    "extrapolated": p.extrapolated,
                }
            )
