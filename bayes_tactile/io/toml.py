"""The one TOML reader of bayes_tactile, its key check and typed getters, and the writer.

Every TOML file the package reads goes through :func:`read_toml`: only a regular file
of at most ``max_bytes`` (counted while reading), UTF-8 and valid TOML, without an
integer outside 64 bits (TOML 1.0) or a NUL character; every message starts with the
file's path. :func:`check_keys` and the typed getters (:func:`get_value`) name file, key
and value.
"""

from __future__ import annotations

import functools
import math
import os
import stat
import tomllib
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

from bayes_tactile.io.errors import UserError

#: TOML inputs are short hand-written files; anything larger cannot be one.
DEFAULT_MAX_BYTES = 1_000_000


class TomlError(UserError, ValueError):
    """A TOML file that cannot be read, or a key in it with an invalid value."""


def read_bounded(path: Path, max_bytes: int, *, what: str, error: type[Exception]) -> bytes:
    """The bytes of a regular file of at most ``max_bytes``, else ``error`` naming the file."""
    try:
        info = path.stat()
    except FileNotFoundError:
        raise error(f"{path}: {what} not found") from None
    except (OSError, ValueError) as err:
        raise error(f"{path}: cannot read {what} ({_reason(err)})") from None
    if stat.S_ISDIR(info.st_mode):
        raise error(f"{path}: is a directory; give a {what}")
    if not stat.S_ISREG(info.st_mode):
        raise error(f"{path}: not a regular file (a device, FIFO or socket); give a {what}")
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
        with os.fdopen(fd, "rb") as handle:
            data = handle.read(max_bytes + 1)
    except OSError as err:
        raise error(f"{path}: cannot read {what} ({_reason(err)})") from None
    if len(data) > max_bytes:
        raise error(f"{path}: larger than {max_bytes} bytes; a {what} is limited to {max_bytes}")
    return data


def _reason(err: BaseException) -> str:
    return err.strerror if isinstance(err, OSError) and err.strerror else str(err)


def parse_toml(text: str, *, source: str, error: type[Exception] = TomlError) -> dict[str, Any]:
    """Parse TOML ``text``; ``error`` names ``source`` and the parser's reason."""
    try:
        document = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise error(f"{source}: invalid TOML ({err})") from None
    except ValueError as err:
        # Python's own limit on converting digits to an int (4300 by default).
        reason = str(err).split(";")[0]
        raise error(f"{source}: invalid TOML (an integer too long to read: {reason})") from None
    except RecursionError:
        raise error(f"{source}: invalid TOML (nested too deeply to read)") from None
    found = _unrepresentable(document, "")
    if found is not None:
        raise error(f"{source}: {found}")
    return document


#: TOML integers are 64-bit signed (TOML 1.0, "Integer").
INT64_MIN, INT64_MAX = -(2**63), 2**63 - 1


def _unrepresentable(node: Any, where: str) -> str | None:
    """The first key holding an integer outside 64 bits or a NUL character, and why; or None."""
    if isinstance(node, dict):
        for key, value in node.items():
            name = f"{where}.{key}" if where else str(key)
            if "\x00" in key:
                return f"key {name!r}: a key cannot hold a NUL character"
            found = _unrepresentable(value, name)
            if found is not None:
                return found
    elif isinstance(node, list):
        for i, value in enumerate(node):
            found = _unrepresentable(value, f"{where}[{i}]")
            if found is not None:
                return found
    elif isinstance(node, str) and "\x00" in node:
        return f"{where} = {node!r}: a string cannot hold a NUL character"
    elif isinstance(node, int) and not isinstance(node, bool):
        if not INT64_MIN <= node <= INT64_MAX:
            bits = node.bit_length()
            value = str(node) if bits < 128 else f"an integer of {bits} bits"
            allowed = f"[{INT64_MIN}, {INT64_MAX}] (64 bits)"
            return f"{where} = {value}: a TOML integer must lie in {allowed}"
    return None


