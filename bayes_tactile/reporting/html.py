"""Self-contained HTML reports, with the standard library only.

A :class:`Report` is a title, banners and sections; a :class:`Section` holds
paragraphs, tables, figures, lists and banners in order. The style sheet is inline,
every PNG embedded, a figure's PDF linked relative to the page; every text is
HTML-escaped. Files are written atomically (:func:`~bayes_tactile.io.files.atomic_write_text`).
"""

from __future__ import annotations

import base64
import contextlib
import csv
import dataclasses
import html
import io
import math
import numbers
import os
import re
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any

from bayes_tactile.io.files import atomic_write_text

_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_BANNER_LEVELS = ("danger", "warning", "info")


@dataclasses.dataclass(frozen=True)
class Mark:
    """A pass/fail mark for a table cell: "✔ PASS", "✘ FAIL" or "– N/A" (None), then ``text``."""

    passed: bool | None
    text: str = ""

    @property
    def word(self) -> str:
        """``"PASS"``, ``"FAIL"`` or ``"N/A"``."""
        return {True: "PASS", False: "FAIL", None: "N/A"}[self.passed]

    def __str__(self) -> str:
        return f"{self.word}: {self.text}" if self.text else self.word


@dataclasses.dataclass(frozen=True)
class Number:
    """A right-aligned table number: ``digits`` significant digits ("g") or decimals ("f").

    NaN shows as an en dash; a CSV gets the full-precision value.
    """

    value: float
    digits: int = 4
    style: str = "g"

    def __post_init__(self) -> None:
        if self.style not in ("g", "f"):
            raise ValueError(f"Number.style = {self.style!r}; allowed: 'g', 'f'")

    def __str__(self) -> str:
        value = float(self.value)
        return "\u2013" if not math.isfinite(value) else f"{value:.{self.digits}{self.style}}"


def _cell_text(value: Any, csv: bool = False) -> str:
    """A cell's text: a float to 6 significant digits on the page, in full (repr) in a CSV."""
    if value is None:
        return ""
    if isinstance(value, Number):
        return repr(float(value.value)) if csv else str(value)
    if csv:
        # float() first: repr of a numpy float64 (a float subclass) is "np.float64(...)".
        return repr(float(value)) if isinstance(value, float) else str(value)
    if isinstance(value, numbers.Real) and not isinstance(value, (bool, numbers.Integral)):
        return "" if math.isnan(value) else f"{float(value):.6g}"
    return str(value)


def _e(text: Any) -> str:
    return html.escape(str(text), quote=True)


def _slug(text: str, used: set[str]) -> str:
    base = re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-") or "section"
    slug, k = base, 2
    while slug in used:
        slug, k = f"{base}-{k}", k + 1
    used.add(slug)
    return slug


def _banner_html(title: str, message: str, level: str) -> str:
    if level not in _BANNER_LEVELS:
        raise ValueError(f"banner level {level!r}; allowed: {list(_BANNER_LEVELS)}")
    return (
        f'<div class="banner banner-{level}" role="alert">'
        f'<div class="banner-title">{_e(title)}</div>'
        f'<div class="banner-text">{_e(message)}</div></div>'
    )


@dataclasses.dataclass
class _Figure:
    png_base64: str
    pdf: Path | None
    caption: str
    alt: str


