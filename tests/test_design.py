"""Tests of the sensor geometry, bayes_tactile.physics.design (section 3.1 of the paper)."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import pytest

from bayes_tactile.physics import paper
from bayes_tactile.physics.design import (
    PAPER,
    DesignError,
    SensorDesign,
    design_from_mapping,
    load_design,
    load_sensor,
)

FIELDS = [field.name for field in dataclasses.fields(SensorDesign)]

# Section 3.1, in micrometres: H = 1000, 3 x 3 mm probe (half-length 1.5 mm, width 3 mm),
# w_e = w_d = 1000, T_e = 100, T_p = 300, S_b = 600, D_e = 20, D_p = 1000.
SECTION_3_1_UM = {
    "H": 1000.0,
    "L_p": 1500.0,
    "w_p": 3000.0,
    "T_e": 100.0,
    "T_p": 300.0,
    "S_b": 600.0,
    "D_e": 20.0,
    "D_p": 1000.0,
    "w_e": 1000.0,
}


def test_paper_design_is_section_3_1():
    assert set(FIELDS) == {*SECTION_3_1_UM, "eps_r"}
    for name, micrometres in SECTION_3_1_UM.items():
        # One unit conversion (x 1e-6): within an ulp or two.
        assert math.isclose(getattr(PAPER, name), micrometres * 1e-6, rel_tol=4e-16), name
    # Not in the paper; docs/paper.md §5 (2.48 reproduces Table 1 with q = 0.2469).
    assert PAPER.eps_r == 2.48


def test_paper_design_is_frozen_and_round_trips():
    with pytest.raises(dataclasses.FrozenInstanceError):
        PAPER.H = 2e-3  # type: ignore[misc]
    assert SensorDesign(**PAPER.to_dict()) == PAPER
    assert all(isinstance(v, float) for v in PAPER.to_dict().values())


def test_integers_are_accepted_and_stored_as_float():
    design = dataclasses.replace(PAPER, eps_r=3)
    assert design.eps_r == 3.0 and isinstance(design.eps_r, float)


_NON_POSITIVE = [0.0, -0.0, -1e-6, -math.inf, math.nan, math.inf]
_NON_NUMBER = ["1e-3", None, True, 1e-3 + 0j, [1e-3]]


def _assert_names(message: str, name: str, value) -> None:
    assert f"SensorDesign.{name} = {value!r}" in message


@pytest.mark.parametrize("name", FIELDS)
@pytest.mark.parametrize("value", _NON_POSITIVE, ids=repr)
def test_non_positive_or_non_finite_field_rejected(name, value):
    kwargs = {**PAPER.to_dict(), name: value}
    with pytest.raises(DesignError) as info:
        SensorDesign(**kwargs)
    _assert_names(str(info.value), name, value)
    assert "must be positive and finite" in str(info.value)
    # The same rule holds through dataclasses.replace.
    with pytest.raises(DesignError) as info:
        dataclasses.replace(PAPER, **{name: value})
    _assert_names(str(info.value), name, value)
    assert isinstance(info.value, ValueError)


@pytest.mark.parametrize("name", FIELDS)
@pytest.mark.parametrize("value", _NON_NUMBER, ids=repr)
def test_non_number_field_rejected(name, value):
    with pytest.raises(DesignError) as info:
        dataclasses.replace(PAPER, **{name: value})
    _assert_names(str(info.value), name, value)
    assert "must be a real number" in str(info.value)


@pytest.mark.parametrize("S_b", [900e-6, 950e-6, 2e-3])
def test_electrode_must_lie_inside_layer(S_b):
    # S_b + T_e >= H (900 + 100 = 1000 um is the boundary, refused).
    with pytest.raises(DesignError) as info:
        dataclasses.replace(PAPER, S_b=S_b)
    message = str(info.value)
    assert f"S_b + T_e = {S_b + PAPER.T_e!r} m" in message
    assert f"S_b + T_e < H = {PAPER.H!r} m" in message


def test_electrode_just_inside_layer_accepted():
    design = dataclasses.replace(PAPER, S_b=899e-6)
    assert design.S_b + design.T_e < design.H


def test_thin_layer_breaks_electrode_rule():
    with pytest.raises(DesignError, match=r"S_b \+ T_e < H = 0\.0007 m"):
        dataclasses.replace(PAPER, H=700e-6)


def test_other_cross_field_rules():
    with pytest.raises(DesignError, match=r"SensorDesign\.eps_r = 0\.5: a dielectric has eps_r >="):
        dataclasses.replace(PAPER, eps_r=0.5)
    with pytest.raises(DesignError, match=r"SensorDesign\.T_p = 0\.002 m: .*T_p <= H"):
        dataclasses.replace(PAPER, T_p=2e-3, S_b=100e-6)
    with pytest.raises(DesignError, match=r"D_p / 2 \+ D_e = .* < L_p = 0\.0015 m"):
        dataclasses.replace(PAPER, D_e=1e-3)


# ---------------------------------------------------------------------------
# TOML files
# ---------------------------------------------------------------------------


def test_load_design_from_toml_in_micrometres(tmp_path):
    path = tmp_path / "sensor.toml"
    path.write_text(
        '[design]\nname = "wide gap"\nunits = "um"\nD_e = 50\nH = 1200\neps_r = 2.6\n',
        encoding="utf-8",
    )
    design = load_design(path)
    # One multiplication by 1e-6 per field: within an ulp.
    assert math.isclose(design.D_e, 50e-6, rel_tol=4e-16)
    assert math.isclose(design.H, 1200e-6, rel_tol=4e-16)
    assert design.eps_r == 2.6  # dimensionless: not scaled by units
    # Every other field is the paper's.
    for name in set(FIELDS) - {"D_e", "H", "eps_r"}:
        assert getattr(design, name) == getattr(PAPER, name), name


def test_load_design_other_table_and_units(tmp_path):
    path = tmp_path / "sensor.toml"
    path.write_text('[other]\nunits = "mm"\nD_e = 0.1\n', encoding="utf-8")
    assert math.isclose(load_design(path, table="other").D_e, 100e-6, rel_tol=4e-16)
    with pytest.raises(DesignError, match=r"no \[design\] table"):
        load_design(path)


def test_empty_design_table_is_the_paper(tmp_path):
    path = tmp_path / "sensor.toml"
    path.write_text("[design]\n", encoding="utf-8")
    assert load_design(path) == PAPER


def test_unknown_key_refused_naming_file_and_key(tmp_path):
    path = tmp_path / "sensor.toml"
    path.write_text('[design]\nunits = "um"\nD_gap = 50\n', encoding="utf-8")
    with pytest.raises(DesignError) as info:
        load_design(path)
    message = str(info.value)
    assert str(path) in message
    assert "'D_gap'" in message
    assert "unknown design key" in message


@pytest.mark.parametrize(
    ("body", "fragment"),
    [
        ('units = "inch"\n', "design.units = 'inch'"),
        ('base = "other"\n', "design.base = 'other'"),
        ('units = "um"\nH = "1000"\n', "design.H = '1000': must be a number"),
        ('units = "um"\nH = true\n', "design.H = True: must be a number"),
        ("H = 1000\n", "design.units is missing"),
        ('units = "um"\nS_b = 950\n', "S_b + T_e < H"),
        # The value as written, in the file's unit (not -4.999999999999999e-06 m).
        ('units = "um"\nD_e = -5\n', "design.D_e = -5 um"),
        ('units = "um"\nS_b = 950\n', "S_b + T_e = 1050 um: the electrode must lie inside"),
        ('units = "um"\nD_e = -5\n', "must be positive and finite"),
    ],
)
def test_bad_values_in_file_refused(tmp_path, body, fragment):
    path = tmp_path / "sensor.toml"
    path.write_text("[design]\n" + body, encoding="utf-8")
    with pytest.raises(DesignError) as info:
        load_design(path)
    assert str(info.value).startswith(f"{path} [design]: ")
    assert fragment in str(info.value)


def test_missing_and_invalid_files(tmp_path):
    missing = tmp_path / "absent.toml"
    with pytest.raises(DesignError, match="design file not found") as info:
        load_design(missing)
    assert str(missing) in str(info.value)
    broken = tmp_path / "broken.toml"
    broken.write_text("[design\nH = 1\n", encoding="utf-8")
    with pytest.raises(DesignError, match="invalid TOML") as info:
        load_design(broken)
    assert str(broken) in str(info.value)


def test_design_from_mapping_source_in_messages():
    expected = r"^cfg\.toml \[sensor\]: unknown design key\(s\) \['x'\]"
    with pytest.raises(DesignError, match=expected):
        design_from_mapping({"x": 1.0}, source="cfg.toml [sensor]")


# ---------------------------------------------------------------------------
# Sensor files (sensors/*.toml) and plausibility
# ---------------------------------------------------------------------------

SENSORS = Path(__file__).resolve().parents[1] / "sensors"


def test_shipped_paper_sensor_file_is_exactly_the_paper_design():
    spec = load_sensor(SENSORS / "paper-20um.toml")
    # Bit for bit (value / 1e6, as PAPER is built): the paper run's chain cannot move.
    assert spec.design == PAPER
    assert spec.units == "um" and spec.name == "paper-20um"
    assert "docs/paper.md" in spec.eps_r_source
    assert load_design(SENSORS / "paper-20um.toml") == PAPER


def _sensor_text(**changes):
    fields = {"units": '"um"', **{k: repr(v) for k, v in paper.GEOMETRY_UM.items()}}
    fields.update({"eps_r": "2.5", "eps_r_source": '"datasheet"'})
    fields.update(changes)
    return "[sensor]\n" + "".join(f"{k} = {v}\n" for k, v in fields.items() if v is not None)


@pytest.mark.parametrize(
    ("changes", "fragment"),
    [
        ({"units": None}, "missing key(s) ['units']"),
        ({"D_e": None}, "missing key(s) ['D_e']"),
        ({"eps_r_source": None}, "missing key(s) ['eps_r_source']"),
        ({"units": '"inch"'}, "sensor.units = 'inch': must be one of"),
        # The 1.2 km sensor of the issue: lengths in um read as metres.
        ({"units": '"m"'}, "H = 1000 m: outside the plausible 1 um to 10 cm"),
        ({"D_e": "0.5"}, "D_e = 0.5 um: outside the plausible 1 um to 10 cm"),
        ({"D_e": "400"}, "D_e = 400 um: the electrode-pillar gap must be well below"),
        ({"w_e": "4000"}, "w_e = 4000 um: the electrode must lie under the punch"),
        ({"D_p": "2990"}, "D_p / 2 + D_e = 1515 um: the electrode must sit under the punch"),
        ({"eps_r": "0.9"}, "eps_r = 0.9: a dielectric has eps_r >= 1"),
        ({"eps_r": "250"}, "eps_r = 250: a relative permittivity"),
        ({"gap": "20"}, "unknown key(s) ['gap']"),
    ],
)
def test_sensor_file_refusals_in_the_files_unit(tmp_path, changes, fragment):
    path = tmp_path / "mine.toml"
    path.write_text(_sensor_text(**changes), encoding="utf-8")
    with pytest.raises(DesignError) as info:
        load_sensor(path)
    message = str(info.value)
    assert message.startswith(f"{path}: "), message
    assert fragment in message, message
    assert "e-0" not in message  # never an SI float with rounding noise


def test_sensor_file_in_millimetres(tmp_path):
    geometry = {k: repr(v / 1000) for k, v in paper.GEOMETRY_UM.items()}
    path = tmp_path / "mm.toml"
    path.write_text(_sensor_text(units='"mm"', **geometry), encoding="utf-8")
    design = load_sensor(path).design
    for name, value in paper.GEOMETRY_UM.items():
        assert math.isclose(getattr(design, name), value * 1e-6, rel_tol=4e-16), name


def test_sensor_file_is_read_bounded(tmp_path):
    with pytest.raises(DesignError, match="not a regular file"):
        load_sensor("/dev/zero")
    with pytest.raises(DesignError, match="sensor file not found"):
        load_sensor(tmp_path / "absent.toml")
