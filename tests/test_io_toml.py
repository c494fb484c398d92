"""The one TOML reader (bayes_tactile.io.toml): bounded, regular files only, named errors."""

from __future__ import annotations

import os

import pytest

from bayes_tactile.io.errors import UserError
from bayes_tactile.io.toml import (
    TomlError,
    check_keys,
    dumps_toml,
    get_float,
    get_int,
    get_str,
    parse_toml,
    read_toml,
)


def test_reads_a_small_file(tmp_path):
    path = tmp_path / "a.toml"
    path.write_text('name = "x"\n[t]\nv = 1.5\n')
    assert read_toml(path) == {"name": "x", "t": {"v": 1.5}}


@pytest.mark.parametrize(
    "setup, message",
    [
        (lambda p: None, "not found"),
        (lambda p: p.mkdir(), "is a directory"),
        (lambda p: os.mkfifo(p), "not a regular file"),
        (lambda p: p.write_bytes(b"\xff\xfe"), "not UTF-8"),
        (lambda p: p.write_text("a = [1,"), "invalid TOML"),
        (lambda p: p.write_text("a = " + "[" * 5000 + "]" * 5000), "invalid TOML"),
        (lambda p: p.write_text("a = 1\n" * 200_000), "larger than"),
    ],
    ids=["missing", "directory", "fifo", "binary", "syntax", "deep", "large"],
)
def test_refusals_name_the_file(tmp_path, setup, message):
    path = tmp_path / "bad.toml"
    setup(path)
    with pytest.raises(TomlError, match=message) as info:
        read_toml(path, what="run file")
    assert str(info.value).startswith(str(path))
    assert isinstance(info.value, UserError) and isinstance(info.value, ValueError)


def test_a_device_that_stat_calls_empty_is_refused():
    with pytest.raises(TomlError, match="not a regular file"):
        read_toml("/dev/zero")


def test_key_check_and_typed_getters_name_file_table_key_and_value():
    with pytest.raises(TomlError, match=r"f: \[s\] unknown key\(s\) \['z'\]; allowed: \['a'\]"):
        check_keys({"z": 1}, ["a"], source="f", table="s")
    with pytest.raises(TomlError, match=r"f: s.n = 0: must lie in \[1, 10\]"):
        get_int({"n": 0}, "n", source="f", table="s", minimum=1, maximum=10)
    with pytest.raises(TomlError, match="must be an integer"):
        get_int({"n": True}, "n", source="f")
    with pytest.raises(TomlError, match="must be finite"):
        get_float({"x": float("nan")}, "x", source="f")
    with pytest.raises(TomlError, match="must be one of"):
        get_str({"u": "km"}, "u", source="f", choices=["um", "mm"])
    assert get_float({}, "x", source="f", default=2.0) == 2.0


def test_writer_round_trips():
    document = {"name": "a", "sampler": {"seed": 3, "tau": 1.5}, "list": [1, 2]}
    import tomllib

    assert tomllib.loads(dumps_toml(document)) == document


@pytest.mark.parametrize(
    "text, message",
    [
        ("a = 9223372036854775808", "a = 9223372036854775808: a TOML integer must lie in"),
        ("[t]\nb = [1, -9223372036854775809]", "t.b[1] = -9223372036854775809"),
        ("c = 1" + "0" * 400, "c = an integer of 1329 bits"),
        ("c = " + "9" * 5000, "an integer too long to read"),
        ('p = "a\\u0000b"', "p = 'a\\x00b': a string cannot hold a NUL character"),
        ('"k\\u0000" = 1', "key 'k\\x00': a key cannot hold a NUL character"),
    ],
)
def test_what_toml_allows_but_no_input_can_hold_is_refused_naming_the_key(text, message):
    # TOML 1.0: an integer that cannot be represented losslessly must be an error
    # (tomllib reads any size); no name, label or path can hold a NUL.
    with pytest.raises(TomlError) as info:
        parse_toml(text, source="f.toml")
    assert str(info.value).startswith("f.toml: ") and message in str(info.value)
    assert len(str(info.value).splitlines()) == 1


def test_the_64_bit_integers_themselves_are_read():
    text = "a = 9223372036854775807\nb = -9223372036854775808"
    assert parse_toml(text, source="f.toml") == {"a": 2**63 - 1, "b": -(2**63)}