class Section:
    """A section of a :class:`Report`: a heading and blocks in the order added."""

    def __init__(self, heading: str, anchor: str = "") -> None:
        self.heading = str(heading)
        self.anchor = anchor
        self._blocks: list[Any] = []

    def _add(self, kind: str, content: Any) -> Section:
        self._blocks.append((kind, content))
        return self

    def paragraph(self, text: str) -> Section:
        """Add a paragraph of plain text (escaped)."""
        return self._add("html", f"<p>{_e(text)}</p>")

    def subheading(self, text: str) -> Section:
        """Add a sub-heading (``<h3>``)."""
        return self._add("html", f"<h3>{_e(text)}</h3>")

    def bullets(self, items: Iterable[str]) -> Section:
        """Add a bulleted list of plain-text items."""
        return self._add("html", "<ul>" + "".join(f"<li>{_e(i)}</li>" for i in items) + "</ul>")

    def link(self, path: str | os.PathLike[str], text: str | None = None) -> Section:
        """Add a paragraph linking a file beside the page (it must exist when written)."""
        target = Path(path)
        return self._add("link", (target, str(text if text is not None else target.name)))

    def preformatted(self, text: str) -> Section:
        """Add monospaced text (a command line, a configuration file)."""
        return self._add("html", f"<pre>{_e(text)}</pre>")

    def banner(self, message: str, *, title: str = "WARNING", level: str = "danger") -> Section:
        """Add a warning banner inside this section (see :meth:`Report.banner`)."""
        return self._add("banner", _banner_html(title, message, level))

    def table(
        self,
        rows: Iterable[Sequence[Any]],
        header: Sequence[str] | None = None,
        *,
        caption: str | None = None,
        collapsed: str | None = None,
    ) -> Section:
        """Add a table of text, numbers, None (empty) or :class:`Mark` cells.

        ``collapsed``: show it collapsed (``<details>``) under this summary line.
        Rows and header of different lengths raise ValueError.
        """
        rows = [list(row) for row in rows]
        widths = {len(row) for row in rows} | ({len(header)} if header is not None else set())
        if len(widths) > 1:
            raise ValueError(f"table rows and header differ in length: {sorted(widths)}")
        if collapsed is None:
            return self._add("html", _table_html(rows, header, caption))
        with self.details(collapsed):
            return self._add("html", _table_html(rows, header, caption))

    @contextlib.contextmanager
    def details(self, summary: str) -> Iterator[Section]:
        """Collapse what is added inside the ``with`` block under the line ``summary``."""
        self._add("html", f"<details><summary>{_e(summary)}</summary>")
        try:
            yield self
        finally:
            self._add("html", "</details>")

    def figure(
        self,
        png: str | os.PathLike[str] | bytes,
        *,
        pdf: str | os.PathLike[str] | None = None,
        caption: str = "",
        alt: str | None = None,
    ) -> Section:
        """Add a figure: the PNG (a file or bytes) embedded now, with a link to its PDF.

        ``alt`` defaults to the caption; bytes that are not a PNG raise ValueError.
        """
        data = png if isinstance(png, bytes) else Path(png).read_bytes()
        if not data.startswith(_PNG_SIGNATURE):
            where = "the bytes" if isinstance(png, bytes) else str(png)
            raise ValueError(f"{where}: not a PNG image (bad signature)")
        figure = _Figure(
            png_base64=base64.b64encode(data).decode("ascii"),
            pdf=Path(pdf) if pdf is not None else None,
            caption=str(caption),
            alt=str(alt if alt is not None else caption or "figure"),
        )
        return self._add("figure", figure)

    def _render(self, base_dir: Path | None) -> str:
        parts = [f'<section id="{_e(self.anchor)}"><h2>{_e(self.heading)}</h2>']
        for kind, content in self._blocks:
            if kind == "figure":
                parts.append(_figure_html(content, base_dir))
            elif kind == "link":
                href = _relative_href(content[0], base_dir)
                parts.append(f'<p class="file"><a href="{_e(href)}">{_e(content[1])}</a></p>')
            else:
                parts.append(content)
        parts.append("</section>")
        return "\n".join(parts)