def read_toml(
    path: str | os.PathLike[str],
    *,
    what: str = "TOML file",
    max_bytes: int = DEFAULT_MAX_BYTES,
    error: type[Exception] = TomlError,
) -> dict[str, Any]:
    """Read a TOML file (``what``: "run file", ... for messages); every failure raises ``error``."""
    path = Path(path)
    data = read_bounded(path, max_bytes, what=what, error=error)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as err:
        raise error(f"{path}: not UTF-8 text ({err})") from None
    return parse_toml(text, source=str(path), error=error)


def _where(source: str, table: str | None) -> str:
    return f"{source}: [{table}]" if table else f"{source}:"


def check_keys(
    mapping: Mapping[str, Any],
    allowed: Iterable[str],
    *,
    source: str,
    table: str | None = None,
    required: Iterable[str] = (),
    error: type[Exception] = TomlError,
) -> None:
    """Refuse keys of ``mapping`` not in ``allowed``, and missing ``required`` ones."""
    allowed = sorted(set(allowed))
    unknown = sorted(set(mapping) - set(allowed))
    if unknown:
        raise error(f"{_where(source, table)} unknown key(s) {unknown}; allowed: {allowed}")
    missing = [key for key in required if key not in mapping]
    if missing:
        raise error(f"{_where(source, table)} missing key(s) {missing}")


def _key(table: str | None, key: str) -> str:
    return f"{table}.{key}" if table else key


_MISSING = object()


def get_table(
    mapping: Mapping[str, Any],
    key: str,
    *,
    source: str,
    error: type[Exception] = TomlError,
) -> dict[str, Any]:
    """``mapping[key]`` as a table (``{}`` if absent), else ``error``."""
    value = mapping.get(key, {})
    if not isinstance(value, dict):
        raise error(f"{source}: [{key}] must be a table, not {type(value).__name__}")
    return value


#: What each type a getter reads accepts (booleans are not numbers), and its message.
_TYPES: dict[type, tuple[Callable[[Any], bool], str]] = {
    str: (lambda v: isinstance(v, str) and v != "", "a non-empty string"),
    int: (lambda v: isinstance(v, int) and not isinstance(v, bool), "an integer"),
    float: (lambda v: isinstance(v, int | float) and not isinstance(v, bool), "a number"),
    bool: (lambda v: isinstance(v, bool), "true or false"),
}


def get_value(
    mapping: Mapping[str, Any],
    key: str,
    kind: type,
    *,
    source: str,
    table: str | None = None,
    default: Any = _MISSING,
    choices: Iterable[str] | None = None,
    minimum: float | None = None,
    maximum: float | None = None,
    error: type[Exception] = TomlError,
) -> Any:
    """``mapping[key]`` as ``kind`` (a float finite), one of ``choices``, in ``[minimum, maximum]``.

    ``default`` stands for an absent key (and is checked the same way); without one, an
    absent key is an error.
    """
    if key in mapping:
        value = mapping[key]
    elif default is _MISSING:
        raise error(f"{_where(source, table)} missing key {key!r}")
    else:
        value = default
    where = f"{source}: {_key(table, key)} = {value!r}"
    accepts, allowed = _TYPES[kind]
    if not accepts(value):
        raise error(f"{where}: must be {allowed}")
    if kind is float and not math.isfinite(value):
        raise error(f"{where}: must be finite")
    if choices is not None and value not in set(choices):
        raise error(f"{where}: must be one of {sorted(set(choices))}")
    if minimum is not None and value < minimum or maximum is not None and value > maximum:
        low = "-inf" if minimum is None else minimum
        high = "inf" if maximum is None else maximum
        raise error(f"{where}: must lie in [{low}, {high}]")
    return float(value) if kind is float else value


get_str = functools.partial(get_value, kind=str)
get_int = functools.partial(get_value, kind=int)
get_float = functools.partial(get_value, kind=float)
get_bool = functools.partial(get_value, kind=bool)


def dumps_toml(document: Mapping[str, Any]) -> str:
    """TOML text of ``document`` (``tomli_w``); ValueError unless it reads back equal."""
    import tomli_w

    text = tomli_w.dumps(dict(document))
    if tomllib.loads(text) != dict(document):
        raise ValueError("document does not survive a TOML round trip")
    return text
