"""Tests of the dataset loader, bayes_tactile.data.csv_reader (Table 1 and user CSV files)."""

from __future__ import annotations

import hashlib
import re
from importlib import resources

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bayes_tactile.data import csv_reader as data
from bayes_tactile.data.csv_reader import load_dataset
from bayes_tactile.data.measurements import DataError, dataset_from_arrays

# Table 1 as printed: U [um], F [N], |dC| [fF].
TABLE1_U_UM = [30.0, 60.0, 90.0, 120.0, 150.0]
TABLE1_F_N = [0.9021, 1.7351, 1.5792, 3.4213, 4.2637]
TABLE1_DC_FF = [1.3710, 2.5004, 3.0618, 3.8438, 4.6920]

# The parser converts with one multiplication by the unit's scale; compare with the
# same product computed here, which rounds identically, or within 1 ulp.
ULP = np.finfo(float).eps


def _write(tmp_path, text: str, name: str = "data.csv"):
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


# ---------------------------------------------------------------------------
# The shipped Table 1
# ---------------------------------------------------------------------------


def test_paper_table1_in_si_units():
    ds = load_dataset("paper-table1")
    assert ds.name == "paper-table1"
    assert ds.source == "builtin:paper-table1"
    assert ds.n == 5
    assert ds.observables() == ("F", "dC")
    np.testing.assert_allclose(ds.U, np.array(TABLE1_U_UM) * 1e-6, rtol=ULP, atol=0)
    np.testing.assert_allclose(ds.F, TABLE1_F_N, rtol=0, atol=0)
    # The file declares dC_convention C0 - C, so dC = C - C0 = -(table value) (docs/paper.md §4).
    assert ds.metadata["dC_convention"] == "C0 - C"
    np.testing.assert_allclose(ds.dC, -np.array(TABLE1_DC_FF) * 1e-15, rtol=ULP, atol=0)
    assert np.all(ds.dC < 0)


def test_paper_table1_ships_the_90um_force_as_published():
    """docs/paper.md §8: 1.5792 N at 90 um, below the 60 um force, never corrected."""
    ds = load_dataset("paper-table1")
    assert ds.F[2] == 1.5792
    assert ds.F[2] < ds.F[1]
    note = ds.metadata["note"]
    assert "90 um" in note and "1.5792" in note
    assert "never corrected" in note


def test_paper_table1_hash_and_provenance():
    ds = load_dataset("paper-table1")
    raw = resources.files("bayes_tactile.data.datasets").joinpath("table1.csv").read_bytes()
    assert re.fullmatch(r"[0-9a-f]{64}", ds.sha256)
    assert ds.sha256 == hashlib.sha256(raw).hexdigest()
    assert "Table 1" in ds.metadata["source"]


def test_copy_of_table1_loads_identically(tmp_path):
    raw = resources.files("bayes_tactile.data.datasets").joinpath("table1.csv").read_bytes()
    path = tmp_path / "copy.csv"
    path.write_bytes(raw)
    builtin, copy = load_dataset("paper-table1"), load_dataset(path)
    assert copy.source == str(path)
    assert copy.sha256 == builtin.sha256
    for key in ("U", "F", "dC"):
        np.testing.assert_array_equal(getattr(copy, key), getattr(builtin, key))


# ---------------------------------------------------------------------------
# Units, conventions, layout
# ---------------------------------------------------------------------------


def test_units_and_positive_convention(tmp_path):
    path = _write(
        tmp_path,
        "# dC_convention: C - C0\nU [mm],F [mN],dC [pF]\n"
        "0.03,902.1,-0.0013710\n0.06,1735.1,-0.0025\n",
    )
    ds = load_dataset(path)
    np.testing.assert_allclose(ds.U, [0.03e-3, 0.06e-3], rtol=ULP)
    np.testing.assert_allclose(ds.F, [0.9021, 1.7351], rtol=ULP)
    # C - C0 is kept as written.
    np.testing.assert_allclose(ds.dC, [-1.3710e-15, -2.5e-15], rtol=2 * ULP)
    assert ds.name == "data"  # no name in the metadata: the file's stem


def test_single_observable_files(tmp_path):
    ds = load_dataset(_write(tmp_path, "U [m],F [N]\n3e-5,0.9\n6e-5,1.7\n"))
    assert ds.observables() == ("F",) and ds.dC is None
    ds = load_dataset(_write(tmp_path, "# dC_convention: C0 - C\ndC [fF],U [um]\n1.3,30\n2.5,60\n"))
    assert ds.observables() == ("dC",) and ds.F is None
    np.testing.assert_allclose(ds.U, [30e-6, 60e-6], rtol=ULP)  # column order is free


def test_comments_blank_lines_and_spaces(tmp_path):
    text = "# name: lab run 7\n\n  U [um] , F [N]\n# mid comment\n30, 0.9\n\n60 ,1.7\n"
    ds = load_dataset(_write(tmp_path, text))
    assert ds.name == "lab run 7"
    np.testing.assert_allclose(ds.F, [0.9, 1.7], rtol=0)