def _cell_html(value: Any, tag: str) -> str:
    if isinstance(value, Mark):
        css = {True: "pass", False: "fail", None: "na"}[value.passed]
        symbol = {True: "\u2714", False: "\u2718", None: "\u2013"}[value.passed]
        text = f" {_e(value.text)}" if value.text else ""
        return (
            f'<{tag} class="mark mark-{css}"><span class="mark-word">{symbol} {value.word}'
            f"</span>{text}</{tag}>"
        )
    is_number = isinstance(value, Number) or (
        isinstance(value, numbers.Real) and not isinstance(value, bool)
    )
    css = ' class="num"' if is_number else ""
    return f"<{tag}{css}>{_e(_cell_text(value))}</{tag}>"


def _table_html(rows: list[list[Any]], header: Sequence[str] | None, caption: str | None) -> str:
    parts = ["<table>"]
    if caption:
        parts.append(f"<caption>{_e(caption)}</caption>")
    if header:
        parts.append("<thead><tr>" + "".join(f"<th>{_e(h)}</th>" for h in header) + "</tr></thead>")
    parts.append("<tbody>")
    for row in rows:
        parts.append("<tr>" + "".join(_cell_html(cell, "td") for cell in row) + "</tr>")
    parts.append("</tbody></table>")
    return "".join(parts)


def _relative_href(path: Path, base_dir: Path | None) -> str:
    """``path`` relative to the page's folder; it must exist when ``base_dir`` is given."""
    if base_dir is None:
        return path.as_posix()
    if not path.is_file():
        raise FileNotFoundError(f"{path}: the file linked from the report does not exist")
    return Path(os.path.relpath(path.resolve(), base_dir.resolve())).as_posix()


def _figure_html(figure: _Figure, base_dir: Path | None) -> str:
    link = ""
    if figure.pdf is not None:
        href = _relative_href(figure.pdf, base_dir)
        link = f' <a class="pdf" href="{_e(href)}">PDF</a>'
    caption = _e(figure.caption)
    return (
        f'<figure><img alt="{_e(figure.alt)}" src="data:image/png;base64,{figure.png_base64}">'
        f"<figcaption>{caption}{link}</figcaption></figure>"
    )


_CSS = """
body { font-family: "DejaVu Sans", Helvetica, Arial, sans-serif; margin: 2em auto;
  max-width: 60em; padding: 0 1em; color: #1a1a1a; line-height: 1.45; }
h1 { font-size: 1.7em; margin-bottom: 0.2em; }
.subtitle { color: #555; margin-top: 0; }
h2 { border-bottom: 2px solid #0072B2; padding-bottom: 0.15em; margin-top: 1.8em; }
nav ul { columns: 2; }
table { border-collapse: collapse; margin: 0.8em 0; font-size: 0.92em; }
caption { text-align: left; font-weight: bold; padding-bottom: 0.3em; }
th, td { border: 1px solid #ccc; padding: 0.25em 0.6em; text-align: left; vertical-align: top; }
th { background: #eef3f8; }
td.num { text-align: right; font-variant-numeric: tabular-nums; }
td.mark-pass { background: #e3f4ea; }
td.mark-fail { background: #fbe3d6; }
td.mark-na { background: #f0f0f0; }
.mark-word { font-weight: bold; white-space: nowrap; }
td.mark-pass .mark-word { color: #00664a; }
td.mark-fail .mark-word { color: #a33b00; }
figure { margin: 1em 0; }
figure img { max-width: min(100%, 46em); height: auto; border: 1px solid #eee; }
figcaption { font-size: 0.9em; color: #333; }
details { margin: 0.6em 0; }
summary { cursor: pointer; color: #0b4f8a; }
a.pdf { font-weight: bold; margin-left: 0.4em; }
p.file { font-size: 0.85em; margin-top: -0.4em; }
pre { background: #f6f6f6; padding: 0.6em; overflow-x: auto; }
.banner { border: 4px solid; border-radius: 6px; padding: 0.8em 1.1em; margin: 1em 0;
  font-size: 1.15em; }
.banner-title { font-weight: bold; font-size: 1.3em; letter-spacing: 0.05em; }
.banner-danger { background: #fde8e0; border-color: #D55E00; color: #5c1f00; }
.banner-warning { background: #fff4d6; border-color: #E69F00; color: #4d3500; }
.banner-info { background: #e6f1f8; border-color: #0072B2; color: #00324f; }
footer { margin-top: 3em; font-size: 0.85em; color: #666; }
"""


