"""Measured datasets: displacement, force and capacitance change, in SI units.

A dataset is a CSV file with a ``#`` metadata block and a header naming each
column's unit, for example::

    # name: paper-table1
    # source: Kalayeh & Charalambides 2018, Table 1
    # dC_convention: C0 - C
    U [um],F [N],dC [fF]
    30,0.9021,1.3710

``U`` is required and must be positive and strictly increasing; at least one of
``F`` and ``dC`` must be present. A ``dC`` column needs ``dC_convention`` in the
metadata, either ``C - C0`` or ``C0 - C``; the loader converts to ``C - C0``, the
sign of eq. 12, so the model and the data are compared like with like. Published
values are never corrected: a suspicious point is the analysis' business.

Numbers are plain ASCII decimals (``30``, ``0.9021``, ``1e-6``): Python's ``float``
would also read ``1_0`` as 10 and non-ASCII digits, which in a measurement file are
typing errors. A UTF-8 byte-order mark (a spreadsheet's export) is ignored.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import io
import math
import re
from importlib import resources
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from bayes_tactile.io.errors import UserError

__all__ = [
    "Dataset",
    "DataError",
    "load_dataset",
    "dataset_from_arrays",
    "check_domain",
    "BUILTIN_DATASETS",
]

#: Datasets shipped inside the package, by name.
BUILTIN_DATASETS = {"paper-table1": "table1.csv"}

_UNITS = {
    "U": {"m": 1.0, "mm": 1e-3, "um": 1e-6},
    "F": {"N": 1.0, "mN": 1e-3},
    "dC": {"F": 1.0, "pF": 1e-12, "fF": 1e-15},
}
_CONVENTIONS = {"C - C0": 1.0, "C0 - C": -1.0}
_HEADER = re.compile(r"^\s*(?P<name>[A-Za-z_]+)\s*\[(?P<unit>[^\]]*)\]\s*$")
# A decimal number in ASCII, as a CSV holds it. Python's float() also takes "1_000",
# non-ASCII digits ("\uff13\uff10") and surrounding whitespace of any kind; a
# measurement file should not.
_NUMBER = re.compile(r"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")
_NON_FINITE = re.compile(r"[+-]?(?:nan|inf|infinity)", re.IGNORECASE)
#: Refuse files that cannot be a table of measurements (protects memory).
MAX_BYTES = 50_000_000


class DataError(UserError, ValueError):
    """A data file that cannot be trusted: the message names the file, the row and the reason."""


@dataclasses.dataclass(frozen=True)
class Dataset:
    """Measurements in SI units.

    Attributes
    ----------
    name : str
    U : ndarray, shape (n,), metres
        Punch displacements, positive, strictly increasing.
    F : ndarray, shape (n,), newtons, or None
        Contact force, positive in compression.
    dC : ndarray, shape (n,), farads, or None
        Capacitance change ``C - C0`` (eq. 12's sign, negative for this sensor).
    metadata : dict
        The file's ``#`` block (source, conventions, notes).
    source : str
        Where the data came from (a path or ``builtin:NAME``).
    sha256 : str
        Hash of the file's bytes (reproducibility).
    """

    name: str
    U: NDArray[np.float64]
    F: NDArray[np.float64] | None
    dC: NDArray[np.float64] | None
    metadata: dict[str, str]
    source: str
    sha256: str

    @property
    def n(self) -> int:
        """Number of displacements."""
        return int(self.U.size)

    def observables(self) -> tuple[str, ...]:
        """The observables present, from ``("F", "dC")``."""
        return tuple(name for name in ("F", "dC") if getattr(self, name) is not None)


def dataset_from_arrays(
    U,
    F=None,
    dC=None,
    *,
    name: str = "synthetic",
    metadata: dict[str, str] | None = None,
) -> Dataset:
    """Build a dataset from SI arrays (``dC`` as ``C - C0``), with the loader's checks."""
    U = np.asarray(U, dtype=float)
    columns = {"U": U}
    if F is not None:
        columns["F"] = np.asarray(F, dtype=float)
    if dC is not None:
        columns["dC"] = np.asarray(dC, dtype=float)
    _check_columns(columns, source=name, first_row=1)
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


def _check_columns(columns: dict[str, np.ndarray], *, source: str, first_row: int) -> None:
    U = columns["U"]
    n = U.size
    if n == 0:
        raise DataError(f"{source}: no data rows")
    for key, values in columns.items():
        if values.shape != (n,):
            raise DataError(f"{source}: column {key} has shape {values.shape}, expected ({n},)")
        bad = np.flatnonzero(~np.isfinite(values))
        if bad.size:
            raise DataError(
                f"{source}: row {first_row + bad[0]}: {key} = {float(values[bad[0]])!r} "
                "is not a finite number"
            )
    nonpos = np.flatnonzero(U <= 0)
    if nonpos.size:
        raise DataError(
            f"{source}: row {first_row + nonpos[0]}: U = {float(U[nonpos[0]])!r} m; displacements "
            "must be positive (compression)"
        )
    steps = np.flatnonzero(np.diff(U) <= 0)
    if steps.size:
        i = steps[0] + 1
        raise DataError(
            f"{source}: row {first_row + i}: U = {float(U[i])!r} m does not exceed the previous "
            f"{float(U[i - 1])!r} m; displacements must be strictly increasing (no duplicates)"
        )


def _parse(text: str, *, source: str, sha256: str) -> Dataset:
    metadata: dict[str, str] = {}
    body_lines: list[tuple[int, str]] = []
    for lineno, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        if not stripped:
            continue
        if stripped.startswith("#"):
            content = stripped[1:].strip()
            if ":" in content:
                key, _, value = content.partition(":")
                metadata[key.strip()] = value.strip()
            continue
        body_lines.append((lineno, line))
    if not body_lines:
        raise DataError(f"{source}: empty file: expected a header such as 'U [um],F [N],dC [fF]'")

    header_lineno, header_line = body_lines[0]
    header = next(csv.reader([header_line]))
    names: list[str] = []
    scales: list[float] = []
    for cell in header:
        match = _HEADER.match(cell)
        if match is None:
            hint = ""
            if len(header) == 1 and (";" in cell or "\t" in cell):
                hint = "; columns are separated by commas"
            raise DataError(
                f"{source}: line {header_lineno}: column header {cell.strip()!r} must be "
                f"'NAME [UNIT]' with NAME one of {sorted(_UNITS)}{hint}"
            )
        name, unit = match["name"], match["unit"].strip()
        if name not in _UNITS:
            raise DataError(
                f"{source}: line {header_lineno}: unknown column {name!r}; "
                f"allowed: {sorted(_UNITS)}"
            )
        if name in names:
            raise DataError(f"{source}: line {header_lineno}: column {name!r} appears twice")
        if unit not in _UNITS[name]:
            raise DataError(
                f"{source}: line {header_lineno}: unknown unit {unit!r} for {name}; "
                f"allowed: {list(_UNITS[name])}"
            )
        names.append(name)
        scales.append(_UNITS[name][unit])
    if "U" not in names:
        raise DataError(f"{source}: line {header_lineno}: missing column 'U [unit]' (displacement)")
    if "F" not in names and "dC" not in names:
        raise DataError(f"{source}: line {header_lineno}: need at least one of the columns F, dC")

    rows: list[list[float]] = []
    for lineno, line in body_lines[1:]:
        cells = next(csv.reader([line]))
        if len(cells) != len(names):
            raise DataError(
                f"{source}: line {lineno}: {len(cells)} values, "
                f"expected {len(names)} ({', '.join(names)})"
            )
        row = []
        for name, scale, cell in zip(names, scales, cells, strict=True):
            text_value = cell.strip(" \t")
            if _NON_FINITE.fullmatch(text_value):
                raise DataError(
                    f"{source}: line {lineno}: {name} = {cell.strip()!r} is not a finite number"
                )
            if not _NUMBER.fullmatch(text_value):
                raise DataError(
                    f"{source}: line {lineno}: {name} = {text_value!r} is not a number "
                    "(digits, an optional '.', an optional exponent such as 1e-6)"
                )
            value = float(text_value)
            if not math.isfinite(value):
                raise DataError(
                    f"{source}: line {lineno}: {name} = {cell.strip()!r} is not a finite number"
                )
            row.append(value * scale)
        rows.append(row)
    if not rows:
        raise DataError(f"{source}: no data rows after the header")

    table = np.array(rows, dtype=float)
    columns = {name: table[:, j].copy() for j, name in enumerate(names)}
    # Row numbers in messages below are file line numbers of the data rows.
    data_linenos = [lineno for lineno, _ in body_lines[1:]]
    try:
        _check_columns(columns, source=source, first_row=0)
    except DataError as err:
        # Translate 0-based row indices into file line numbers.
        message = str(err)
        match = re.search(r": row (\d+):", message)
        if match:
            line = data_linenos[int(match[1])]
            message = message.replace(f": row {match[1]}:", f": line {line}:", 1)
        raise DataError(message) from None

    if "dC" in columns:
        convention = metadata.get("dC_convention")
        if convention not in _CONVENTIONS:
            raise DataError(
                f"{source}: metadata 'dC_convention' = {convention!r}; a dC column needs "
                f"'# dC_convention: C - C0' or '# dC_convention: C0 - C'"
            )
        columns["dC"] = columns["dC"] * _CONVENTIONS[convention]

    return Dataset(
        name=metadata.get("name", Path(source).stem),
        U=columns["U"],
        F=columns.get("F"),
        dC=columns.get("dC"),
        metadata=metadata,
        source=source,
        sha256=sha256,
    )


def load_dataset(name_or_path: str | Path) -> Dataset:
    """Load a shipped dataset by name (``"paper-table1"``) or a CSV file by path.

    Raises
    ------
    DataError
        (a ``ValueError``) for a missing, unreadable, oversized, empty or malformed
        file or a directory: missing column or unit, unknown unit, text or NaN in a
        number, non-positive or non-increasing displacements, a dC column without its
        sign convention. The message names the file, the line and the reason.
    """
    key = str(name_or_path)
    if key in BUILTIN_DATASETS:
        raw = (
            resources.files("bayes_tactile.data.datasets")
            .joinpath(BUILTIN_DATASETS[key])
            .read_bytes()
        )
        source = f"builtin:{key}"
    else:
        path = Path(name_or_path)
        try:
            if path.is_dir():
                raise DataError(f"{path}: is a directory; give a data file (CSV)")
            size = path.stat().st_size
            if size > MAX_BYTES:
                raise DataError(
                    f"{path}: file is {size} bytes; data files are limited to {MAX_BYTES}"
                )
            raw = path.read_bytes()
        except FileNotFoundError:
            raise DataError(
                f"{path}: data file not found (built-in datasets: {sorted(BUILTIN_DATASETS)})"
            ) from None
        except DataError:
            raise
        except (OSError, ValueError) as err:
            # OSError: permissions, a name too long; ValueError: a NUL in the path.
            reason = err.strerror if isinstance(err, OSError) and err.strerror else str(err)
            raise DataError(f"{path}: cannot read data file ({reason})") from None
        source = str(path)
    try:
        # A spreadsheet's UTF-8 export may begin with a byte-order mark: not part of the header.
        text = raw.decode("utf-8").removeprefix("\ufeff")
    except UnicodeDecodeError as err:
        raise DataError(f"{source}: not UTF-8 text ({err})") from None
    return _parse(
        io.StringIO(text).getvalue(), source=source, sha256=hashlib.sha256(raw).hexdigest()
    )


def check_domain(dataset: Dataset, H: float) -> None:
    """Refuse displacements outside the model's domain, pointing at the units of the U column.

    Raises
    ------
    DataError
        Naming the data file, the data row, the value and the allowed range.
    """
    from bayes_tactile.physics.model import U_OVER_H_MAX, in_domain

    outside = np.flatnonzero(~in_domain(dataset.U, H))
    if outside.size:
        i = int(outside[0])
        limit = U_OVER_H_MAX * H * 1e6
        raise DataError(
            f"{dataset.source}: data row {i + 1}: U = {dataset.U[i] * 1e6:.6g} um is outside "
            f"the model's domain 0 < U < {U_OVER_H_MAX:.4f} H = {limit:.6g} um of this sensor "
            "(eq. 4); check the unit in the U column's header ('U [um]', 'U [mm]', 'U [m]')"
        )
