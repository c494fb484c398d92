"""Short views of results for a notebook: a ``repr`` of a dozen lines, an HTML table.

The headline only: what the object is, its status, and per parameter the median and
the 90% interval in a display unit, shorter than :data:`MAX_REPR` characters.
"""

from __future__ import annotations

import html
import math
from collections.abc import Mapping, Sequence
from typing import Any

from bayes_tactile.physics import units

__all__ = [
    "MAX_REPR",
    "HEADER",
    "parameter_rows",
    "text_table",
    "headline_repr",
    "headline_html",
    "Headline",
]

#: The longest repr these functions write (characters).
MAX_REPR = 2000
#: The columns of the headline table.
HEADER = ("parameter", "median", "90% interval", "unit")
#: The longest value shown in a header line; longer ones are cut with "...".
_MAX_FIELD = 160
#: Parameters shown at most; more are counted in a last line.
_MAX_ROWS = 12


def parameter_rows(summary: Mapping[str, Any] | None) -> list[tuple[str, str, str, str]]:
    """``(parameter, median, 90% interval, unit)`` per parameter of a ``summary.json``.

    Values in each parameter's display unit (kPa, fF, ...); no rows without a summary.
    """
    if not summary:
        return []
    rows = []
    for name, p in dict(summary.get("parameters") or {}).items():
        if "test" in p:
            rows.append(_baseline_row(str(name), p))
            continue
        unit, scale = units.display(p["unit"])
        rows.append(
            (
                str(name),
                f"{p['q50'] * scale:.4g}",
                f"[{p['q05'] * scale:.4g}, {p['q95'] * scale:.4g}]",
                "" if unit == "1" else unit,
            )
        )
    return rows


def _baseline_row(name: str, p: Mapping[str, Any]) -> tuple[str, str, str, str]:
    """A test's baseline: a capacitance of ~pF known to ~0.01 fF, in pF to its sd's digits."""
    scale = 1e12 if name.startswith("C0[") else 1e15
    unit = "pF" if scale == 1e12 else "fF"
    sd = abs(p["sd"]) * scale
    digits = 4 if not sd > 0 else max(0, min(12, 1 - math.floor(math.log10(sd))))

    def show(x: float) -> str:
        return f"{x * scale:.{digits}f}"

    return name, show(p["q50"]), f"[{show(p['q05'])}, {show(p['q95'])}]", unit


def text_table(rows: Sequence[Sequence[str]], header: Sequence[str] = HEADER) -> str:
    """``rows`` under ``header`` in aligned columns."""
    table = [tuple(header), *(tuple(r) for r in rows)]
    widths = [max(len(r[i]) for r in table) for i in range(len(header))]
    return "\n".join(
        "  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip() for r in table
    )


def _short(value: Any) -> str:
    text = str(value)
    return text if len(text) <= _MAX_FIELD else text[: _MAX_FIELD - 3] + "..."


def _field(value: Any) -> str:
    return repr(_short(value)) if isinstance(value, str) else _short(repr(value))


def _cut(rows: Sequence[Sequence[str]]) -> tuple[list[Sequence[str]], int]:
    rows = list(rows)
    return rows[:_MAX_ROWS], max(0, len(rows) - _MAX_ROWS)


def headline_repr(
    kind: str,
    fields: Mapping[str, Any],
    rows: Sequence[Sequence[str]] = (),
    header: Sequence[str] = HEADER,
) -> str:
    """``kind(field=value, ...)`` and, indented below, the table of ``rows``."""
    head = f"{kind}(" + ", ".join(f"{k}={_field(v)}" for k, v in fields.items()) + ")"
    shown, more = _cut(rows)
    if not shown:
        return head
    lines = [head, *("  " + line for line in text_table(shown, header).splitlines())]
    if more:
        lines.append(f"  ... and {more} more")
    return "\n".join(lines)


def headline_html(
    kind: str,
    fields: Mapping[str, Any],
    rows: Sequence[Sequence[str]] = (),
    header: Sequence[str] = HEADER,
) -> str:
    """The same as :func:`headline_repr` as a small HTML table (every text escaped)."""
    esc = html.escape
    title = f"<strong>{esc(kind)}</strong> " + "; ".join(
        f"{esc(str(k))}: <code>{esc(_short(v))}</code>" for k, v in fields.items()
    )
    shown, more = _cut(rows)
    parts = [f"<div><p>{title}</p>"]
    if shown:
        parts.append("<table><thead><tr>")
        parts += [f"<th>{esc(h)}</th>" for h in header]
        parts.append("</tr></thead><tbody>")
        for row in shown:
            parts.append("<tr>" + "".join(f"<td>{esc(c)}</td>" for c in row) + "</tr>")
        if more:
            parts.append(f'<tr><td colspan="{len(header)}">... and {more} more</td></tr>')
        parts.append("</tbody></table>")
    parts.append("</div>")
    return "".join(parts)


class Headline:
    """A result shown as its class name and :meth:`_headline`: ``(fields, rows[, header])``."""

    def _headline(self) -> tuple[Any, ...]:
        raise NotImplementedError

    def __repr__(self) -> str:
        return headline_repr(type(self).__name__, *self._headline())

    def _repr_html_(self) -> str:
        return headline_html(type(self).__name__, *self._headline())
