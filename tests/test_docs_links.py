"""The offline link check of the documentation site (docs/check_links.py) finds what it must."""

import importlib.util
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _check_links():
    spec = importlib.util.spec_from_file_location("check_links", ROOT / "docs" / "check_links.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _site(tmp_path: Path, body: str) -> Path:
    (tmp_path / "sub").mkdir()
    (tmp_path / "index.html").write_text(f'<html><body><h1 id="top">x</h1>{body}</body></html>')
    (tmp_path / "sub" / "page.html").write_text('<html><body><p id="here">y</p></body></html>')
    (tmp_path / "img.png").write_bytes(b"\x89PNG")
    return tmp_path


def test_intact_links_and_external_urls_pass(tmp_path):
    site = _site(
        tmp_path,
        '<a href="sub/page.html#here">a</a><a href="#top">b</a><img src="img.png">'
        '<a href="https://example.org/missing#x">external, never fetched</a>'
        '<a href="sub/">folder</a>',
    )
    (site / "sub" / "index.html").write_text("<html></html>")
    assert _check_links().check(site) == []


def test_a_page_that_fetches_from_the_network_is_reported(tmp_path):
    site = _site(
        tmp_path,
        '<script src="https://cdn.example.org/jquery.min.js"></script>'
        '<link rel="stylesheet" href="//cdn.example.org/style.css">'
        '<img src="http://example.org/figure.png">'
        '<a href="https://example.org/">a link is not fetched</a>',
    )
    broken = _check_links().check(site)
    assert len(broken) == 3
    assert all("fetched from the network" in b for b in broken)


def test_a_missing_page_anchor_or_image_is_reported(tmp_path):
    site = _site(
        tmp_path,
        '<a href="sub/gone.html">a</a><a href="sub/page.html#nowhere">b</a>'
        '<a href="#missing">c</a><img src="gone.png">',
    )
    broken = _check_links().check(site)
    assert len(broken) == 4, broken
    assert any("no anchor #nowhere" in b for b in broken)
    assert any("gone.png" in b for b in broken)


def test_main_exits_1_on_a_broken_link_and_0_on_none(tmp_path, capsys):
    module = _check_links()
    assert module.main([str(_site(tmp_path, '<a href="#top">ok</a>'))]) == 0
    (tmp_path / "index.html").write_text('<a href="nope.html">x</a>')
    assert module.main([str(tmp_path)]) == 1
    assert "nope.html" in capsys.readouterr().err


def test_the_api_reference_documents_exactly_the_public_api():
    """docs/reference/api/index.md has one entry per name of ``bayes_tactile.__all__``.

    A name added to the public API cannot be left out of the reference, and an
    internal name cannot be published there.
    """
    import re

    import bayes_tactile

    page = (ROOT / "docs" / "reference" / "api" / "index.md").read_text(encoding="utf-8")
    entries = re.findall(r"^\.\. auto(?:function|class|data):: bayes_tactile\.(\w+)$", page, re.M)
    assert len(entries) == len(set(entries))
    # __version__ is named in the page's text, not as an entry.
    assert sorted(entries) == sorted(n for n in bayes_tactile.__all__ if n != "__version__")
