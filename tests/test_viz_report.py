"""HTML report: tables, figures and links end up in the page, text is escaped, missing files
and bad paths are refused, nothing is overwritten."""

from __future__ import annotations

import html.parser

import numpy as np
import pytest

from facewash.viz.plots import plot_bars
from facewash.viz.report import Figure, ReportError, Section, Table, format_value, write_report


class _Collect(html.parser.HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.imgs: list[str] = []
        self.links: list[str] = []
        self.cells: list[str] = []
        self._td = False

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "img":
            self.imgs.append(a["src"])
        if tag == "a":
            self.links.append(a["href"])
        self._td = tag in ("td", "th")

    def handle_data(self, data):
        if self._td:
            self.cells.append(data)
            self._td = False


def test_report_contents(tmp_path) -> None:
    plot_bars(["a", "b"], {"ours": [1.0, 2.0]}, tmp_path / "fig.png")
    (tmp_path / "scene.html").write_text("<html></html>")
    sec = Section(
        "Plan <metrics>",
        paragraphs=["x < y & z"],
        tables=[
            Table(
                ["region", "valid", "err"],
                [["forehead", True, 0.001234], ["nasal", False, None]],
                marks=[(1, 1)],
            )
        ],
        figures=[Figure("fig.png", "bars")],
        links=[("scene.html", "3D scene")],
        anchor="plan",
    )
    out = write_report(tmp_path / "report.html", "facewash demo", [sec], subtitle="seed 0")
    text = out.read_text()
    assert "Plan &lt;metrics&gt;" in text and "x &lt; y &amp; z" in text
    p = _Collect()
    p.feed(text)
    assert p.imgs == ["fig.png"]
    assert "scene.html" in p.links and "#plan" in p.links
    assert ["forehead", "yes", "0.00123", "nasal", "no", "-"] == p.cells[3:]
    assert 'class="mark" style="background:#ffe0b3">no<' in text
    with pytest.raises(FileExistsError):
        write_report(out, "again", [sec])


def test_report_refuses_missing_and_outside_files(tmp_path) -> None:
    with pytest.raises(ReportError, match="missing.png"):
        write_report(tmp_path / "r.html", "t", [Section("s", figures=[Figure("missing.png")])])
    with pytest.raises(ReportError, match="relative"):
        write_report(tmp_path / "r.html", "t", [Section("s", links=[("/etc/passwd", "x")])])
    with pytest.raises(ReportError, match="row 0"):
        Table(["a", "b"], [[1]])
    assert not (tmp_path / "r.html").exists()


def test_format_value() -> None:
    assert format_value(0.0012345) == "0.00123"
    assert format_value(123.456) == "123"
    assert format_value(float("nan")) == "-"
    assert format_value(np.float64(2.5).item()) == "2.50"
    assert format_value(3) == "3" and format_value(True) == "yes"