class Report:
    """A self-contained HTML page: title, banners, a table of contents, sections, a footer."""

    def __init__(self, title: str, *, subtitle: str | None = None, footer: str | None = None):
        self.title = str(title)
        self.subtitle = subtitle
        self.footer = footer
        self._banners: list[str] = []
        self._sections: list[Section] = []
        self._anchors: set[str] = set()

    def banner(self, message: str, *, title: str = "WARNING", level: str = "danger") -> Report:
        """Add a banner under the title; ``level``: "danger", "warning" or "info"."""
        self._banners.append(_banner_html(title, message, level))
        return self

    @property
    def has_banners(self) -> bool:
        """Whether any banner was added, at the top or in a section."""
        return bool(self._banners) or any(
            kind == "banner" for s in self._sections for kind, _ in s._blocks
        )

    def section(self, heading: str) -> Section:
        """Start a new section and return it (blocks are added to it in order)."""
        section = Section(heading, _slug(str(heading), self._anchors))
        self._sections.append(section)
        return section

    def add(self, section: Section) -> Section:
        """Append a standalone section (its anchor is made unique here) and return it."""
        section.anchor = _slug(section.heading, self._anchors)
        self._sections.append(section)
        return section

    def render(self, base_dir: str | os.PathLike[str] | None = None) -> str:
        """Return the page; links are made relative to ``base_dir`` (and checked) when given."""
        base = Path(base_dir) if base_dir is not None else None
        parts = [
            "<!DOCTYPE html>",
            '<html lang="en">',
            '<head><meta charset="utf-8">',
            '<meta name="viewport" content="width=device-width, initial-scale=1">',
            f"<title>{_e(self.title)}</title>",
            f"<style>{_CSS}</style></head>",
            "<body>",
            f"<header><h1>{_e(self.title)}</h1>",
        ]
        if self.subtitle:
            parts.append(f'<p class="subtitle">{_e(self.subtitle)}</p>')
        parts.append("</header>")
        parts.extend(self._banners)
        if len(self._sections) > 1:
            items = "".join(
                f'<li><a href="#{_e(s.anchor)}">{_e(s.heading)}</a></li>' for s in self._sections
            )
            parts.append(f"<nav><ul>{items}</ul></nav>")
        parts.extend(s._render(base) for s in self._sections)
        if self.footer:
            parts.append(f"<footer>{_e(self.footer)}</footer>")
        parts.append("</body></html>")
        return "\n".join(parts) + "\n"

    def write(self, path: str | os.PathLike[str]) -> Path:
        """Write the page to ``path`` atomically and return the path."""
        path = Path(path)
        text = self.render(base_dir=path.parent)
        atomic_write_text(path, text)
        return path


def write_table_csv(
    rows: Iterable[Sequence[Any]], header: Sequence[str], path: str | os.PathLike[str]
) -> Path:
    """Write a table as CSV (RFC 4180, UTF-8), atomically; the same rows as :meth:`Section.table`.

    Numbers in full precision (``repr``), a :class:`Mark` as "PASS", "FAIL" or "N/A"
    with its text after a colon, None as empty; a row of another length raises ValueError.
    """
    header = [str(h) for h in header]
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\r\n")
    writer.writerow(header)
    for i, row in enumerate(rows):
        row = list(row)
        if len(row) != len(header):
            raise ValueError(f"row {i} has {len(row)} cells, the header {len(header)}")
        writer.writerow(_cell_text(cell, csv=True) for cell in row)
    path = Path(path)
    atomic_write_text(path, buffer.getvalue())  # written as is: the rows end in CRLF
    return path