def test_dataset_from_arrays_checks_like_the_loader():
    ds = dataset_from_arrays([1e-5, 2e-5], F=[0.1, 0.2], name="syn")
    assert ds.source == "arrays:syn" and ds.observables() == ("F",)
    # Repeats and several tests' displacements (unordered) are accepted from arrays.
    assert dataset_from_arrays([2e-5, 1e-5, 1e-5], F=[0.2, 0.1, 0.1], name="syn").n == 3
    with pytest.raises(DataError, match=r"syn: row 2: U = 0.0 m; displacements must be positive"):
        dataset_from_arrays([1e-5, 0.0], F=[0.1, 0.2], name="syn")
    with pytest.raises(DataError, match=r"column F has shape \(1,\), expected \(2,\)"):
        dataset_from_arrays([1e-5, 2e-5], F=[0.1], name="syn")
    with pytest.raises(DataError, match=r"row 1: dC = nan is not a finite number"):
        dataset_from_arrays([1e-5, 2e-5], dC=[np.nan, 0.2], name="syn")


# ---------------------------------------------------------------------------
# Malformed files: each message names the file, the line and the reason
# ---------------------------------------------------------------------------

_CONV = "# dC_convention: C0 - C\n"

MALFORMED = {
    "missing U column": ("F [N],dC [fF]\n0.9,1.3\n", 1, "missing column 'U [unit]'"),
    "header without unit": ("U,F [N]\n30,0.9\n", 1, "column header 'U' must be 'NAME [UNIT]'"),
    "unknown unit": ("U [inch],F [N]\n30,0.9\n", 1, "unknown unit 'inch' for U"),
    "unknown column": ("U [um],X [N]\n30,0.9\n", 1, "unknown column 'X'"),
    "duplicate column": ("U [um],F [N],F [N]\n30,0.9,0.9\n", 1, "column 'F' appears twice"),
    "no observable": ("U [um]\n30\n", 1, "need at least one of the columns F, dC"),
    "text in a number": ("# c\nU [um],F [N]\n30,0.9\n60,heavy\n", 4, "F = 'heavy' is not a number"),
    "NaN": ("U [um],F [N]\n30,nan\n", 2, "F = 'nan' is not a finite number"),
    "infinity": ("U [um],F [N]\n30,0.9\ninf,1.7\n", 3, "U = 'inf' is not a finite number"),
    "decreasing U": (
        "# c\nU [um],F [N]\n30,0.9\n\n60,1.7\n45,2.0\n",
        6,
        # The values as written, in the file's unit (not 4.4999999999999996e-05 m).
        "U = 45 um is below the previous 60 um (line 5); loading displacements must not "
        "decrease (repeated depths are fine): mark an unloading branch with a 'direction' column",
    ),
    "decreasing U within a test": (
        "test,U [um],F [N]\n1,30,0.9\n2,20,0.5\n1,60,1.7\n1,45,2.0\n",
        5,
        "U = 45 um is below the previous 60 um (line 4) of test 1; loading",
    ),
    "unloading U that rises": (
        "U [um],F [N],direction\n30,0.9,loading\n60,1.7,unloading\n90,1.6,unloading\n",
        4,
        "U = 90 um exceeds the previous 60 um (line 3) of the unloading rows",
    ),
    "negative force": ("U [um],F [mN]\n30,900\n60,-3.5\n", 3, "F = -3.5 mN; a contact force"),
    "negative capacitance": (
        "U [um],C [pF]\n0,-1.2\n30,1.0\n",
        2,
        "C = -1.2 pF; an absolute capacitance is positive",
    ),
    "unknown direction": ("U [um],F [N],direction\n30,0.9,up\n", 2, "direction = 'up'"),
    "non-integer test": ("U [um],F [N],test\n30,0.9,A\n", 2, "test = 'A'; a test label"),
    "label with a unit": ("U [um],F [N],test [1]\n30,0.9,1\n", 1, "'test' has no unit"),
    "dC and C": (
        "U [um],dC [fF],C [pF]\n30,0.9,1\n",
        1,
        "give either the capacitance change dC or the absolute capacitance C",
    ),
    "non-positive U": (
        "U [um],F [N]\n\n# c\n-30,0.9\n30,1.0\n",
        4,
        "displacements must be positive",
    ),
    "zero U": ("U [um],F [N]\n0,0.9\n", 2, "U = 0 um; displacements must be positive"),
    "wrong number of values": (
        _CONV + "U [um],F [N],dC [fF]\n30,0.9,1.3\n60,1.7\n",
        4,
        "2 values, expected 3 (U, F, dC)",
    ),
    "too many values": ("U [um],F [N]\n30,0.9,1\n", 2, "3 values, expected 2"),
}


@pytest.mark.parametrize("case", sorted(MALFORMED))
def test_malformed_file_messages(tmp_path, case):
    text, line, reason = MALFORMED[case]
    path = _write(tmp_path, text)
    with pytest.raises(DataError) as info:
        load_dataset(path)
    message = str(info.value)
    assert message.startswith(f"{path}: line {line}: "), message
    assert reason in message, message
    assert isinstance(info.value, ValueError)


