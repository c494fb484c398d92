"""Tests of bayes_tactile.reporting.html: well-formed, self-contained, escaped, atomic."""

from __future__ import annotations

import base64
import csv
import struct
import zlib
from html.parser import HTMLParser
from pathlib import Path

import pytest

from bayes_tactile.reporting.html import Mark, Report, write_table_csv

HOSTILE = "<script>alert(\"x\")</script> & 'quotes' </table></div>"
VOID = {"meta", "img", "br", "hr", "link", "input"}


def tiny_png() -> bytes:
    """A valid 1 x 1 PNG, built by hand (no imaging library)."""

    def chunk(kind: bytes, data: bytes) -> bytes:
        return (
            struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))
        )

    header = struct.pack(">IIBBBBB", 1, 1, 8, 2, 0, 0, 0)
    pixels = zlib.compress(b"\x00\xd5\x5e\x00")
    return (
        b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header) + chunk(b"IDAT", pixels) + chunk(b"IEND", b"")
    )


class StrictParser(HTMLParser):
    """Checks nesting (every element closed, in order) and collects what a test needs."""

    def __init__(self):
        super().__init__(convert_charrefs=True)
        self.stack: list[str] = []
        self.errors: list[str] = []
        self.tags: list[tuple[str, dict]] = []
        self.text: list[str] = []

    def handle_starttag(self, tag, attrs):
        self.tags.append((tag, dict(attrs)))
        if tag not in VOID:
            self.stack.append(tag)

    def handle_startendtag(self, tag, attrs):
        self.tags.append((tag, dict(attrs)))

    def handle_endtag(self, tag):
        if not self.stack or self.stack[-1] != tag:
            self.errors.append(f"unexpected </{tag}>, open: {self.stack[-3:]}")
        else:
            self.stack.pop()

    def handle_data(self, data):
        self.text.append(data)


def parse(text: str) -> StrictParser:
    parser = StrictParser()
    parser.feed(text)
    parser.close()
    assert parser.errors == []
    assert parser.stack == []
    return parser


def full_report(tmp_path: Path, hostile: str = "plain") -> tuple[Report, Path]:
    figures = tmp_path / "figures"
    figures.mkdir()
    (figures / "calibration.png").write_bytes(tiny_png())
    (figures / "calibration.pdf").write_bytes(b"%PDF-1.4\n%%EOF\n")
    report = Report(
        f"Calibration {hostile}", subtitle=f"subtitle {hostile}", footer=f"footer {hostile}"
    )
    intro = report.section(f"Summary {hostile}")
    intro.paragraph(f"paragraph {hostile}")
    intro.bullets([f"item {hostile}", "second item"])
    intro.preformatted(f"bayes-tactile run {hostile}")
    intro.table(
        [
            ["mu0", 219.56, Mark(True, f"ok {hostile}")],
            [f"gamma {hostile}", -0.272, Mark(False, "R-hat 1.2")],
        ],
        header=["parameter", f"median {hostile}", "check"],
        caption=f"caption {hostile}",
    )
    figs = report.section("Figures")
    figs.figure(
        figures / "calibration.png", pdf=figures / "calibration.pdf", caption=f"figure {hostile}"
    )
    figs.figure(tiny_png(), caption="from bytes, no PDF")
    figs.banner(f"section banner {hostile}", level="warning")
    return report, figures


def test_report_is_well_formed_and_self_contained(tmp_path):
    report, figures = full_report(tmp_path)
    out = tmp_path / "report"
    out.mkdir()
    path = report.write(out / "index.html")
    text = path.read_text(encoding="utf-8")
    assert text.startswith("<!DOCTYPE html>")
    parser = parse(text)
    images = [attrs for tag, attrs in parser.tags if tag == "img"]
    assert len(images) == 2
    for attrs in images:
        src = attrs["src"]
        assert src.startswith("data:image/png;base64,")
        assert base64.b64decode(src.split(",", 1)[1]).startswith(b"\x89PNG\r\n\x1a\n")
        assert attrs["alt"]
    links = [attrs["href"] for tag, attrs in parser.tags if tag == "a"]
    files = [href for href in links if not href.startswith("#")]
    assert files == ["../figures/calibration.pdf"]
    for href in files:
        assert (out / href).resolve().is_file()
    # Offline: no resource or link leaves the page's folder tree.
    assert "http://" not in text and "https://" not in text
    assert not [tag for tag, _ in parser.tags if tag in ("script", "link", "iframe")]
    # The embedded image survives deleting its file.
    (figures / "calibration.png").unlink()
    assert report.render(out) == text


