"""Offline link check of the built HTML site: every internal href and anchor resolves.

``sphinx-build -b linkcheck`` reaches the network; this reads only the files in the
build folder. For every ``href`` and ``src`` in every page that is not an external URL
(``http:``, ``https:``, ``mailto:``), the target file must exist in the build, and a
``#fragment`` must be an ``id`` (or ``name``) in the target page. The site works
offline: a page that loads a script, a stylesheet or an image from the network
(``src`` of ``script``/``img``/``iframe``/``source``, ``href`` of ``link``) is a broken
link too. Exit status 1 with one line per broken link, 0 when all resolve.

Usage: ``python docs/check_links.py docs/_build/html``
"""

from __future__ import annotations

import sys
from html.parser import HTMLParser
from pathlib import Path
from urllib.parse import unquote, urlsplit

EXTERNAL = ("http", "https", "mailto", "ftp", "data", "javascript")
#: Schemes a browser fetches from the network.
_NETWORK = ("http", "https", "ftp")


class _Page(HTMLParser):
    """The links and the anchor ids of one HTML page."""

    def __init__(self) -> None:
        super().__init__(convert_charrefs=True)
        self.links: list[tuple[str, int]] = []
        self.ids: set[str] = set()
        #: What the page would fetch from the network to render (scripts, styles, images).
        self.fetched: list[tuple[str, int]] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        for key, value in attrs:
            if value is None:
                continue
            if key in ("id", "name") and (key == "id" or tag == "a"):
                self.ids.add(value)
            elif (
                key == "href"
                and tag in ("a", "link")
                or key == "src"
                and tag
                in (
                    "img",
                    "script",
                    "iframe",
                    "source",
                )
            ):
                self.links.append((value, self.getpos()[0]))
                if tag != "a" and (value.startswith("//") or urlsplit(value).scheme in _NETWORK):
                    self.fetched.append((value, self.getpos()[0]))


def _parse(path: Path) -> _Page:
    page = _Page()
    page.feed(path.read_text(encoding="utf-8", errors="replace"))
    return page


def check(root: Path) -> list[str]:
    """Broken internal links of the site built in ``root``, one message each."""
    pages = {p.resolve(): _parse(p) for p in sorted(root.rglob("*.html"))}
    broken = []
    for path, page in pages.items():
        for link, line in page.fetched:
            broken.append(
                f"{path.relative_to(root.resolve())}:{line}: fetched from the network {link}"
            )
        for link, line in page.links:
            parts = urlsplit(link)
            if parts.scheme in EXTERNAL or link.startswith("//"):
                continue
            if parts.scheme:
                broken.append(f"{path.relative_to(root.resolve())}:{line}: unknown scheme {link}")
                continue
            target = (path.parent / unquote(parts.path)).resolve() if parts.path else path
            if target.is_dir():
                target = target / "index.html"
            where = f"{path.relative_to(root.resolve())}:{line}: {link}"
            if not target.exists():
                broken.append(f"{where}: no file {target}")
                continue
            if parts.fragment and target.suffix == ".html":
                ids = pages[target].ids if target in pages else _parse(target).ids
                if unquote(parts.fragment) not in ids:
                    broken.append(f"{where}: no anchor #{parts.fragment}")
    return broken


def main(argv: list[str]) -> int:
    """Check the site in ``argv[0]``; print broken links; 1 if any."""
    root = Path(argv[0] if argv else "docs/_build/html")
    if not (root / "index.html").exists():
        print(f"{root}: no built site (index.html missing)", file=sys.stderr)
        return 1
    broken = check(root)
    for message in broken:
        print(message, file=sys.stderr)
    n_pages = len(list(root.rglob("*.html")))
    print(f"link check: {n_pages} pages, {len(broken)} broken links")
    return 1 if broken else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