@pytest.mark.parametrize(
    ("text", "reason"),
    [
        ("", "empty file"),
        ("# name: x\n\n   \n", "empty file"),
        ("U [um],F [N]\n", "no data rows after the header"),
        ("U [um],F [N]\n# only comments follow\n\n", "no data rows after the header"),
        ("U [um],dC [fF]\n30,1.3\n", "metadata 'dC_convention' = None; a dC column needs"),
        ("# dC_convention: C-C0\nU [um],dC [fF]\n30,1.3\n", "'dC_convention' = 'C-C0'"),
    ],
)
def test_file_level_problems(tmp_path, text, reason):
    path = _write(tmp_path, text)
    with pytest.raises(DataError) as info:
        load_dataset(path)
    assert str(info.value).startswith(f"{path}: ")
    assert reason in str(info.value)


def test_file_not_found(tmp_path):
    path = tmp_path / "absent.csv"
    with pytest.raises(DataError) as info:
        load_dataset(path)
    message = str(info.value)
    assert message.startswith(f"{path}: data file not found")
    assert "paper-table1" in message  # tells the user what does exist


def test_unknown_builtin_name_is_a_missing_file():
    with pytest.raises(DataError, match=r"^paper-table2: data file not found"):
        load_dataset("paper-table2")


def test_file_too_large(tmp_path, monkeypatch):
    path = _write(tmp_path, "U [um],F [N]\n30,0.9\n")
    size = path.stat().st_size
    monkeypatch.setattr(data, "MAX_BYTES", size - 1)
    with pytest.raises(DataError) as info:
        load_dataset(path)
    assert str(info.value) == (
        f"{path}: file is {size} bytes; data files are limited to {size - 1}"
    )
    monkeypatch.setattr(data, "MAX_BYTES", size)  # the limit itself is allowed
    assert load_dataset(path).n == 1


def test_not_utf8(tmp_path):
    path = tmp_path / "latin1.csv"
    path.write_bytes("# note: \u00b5m\nU [um],F [N]\n30,0.9\n".encode("latin-1"))
    with pytest.raises(DataError, match="not UTF-8 text") as info:
        load_dataset(path)
    assert str(path) in str(info.value)


# ---------------------------------------------------------------------------
# Garbage in: only DataError out
# ---------------------------------------------------------------------------

_TOKENS = [
    "U [um]",
    "U [m]",
    "F [N]",
    "dC [fF]",
    "X [q]",
    "U",
    "[",
    "]",
    ",",
    ",",
    "\n",
    "\n",
    "\r\n",
    "\r",
    "#",
    "# dC_convention: C0 - C\n",
    "# name:",
    ":",
    "30",
    "60",
    "-1",
    "0",
    "1e400",
    "nan",
    "inf",
    "1_0",
    "0x1",
    ".",
    "e",
    '"',
    "'",
    " ",
    "\t",
    "\x00",
    "\ufeff",
    "\u2028",
    "\x85",
    "\xb5",
]
_garbage_text = st.one_of(
    st.text(max_size=200),
    st.lists(st.sampled_from(_TOKENS), max_size=40).map("".join),
)


@pytest.fixture(scope="module")
def garbage_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("garbage")


def _load_or_data_error(path):
    try:
        ds = load_dataset(path)
    except DataError:
        return
    # Whatever is accepted satisfies the documented invariants.
    assert ds.n >= 1 and ds.U.shape == (ds.n,)
    assert np.all(np.isfinite(ds.U)) and np.all(ds.U > 0) and np.all(np.diff(ds.U) >= 0)
    assert ds.observables()


@settings(max_examples=150)
@given(text=_garbage_text)
def test_garbage_text_only_raises_data_error(garbage_dir, text):
    path = garbage_dir / "garbage.csv"
    path.write_bytes(text.encode("utf-8", errors="surrogatepass"))
    _load_or_data_error(path)


@settings(max_examples=100)
@given(raw=st.binary(max_size=300))
def test_garbage_bytes_only_raise_data_error(garbage_dir, raw):
    path = garbage_dir / "garbage.bin"
    path.write_bytes(raw)
    _load_or_data_error(path)


@settings(max_examples=60)
@given(
    rows=st.lists(
        st.tuples(st.floats(allow_nan=True, allow_infinity=True), st.floats(), st.floats()),
        min_size=0,
        max_size=6,
    ),
    convention=st.sampled_from(["", "# dC_convention: C0 - C\n", "# dC_convention: C - C0\n"]),
)
def test_numeric_tables_only_raise_data_error(garbage_dir, rows, convention):
    body = "".join(f"{u!r},{f!r},{c!r}\n" for u, f, c in rows)
    path = garbage_dir / "numbers.csv"
    path.write_text(convention + "U [um],F [N],dC [fF]\n" + body, encoding="utf-8")
    _load_or_data_error(path)
