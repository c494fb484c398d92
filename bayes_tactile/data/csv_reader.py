"""Measured datasets: displacement, force and capacitance, as a lab records them.

A dataset is a CSV file with a ``#`` metadata block and a header naming each
column's unit, for example (the paper's Table 1)::

    # name: paper-table1
    # dC_convention: C0 - C
    U [um],F [N],dC [fF]
    30,0.9021,1.3710

Measured columns (``NAME [UNIT]``, units in
:data:`~bayes_tactile.data.measurements.COLUMN_UNITS`): ``U`` (required, positive),
``F`` (not negative, except at ``U = 0``: a baseline row that is not fitted), ``dC``
(with ``# dC_convention: C - C0`` or ``C0 - C``; stored as ``C - C0``, the sign of
eq. 12) or ``C``, an absolute capacitance, whose tests each need a zero-displacement
loading row: the test's baseline ``C0`` is a likelihood parameter observed by those
readings, and :attr:`Dataset.dC` holds ``C`` minus their mean. At least one of ``F``
and a capacitance column. Optional labels (no unit): ``test`` and ``repeat``
(positive integers: a mounting, with its own ``C0``, and a loading cycle within it)
and ``direction`` (``loading`` or ``unloading``; only loading rows are fitted, the
others kept in :attr:`Dataset.unloading`).

Every row is an independent observation, never averaged. Within one test and repeat
loading rows must not decrease in ``U`` and unloading rows must not increase. A file
with ``# simulated: true`` may hold negative forces and capacitances of either sign.
Numbers are plain ASCII decimals; a UTF-8 byte-order mark is ignored. Every refusal
names the file, the line and the value as written.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import math
import re
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from bayes_tactile.data.measurements import COLUMN_UNITS, LABEL_COLUMNS, DataError, Dataset
from bayes_tactile.io.limits import DATA_ROW_BYTES, DATA_ROW_PEAK, check_memory
from bayes_tactile.io.toml import read_bounded
from bayes_tactile.physics import units

#: The dataset name of the paper's Table 1 (docs/paper.md §8).
PAPER_DATASET = "paper-table1"
#: Datasets shipped inside the package, by name.
BUILTIN_DATASETS = {PAPER_DATASET: "table1.csv"}

_DIRECTIONS = ("loading", "unloading")
_HEADER = re.compile(r"^\s*(?P<name>[A-Za-z_]+)\s*\[(?P<unit>[^\]]*)\]\s*$")
# A decimal number in ASCII (float() would also take "1_000" and non-ASCII digits).
_NUMBER = re.compile(r"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")
_NON_FINITE = re.compile(r"[+-]?(?:nan|inf|infinity)", re.IGNORECASE)
_LABEL_NUMBER = re.compile(r"[1-9][0-9]{0,8}")
#: Refuse files that cannot be a table of measurements (protects memory).
MAX_BYTES = 50_000_000


@dataclasses.dataclass
class _Column:
    name: str
    unit: str | None
    values: list[Any] = dataclasses.field(default_factory=list)
    texts: list[str] = dataclasses.field(default_factory=list)

    def quote(self, i: int) -> str:
        return f"{self.name} = {self.texts[i]}" + (f" {self.unit}" if self.unit else "")


def _read_header(header_line: str, lineno: int, source: str) -> list[_Column]:
    header = next(csv.reader([header_line]))
    allowed = f"allowed: {sorted(COLUMN_UNITS)} with a unit, or the labels {list(LABEL_COLUMNS)}"
    columns: list[_Column] = []
    for cell in header:
        bare = cell.strip()
        match = _HEADER.match(cell)
        if bare in LABEL_COLUMNS:
            name, unit = bare, None
        elif match is None:
            hint = ""
            if len(header) == 1 and (";" in cell or "\t" in cell):
                hint = "; columns are separated by commas"
            raise DataError(
                f"{source}: line {lineno}: column header {bare!r} must be "
                f"'NAME [UNIT]' with NAME one of {sorted(COLUMN_UNITS)}, or one of the labels "
                f"{list(LABEL_COLUMNS)}{hint}"
            )
        else:
            name, unit = match["name"], match["unit"].strip()
            if name in LABEL_COLUMNS:
                raise DataError(
                    f"{source}: line {lineno}: the label column {name!r} has no unit; "
                    f"write '{name}', not {bare!r}"
                )
            if name not in COLUMN_UNITS:
                raise DataError(f"{source}: line {lineno}: unknown column {name!r}; {allowed}")
            if unit not in COLUMN_UNITS[name]:
                raise DataError(
                    f"{source}: line {lineno}: unknown unit {unit!r} for {name}; "
                    f"allowed: {list(COLUMN_UNITS[name])}"
                )
        if any(c.name == name for c in columns):
            raise DataError(
                f"{source}: line {lineno}: column {name!r} appears twice (one column per "
                "quantity, in one unit)"
            )
        columns.append(_Column(name, unit))
    names = {c.name for c in columns}
    if "U" not in names:
        raise DataError(f"{source}: line {lineno}: missing column 'U [unit]' (displacement)")
    if not names & {"F", "dC", "C"}:
        raise DataError(
            f"{source}: line {lineno}: need at least one of the columns F, dC (or C, "
            "an absolute capacitance)"
        )
    if {"dC", "C"} <= names:
        raise DataError(
            f"{source}: line {lineno}: both dC and C columns; give either the capacitance "
            "change dC or the absolute capacitance C, not both"
        )
    return columns


def _read_cell(column: _Column, cell: str, lineno: int, source: str) -> Any:
    text = cell.strip(" \t")
    if column.name == "direction":
        if text not in _DIRECTIONS:
            raise DataError(
                f"{source}: line {lineno}: direction = {text!r}; allowed: {list(_DIRECTIONS)}"
            )
        return text
    if column.unit is None:
        if not _LABEL_NUMBER.fullmatch(text):
            raise DataError(
                f"{source}: line {lineno}: {column.name} = {text!r}; a {column.name} label "
                "is a positive integer (1, 2, ...)"
            )
        return int(text)
    try:
        return read_number(text)
    except ValueError as err:
        shown = cell.strip() if "finite" in str(err) else text
        raise DataError(f"{source}: line {lineno}: {column.name} = {shown!r} {err}") from None


def read_number(text: str) -> float:
    """A finite number in ASCII decimals (``30``, ``1.5``, ``-2e-3``), else ValueError."""
    if _NON_FINITE.fullmatch(text):
        raise ValueError("is not a finite number")
    if not _NUMBER.fullmatch(text):
        raise ValueError(
            "is not a number (digits, an optional '.', an optional exponent such as 1e-6)"
        )
    value = float(text)
    if not math.isfinite(value):
        raise ValueError("is not a finite number")
    return value


def _split(text: str) -> tuple[dict[str, str], dict[str, int], list[tuple[int, str]]]:
    metadata: dict[str, str] = {}
    metadata_lines: dict[str, int] = {}
    body: list[tuple[int, str]] = []
    for lineno, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        if not stripped:
            continue
        if stripped.startswith("#"):
            content = stripped[1:].strip()
            if ":" in content:
                key, _, value = content.partition(":")
                metadata[key.strip()] = value.strip()
                metadata_lines[key.strip()] = lineno
            continue
        body.append((lineno, line))
    return metadata, metadata_lines, body


def _check_values(
    columns: dict[str, _Column], linenos: list[int], source: str, *, simulated: bool
) -> list[str]:
    """Signs: U > 0 (U = 0 only in a C file), F >= 0, C > 0; notes of negative forces at U = 0."""
    notes: list[str] = []
    has_C = "C" in columns
    for i, u in enumerate(columns["U"].values):
        if u < 0 or (u == 0 and not has_C):
            hint = (
                "; a row at U = 0 is a baseline reading, used only with an absolute "
                "'C [unit]' column"
                if u == 0
                else ""
            )
            raise DataError(
                f"{source}: line {linenos[i]}: {columns['U'].quote(i)}; displacements must be "
                f"positive (compression){hint}"
            )
    if "F" in columns and not simulated:
        for i, f in enumerate(columns["F"].values):
            if f < 0 and columns["U"].values[i] == 0:
                notes.append(
                    f"{source}: line {linenos[i]}: {columns['F'].quote(i)} at "
                    f"{columns['U'].quote(i)} accepted: a row at U = 0 is a baseline reading, "
                    "not fitted (a tared load cell may read slightly below zero there)"
                )
            elif f < 0:
                raise DataError(
                    f"{source}: line {linenos[i]}: {columns['F'].quote(i)}; a contact force is "
                    "not negative (compression is positive)"
                )
    if has_C and not simulated:
        for i, c in enumerate(columns["C"].values):
            if c <= 0:
                raise DataError(
                    f"{source}: line {linenos[i]}: {columns['C'].quote(i)}; an absolute "
                    "capacitance is positive"
                )
    return notes


def _check_order(
    columns: dict[str, _Column], labels: dict[str, list[Any]], linenos: list[int], source: str
) -> None:
    """Within a test, repeat and direction: loading never decreases, unloading never rises."""
    last: dict[tuple[Any, ...], int] = {}
    U = columns["U"]
    for i in range(len(linenos)):
        key = (labels["test"][i], labels["repeat"][i], labels["direction"][i])
        j = last.get(key)
        last[key] = i
        if j is None:
            continue
        loading = key[2] == "loading"
        if (U.values[i] < U.values[j]) if loading else (U.values[i] > U.values[j]):
            group = "".join(
                f" {name} {labels[name][i]}" for name in ("test", "repeat") if name in columns
            )
            where = f" of{group}" if group else ""
            if loading:
                rule = (
                    f"is below the previous {U.texts[j]} {U.unit} (line {linenos[j]}){where}; "
                    "loading displacements must not decrease (repeated depths are fine): mark "
                    "an unloading branch with a 'direction' column (loading/unloading) and a "
                    "new cycle with a 'repeat' column"
                )
            else:
                rule = (
                    f"exceeds the previous {U.texts[j]} {U.unit} (line {linenos[j]}) of the "
                    f"unloading rows{where}; unloading displacements must not increase"
                )
            raise DataError(f"{source}: line {linenos[i]}: {U.quote(i)} {rule}")


def _reading_order(labels: dict[str, list[Any]]) -> np.ndarray:
    """Each row's position among its test's rows in the file (0, 1, ...; every direction)."""
    seen: dict[Any, int] = {}
    order = np.empty(len(labels["test"]), dtype=np.int64)
    for i, test in enumerate(labels["test"]):
        order[i] = seen.get(test, 0)
        seen[test] = order[i] + 1
    return order


def _baselines(
    columns: dict[str, _Column], labels: dict[str, list[Any]], source: str
) -> tuple[dict[int, float], dict[int, np.ndarray], dict[int, np.ndarray]]:
    """Each test's zero-displacement loading readings (farads): ``{test: mean}``, values, order."""
    C = columns["C"]
    assert C.unit is not None  # a measured column has a unit (the header reader's rule)
    scale = COLUMN_UNITS["C"][C.unit]
    order = _reading_order(labels)
    readings: dict[int, list[float]] = {t: [] for t in dict.fromkeys(labels["test"])}
    positions: dict[int, list[int]] = {t: [] for t in readings}
    for i, u in enumerate(columns["U"].values):
        if u == 0 and labels["direction"][i] == "loading":
            readings[labels["test"][i]].append(C.values[i] * scale)
            positions[labels["test"][i]].append(int(order[i]))
    for test, values in readings.items():
        if not values:
            which = f"test {test}" if "test" in columns else "the file"
            raise DataError(
                f"{source}: {which} has no zero-displacement reading: an absolute "
                f"'C [{C.unit}]' column needs, in each test, a loading row at U = 0 whose C is "
                "that test's baseline C0 (or give the change as a 'dC' column with its "
                "'# dC_convention:')"
            )
    return (
        {test: math.fsum(values) / len(values) for test, values in readings.items()},
        {test: np.array(values) for test, values in readings.items()},
        {test: np.array(p, dtype=np.int64) for test, p in positions.items()},
    )