def test_hostile_strings_are_escaped_everywhere(tmp_path):
    report, _ = full_report(tmp_path, hostile=HOSTILE)
    report.banner(f"top banner {HOSTILE}", title=f"title {HOSTILE}")
    text = report.render(tmp_path)
    parser = parse(text)
    assert [tag for tag, _ in parser.tags if tag == "script"] == []
    assert "<script>" not in text
    assert "&lt;script&gt;" in text
    content = "".join(parser.text)
    # Every place a string can go shows it verbatim as text.
    for where in (
        "Calibration",
        "subtitle",
        "footer",
        "Summary",
        "paragraph",
        "item",
        "run",
        "ok",
        "gamma",
        "median",
        "caption",
        "figure",
        "section banner",
        "top banner",
        "title",
    ):
        assert f"{where} {HOSTILE}" in content, where
    alts = [attrs["alt"] for tag, attrs in parser.tags if tag == "img"]
    assert f"figure {HOSTILE}" in alts


def test_banner_present_only_when_asked(tmp_path):
    report = Report("No warnings")
    report.section("Only").paragraph("all is well")
    parser = parse(report.render())
    assert not report.has_banners
    assert not [attrs for _, attrs in parser.tags if attrs.get("role") == "alert"]

    report.banner("The force at U = 90 um is below the force at 60 um.", title="DATA WARNING")
    assert report.has_banners
    parser = parse(report.render())
    banners = [attrs for tag, attrs in parser.tags if tag == "div" and attrs.get("role") == "alert"]
    assert len(banners) == 1 and "banner-danger" in banners[0]["class"]
    text = "".join(parser.text)
    # Right under the title, before any section.
    assert text.index("DATA WARNING") < text.index("Only")
    assert "below the force at 60 um" in text
    with pytest.raises(ValueError, match="banner level"):
        report.banner("x", level="loud")


def test_marks_show_a_word_not_only_a_colour():
    report = Report("Checks")
    report.section("Checks").table(
        [[Mark(True, "R-hat 1.001")], [Mark(False)], [Mark(None, "skipped")]], header=["check"]
    )
    parser = parse(report.render())
    cells = [attrs["class"] for tag, attrs in parser.tags if tag == "td"]
    assert cells == ["mark mark-pass", "mark mark-fail", "mark mark-na"]
    text = "".join(parser.text)
    assert "\u2714 PASS" in text and "\u2718 FAIL" in text and "N/A" in text
    assert str(Mark(True, "R-hat 1.001")) == "PASS: R-hat 1.001"


def test_refusals(tmp_path):
    report = Report("x")
    section = report.section("s")
    with pytest.raises(ValueError, match="differ in length"):
        section.table([[1, 2], [3]])
    with pytest.raises(ValueError, match="not a PNG"):
        section.figure(b"GIF89a")
    with pytest.raises(FileNotFoundError):
        section.figure(tmp_path / "missing.png")
    section.figure(tiny_png(), pdf=tmp_path / "missing.pdf")
    with pytest.raises(FileNotFoundError, match="missing.pdf"):
        report.write(tmp_path / "index.html")
    assert list(tmp_path.iterdir()) == []  # nothing half-written
    with pytest.raises(FileNotFoundError, match="folder does not exist"):
        Report("y").write(tmp_path / "nowhere" / "index.html")


def test_write_replaces_atomically(tmp_path):
    path = tmp_path / "index.html"
    path.write_text("old", encoding="utf-8")
    Report("new").write(path)
    assert "<h1>new</h1>" in path.read_text(encoding="utf-8")
    assert [p.name for p in tmp_path.iterdir()] == ["index.html"]


def test_write_table_csv_round_trip(tmp_path):
    rows = [
        ["mu0", 219560.00000000003, Mark(True, "inside")],
        [HOSTILE, None, Mark(False)],
        ["n", 5, "a,b"],
    ]
    path = write_table_csv(rows, ["name", "value", "check"], tmp_path / "table.csv")
    with path.open(newline="", encoding="utf-8") as stream:
        read = list(csv.reader(stream))
    assert read[0] == ["name", "value", "check"]
    assert read[1] == ["mu0", "219560.00000000003", "PASS: inside"]  # full precision
    assert float(read[1][1]) == 219560.00000000003
    assert read[2] == [HOSTILE, "", "FAIL"]
    assert read[3] == ["n", "5", "a,b"]
    assert [p.name for p in tmp_path.iterdir()] == ["table.csv"]
    with pytest.raises(ValueError, match="row 0 has 2 cells"):
        write_table_csv([[1, 2]], ["a", "b", "c"], tmp_path / "bad.csv")
    assert not (tmp_path / "bad.csv").exists()
