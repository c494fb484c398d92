"""One small calibration run per test session, shared by the report and prediction tests.

The run is deliberately short (4 ensembles x 16 walkers x 1500 steps on Table 1): it
takes seconds and does not converge (tau is about 70 steps, the rule needs the chain
longer than 50 tau), which is what the report's NOT CONVERGED banner is for.
"""

from __future__ import annotations

import html.parser
from pathlib import Path

from bayes_tactile.workflows.run import run

from .calib_helpers import write_run

SMALL_SAMPLER = {
    "ensembles": 4,
    "walkers": 16,
    "max_steps": 1500,
    "check_every": 100,
    "chunk": 500,
    "prior_draws": 1000,
    "seed": 7,
}

_CACHE: dict[str, Path] = {}


def small_run(tmp_path_factory) -> Path:
    """Return the session's small run directory, running it on first use."""
    if "small" not in _CACHE:
        root = tmp_path_factory.mktemp("small-run")
        config = write_run(root, name="small-run", sampler=SMALL_SAMPLER)
        outcome = run(config, out=root / "run", progress=False, command=["pytest"])
        assert outcome.summary is not None
        _CACHE["small"] = outcome.directory
    return _CACHE["small"]


class PageParser(html.parser.HTMLParser):
    """Collect tags, headings, tables and banners; fail on mismatched tags."""

    VOID = {"meta", "img", "br", "hr", "link", "input", "col", "source"}

    def __init__(self) -> None:
        super().__init__(convert_charrefs=True)
        self.tags: list[tuple[str, dict[str, str]]] = []
        self.stack: list[str] = []
        self.errors: list[str] = []
        self.h2: list[str] = []
        self.tables: list[list[list[str]]] = []
        self.banner_titles: list[tuple[str, int]] = []
        self._text: list[str] | None = None
        self._cell: list[str] | None = None
        self._in_banner_title = False
        self._first_section_at: int | None = None

    def handle_starttag(self, tag, attrs):
        attrs = {k: v or "" for k, v in attrs}
        self.tags.append((tag, attrs))
        if tag == "section" and self._first_section_at is None:
            self._first_section_at = len(self.tags)
        if tag not in self.VOID:
            self.stack.append(tag)
        if tag == "h2":
            self._text = []
        if tag == "table":
            self.tables.append([])
        if tag == "tr":
            self.tables[-1].append([])
        if tag in ("td", "th"):
            self._cell = []
        if tag == "div" and "banner-title" in attrs.get("class", ""):
            self._in_banner_title = True
            self._text = []

    def handle_endtag(self, tag):
        if tag in self.VOID:
            return
        if not self.stack or self.stack[-1] != tag:
            self.errors.append(f"</{tag}> closes {self.stack[-1:] or 'nothing'}")
        else:
            self.stack.pop()
        if tag == "h2" and self._text is not None:
            self.h2.append("".join(self._text).strip())
            self._text = None
        if tag in ("td", "th") and self._cell is not None:
            self.tables[-1][-1].append("".join(self._cell).strip())
            self._cell = None
        if tag == "div" and self._in_banner_title:
            position = len(self.tags)
            self.banner_titles.append(("".join(self._text or []).strip(), position))
            self._in_banner_title = False
            self._text = None

    def handle_data(self, data):
        if self._text is not None:
            self._text.append(data)
        if self._cell is not None:
            self._cell.append(data)

    @property
    def top_banners(self) -> list[str]:
        """Banner titles before the first section (under the page title)."""
        first = self._first_section_at or len(self.tags) + 1
        return [title for title, at in self.banner_titles if at < first]


def parse(text: str) -> PageParser:
    parser = PageParser()
    parser.feed(text)
    parser.close()
    return parser