def _parse(text: str, *, source: str, sha256: str) -> Dataset:
    metadata, metadata_lines, body = _split(text)
    if not body:
        raise DataError(f"{source}: empty file: expected a header such as 'U [um],F [N],dC [fF]'")
    header_lineno, header_line = body[0]
    columns = {c.name: c for c in _read_header(header_line, header_lineno, source)}
    order = list(columns.values())
    linenos: list[int] = []
    for lineno, line in body[1:]:
        cells = next(csv.reader([line]))
        if len(cells) != len(order):
            raise DataError(
                f"{source}: line {lineno}: {len(cells)} values, "
                f"expected {len(order)} ({', '.join(columns)})"
            )
        for column, cell in zip(order, cells, strict=True):
            column.values.append(_read_cell(column, cell, lineno, source))
            column.texts.append(cell.strip(" \t"))
        linenos.append(lineno)
    if not linenos:
        raise DataError(f"{source}: no data rows after the header")
    n = len(linenos)
    defaults: dict[str, Any] = {"test": 1, "repeat": 1, "direction": "loading"}
    labels = {
        name: columns[name].values if name in columns else [value] * n
        for name, value in defaults.items()
    }
    simulated = metadata.get("simulated") == "true"
    notes = _check_values(columns, linenos, source, simulated=simulated)
    _check_order(columns, labels, linenos, source)

    si = {
        name: np.array(c.values, dtype=float) * COLUMN_UNITS[name][c.unit]
        for name, c in columns.items()
        if c.unit is not None
    }
    baseline = zero_readings = zero_order = reading_order = None
    capacitance = "dC" if "dC" in columns else None
    if "C" in columns:
        if "dC_convention" in metadata:
            raise DataError(
                f"{source}: line {metadata_lines['dC_convention']}: dC_convention is for a dC "
                "column; this file has an absolute C column (dC = C - C0 is computed from each "
                "test's zero-displacement reading): remove the line"
            )
        baseline, zero_readings, zero_order = _baselines(columns, labels, source)
        reading_order = _reading_order(labels)
        si["dC"] = si.pop("C") - np.array([baseline[t] for t in labels["test"]])
        capacitance = "C"
    elif "dC" in columns:
        convention = metadata.get("dC_convention")
        if convention is None or convention not in units.CONVENTIONS:
            raise DataError(
                f"{source}: metadata 'dC_convention' = {convention!r}; a dC column needs "
                f"'# dC_convention: C - C0' or '# dC_convention: C0 - C'"
            )
        si["dC"] = units.signed_change(si["dC"], convention)

    U = si["U"]
    direction = np.array(labels["direction"])
    common: dict[str, Any] = {
        "name": metadata.get("name", Path(source).stem),
        "metadata": metadata,
        "source": source,
        "sha256": sha256,
        "units": {name: c.unit for name, c in columns.items() if c.unit is not None},
        "capacitance": capacitance,
        "baseline": baseline,
        "zero_readings": zero_readings,
        "zero_order": zero_order,
        "metadata_lines": metadata_lines,
        "notes": tuple(notes),
    }

    def subset(mask: np.ndarray, unloading: Dataset | None) -> Dataset:
        index = np.flatnonzero(mask)
        return Dataset(
            U=U[index],
            F=si["F"][index] if "F" in si else None,
            dC=si["dC"][index] if "dC" in si else None,
            test=np.array(labels["test"], dtype=np.int64)[index] if "test" in columns else None,
            repeat=(
                np.array(labels["repeat"], dtype=np.int64)[index] if "repeat" in columns else None
            ),
            lines=tuple(linenos[i] for i in index),
            order=None if reading_order is None else reading_order[index],
            unloading=unloading,
            **common,
        )

    back = (direction == "unloading") & (U > 0)
    fitted = (direction == "loading") & (U > 0)
    if not fitted.any():
        raise DataError(
            f"{source}: no loading rows with U > 0: the fit uses the loading rows "
            "(the model has no hysteresis)"
        )
    return subset(fitted, subset(back, None) if back.any() else None)


