"""A measured dataset in SI units (:class:`Dataset`), and one built from arrays.

The CSV format a lab writes is read by :mod:`.csv_reader`; the checks of a dataset
against a sensor design are in :mod:`.design_checks`.
"""

from __future__ import annotations

import dataclasses
import hashlib

import numpy as np
from numpy.typing import NDArray

from bayes_tactile.io.errors import UserError
from bayes_tactile.physics import units

#: Unit scales of the measured columns, to SI.
COLUMN_UNITS = {
    "U": units.LENGTH,
    "F": units.FORCE,
    "dC": units.CAPACITANCE,
    "C": units.CAPACITANCE,
}
#: Columns without a unit: which test, which loading cycle, which branch.
LABEL_COLUMNS = ("test", "repeat", "direction")


class DataError(UserError, ValueError):
    """A data file that cannot be trusted: the message names the file, the line and the reason."""


@dataclasses.dataclass(frozen=True)
class Dataset:
    """Measurements in SI units: the rows the fit uses, and what the file said around them.

    ``U`` (m), ``F`` (N, compression positive) and ``dC`` (``C - C0`` in F, negative
    for this sensor; an absolute ``C`` column minus its test's zero reading) of the
    fitted rows (loading, ``U > 0``), in file order; ``test`` and ``repeat`` their
    labels, ``lines`` their file lines. ``metadata`` is the file's ``#`` block, ``units``
    each column's unit as written, ``sha256`` the hash of its bytes. For an absolute
    ``C`` column: ``baseline`` ``{test: mean zero reading}`` (the frame ``C0`` is
    measured from; ``C0`` itself is a likelihood parameter), ``zero_readings`` the
    readings, and ``order`` / ``zero_order`` each reading's position within its test.
    ``unloading`` holds the unloading rows, for reports; ``notes`` what the loader
    accepted but a user should know.
    """

    name: str
    U: NDArray[np.float64]
    F: NDArray[np.float64] | None
    dC: NDArray[np.float64] | None
    metadata: dict[str, str]
    source: str
    sha256: str
    test: NDArray[np.int64] | None = None
    repeat: NDArray[np.int64] | None = None
    lines: tuple[int, ...] | None = None
    units: dict[str, str] = dataclasses.field(default_factory=dict)
    capacitance: str | None = None
    baseline: dict[int, float] | None = None
    zero_readings: dict[int, NDArray[np.float64]] | None = None
    order: NDArray[np.int64] | None = None
    zero_order: dict[int, NDArray[np.int64]] | None = None
    unloading: Dataset | None = None
    metadata_lines: dict[str, int] = dataclasses.field(default_factory=dict)
    notes: tuple[str, ...] = ()

    @property
    def n(self) -> int:
        """Number of fitted observations (rows)."""
        return int(self.U.size)

    @property
    def n_tests(self) -> int:
        """Number of distinct tests (1 without a ``test`` column)."""
        return 1 if self.test is None else int(np.unique(self.test).size)

    def observables(self) -> tuple[str, ...]:
        """The observables present, from ``("F", "dC")``."""
        return tuple(name for name in ("F", "dC") if getattr(self, name) is not None)

    def where(self, i: int) -> str:
        """``"line 8"`` (a file) or ``"row 3"`` (arrays) for fitted row ``i``."""
        return f"line {self.lines[i]}" if self.lines is not None else f"row {i + 1}"

    def quote(self, column: str, value_si: float) -> str:
        """``value_si`` in the file's unit for ``column``, e.g. ``"20 um"`` (no rounding noise)."""
        key = "C" if column == "dC" and self.capacitance == "C" else column
        unit = self.units.get(key)
        if unit is None:
            unit = {"U": "m", "F": "N", "dC": "F"}[column]
            return f"{value_si:.12g} {unit}"
        return f"{value_si / COLUMN_UNITS[key][unit]:.12g} {unit}"


def dataset_from_arrays(
    U,
    F=None,
    dC=None,
    *,
    name: str = "synthetic",
    metadata: dict[str, str] | None = None,
) -> Dataset:
    """Build a dataset from SI arrays (``dC`` as ``C - C0``): finite, equal lengths, ``U > 0``.

    Repeated and unordered displacements are accepted (a stored run of several tests).
    """
    U = np.asarray(U, dtype=float)
    columns = {"U": U}
    if F is not None:
        columns["F"] = np.asarray(F, dtype=float)
    if dC is not None:
        columns["dC"] = np.asarray(dC, dtype=float)
    n = U.size
    if n == 0:
        raise DataError(f"{name}: no data rows")
    for key, values in columns.items():
        if values.shape != (n,):
            raise DataError(f"{name}: column {key} has shape {values.shape}, expected ({n},)")
        bad = np.flatnonzero(~np.isfinite(values))
        if bad.size:
            raise DataError(
                f"{name}: row {bad[0] + 1}: {key} = {float(values[bad[0]])!r} "
                "is not a finite number"
            )
    nonpos = np.flatnonzero(U <= 0)
    if nonpos.size:
        raise DataError(
            f"{name}: row {nonpos[0] + 1}: U = {float(U[nonpos[0]])!r} m; displacements "
            "must be positive (compression)"
        )
    text = repr({k: v.tolist() for k, v in columns.items()}).encode()
    return Dataset(
        name=name,
        U=U,
        F=columns.get("F"),
        dC=columns.get("dC"),
        metadata=dict(metadata or {}),
        source=f"arrays:{name}",
        sha256=hashlib.sha256(text).hexdigest(),
    )