def load_dataset(name_or_path: str | Path) -> Dataset:
    """Load a shipped dataset by name (``"paper-table1"``) or a CSV file by path.

    Raises
    ------
    DataError
        (a ``ValueError``) for a missing, unreadable, oversized, empty or malformed
        file, a directory, a device or FIFO: missing column or unit, unknown column or
        unit, text or NaN in a number, a negative displacement or force, loading
        displacements that decrease, a dC column without its sign convention, an
        absolute C column without a zero-displacement reading. The message names the
        file, the line and the value as written.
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
            path.stat()
        except FileNotFoundError:
            raise DataError(
                f"{path}: data file not found (built-in datasets: {sorted(BUILTIN_DATASETS)})"
            ) from None
        except (OSError, ValueError):
            pass  # read_bounded names the reason
        else:
            # A regular file's size is known before reading: refuse it unread.
            size = path.stat().st_size if path.is_file() else 0
            if size > MAX_BYTES:
                raise DataError(
                    f"{path}: file is {size} bytes; data files are limited to {MAX_BYTES}"
                )
        raw = read_bounded(path, MAX_BYTES, what="data file (CSV)", error=DataError)
        source = str(path)
        # Counted before the rows are parsed: every row of a run costs its posterior file.
        check_memory(
            f"{source}: lines after the header",
            raw.count(b"\n") - raw.endswith(b"\n"),
            bytes_each=DATA_ROW_BYTES,
            peak=DATA_ROW_PEAK,
            what="data rows (posterior.nc keeps 8000 draws of the log-likelihood and the "
            "predictive of each row's F and dC)",
            error=DataError,
        )
    try:
        # A spreadsheet's UTF-8 export may begin with a byte-order mark: not part of the header.
        text = raw.decode("utf-8").removeprefix("\ufeff")
    except UnicodeDecodeError as err:
        raise DataError(f"{source}: not UTF-8 text ({err})") from None
    return _parse(text, source=source, sha256=hashlib.sha256(raw).hexdigest())


def is_paper_table1(dataset: Dataset) -> bool:
    """Whether ``dataset`` is the paper's Table 1: the shipped one, or a ``# source:`` naming it.

    A source names it when it contains "Kalayeh" and "Table 1", in any case.
    """
    if dataset.name == PAPER_DATASET:
        return True
    source = str(dataset.metadata.get("source", "")).lower()
    return "kalayeh" in source and "table 1" in source
