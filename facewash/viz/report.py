"""A self-contained HTML report: sections of text, tables, PNG figures and links.

Images and links are relative paths inside the report's folder (the folder can be moved or
zipped as a whole); every referenced file must exist when the report is written. All text is
HTML-escaped; only the fixed template is markup.
"""

from __future__ import annotations

import html
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

__all__ = [
    "ReportError",
    "Table",
    "Figure",
    "Section",
    "write_report",
    "format_value",
    "table_html",
]


class ReportError(ValueError):
    """A report references a missing file or has malformed content (names it)."""


def format_value(v: object, digits: int = 3) -> str:
    """Format a table cell: floats to ``digits`` significant digits (fixed notation when
    reasonable), None/NaN as '-', bools as yes/no."""
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            return "-"
        if v == 0:
            return "0"
        a = abs(v)
        if 1e-3 <= a < 1e5:
            decimals = max(0, digits - 1 - int(math.floor(math.log10(a))))
            return f"{v:.{decimals}f}"
        return f"{v:.{digits - 1}e}"
    return str(v)


@dataclass
class Table:
    """A table: ``header`` cells, ``rows`` of values (formatted with :func:`format_value`);
    ``marks`` lists (row, column) cells to emphasise (e.g. complex regions, failed checks)."""

    header: Sequence[str]
    rows: Sequence[Sequence[object]]
    caption: str = ""
    marks: Sequence[tuple[int, int]] = ()

    def __post_init__(self) -> None:
        for i, r in enumerate(self.rows):
            if len(r) != len(self.header):
                raise ReportError(
                    f"table {self.caption!r}: row {i} has {len(r)} cells, header {len(self.header)}"
                )


@dataclass
class Figure:
    """A PNG figure at ``path`` (relative to the report folder) with a caption."""

    path: str
    caption: str = ""


@dataclass
class Section:
    """A report section: paragraphs (plain text), tables, figures and links (href, label)."""

    title: str
    paragraphs: Sequence[str] = ()
    tables: Sequence[Table] = ()
    figures: Sequence[Figure] = ()
    links: Sequence[tuple[str, str]] = ()
    anchor: str = ""
    subsections: list[Section] = field(default_factory=list)


_CSS = """
body { font-family: -apple-system, 'Segoe UI', Helvetica, Arial, sans-serif; margin: 0;
       color: #1d232a; background: #f6f7f9; }
header { background: #24415e; color: white; padding: 18px 28px; }
header h1 { margin: 0 0 4px 0; font-size: 22px; }
header p { margin: 0; opacity: 0.85; font-size: 13px; }
nav { padding: 8px 28px; background: #e4e9ef; font-size: 13px; }
nav a { margin-right: 14px; color: #24415e; }
main { padding: 10px 28px 40px 28px; max-width: 1300px; }
section { background: white; border-radius: 6px; padding: 6px 18px 14px 18px;
          margin: 16px 0; box-shadow: 0 1px 2px rgba(0,0,0,0.08); }
h2 { font-size: 18px; border-bottom: 1px solid #dde3ea; padding-bottom: 4px; }
h3 { font-size: 15px; margin-bottom: 4px; }
table { border-collapse: collapse; margin: 8px 0 14px 0; font-size: 12.5px; }
caption { text-align: left; font-weight: 600; padding: 4px 0; }
th, td { border: 1px solid #d3d9e0; padding: 3px 8px; text-align: right; }
th { background: #eef1f5; }
td:first-child, th:first-child { text-align: left; }
td.mark, .mark { background: #ffe0b3; font-weight: 600; }
figure { display: inline-block; margin: 6px 12px 10px 0; vertical-align: top; }
figure img { max-width: 100%; border: 1px solid #dde3ea; }
figcaption { font-size: 12px; color: #4a5560; max-width: 640px; }
.links a { display: inline-block; margin: 4px 14px 4px 0; font-weight: 600; }
.summary td { font-size: 13px; }
"""


def _esc(s: object) -> str:
    return html.escape(str(s), quote=True)


def _check_ref(root: Path, ref: str, what: str) -> None:
    if "://" in ref or ref.startswith("#"):
        return
    p = Path(ref)
    if p.is_absolute() or ".." in p.parts:
        raise ReportError(f"{what} {ref!r}: must be a relative path inside {root}")
    if not (root / p).exists():
        raise ReportError(f"{what} {ref!r}: no such file in {root}")


def table_html(t: Table) -> str:
    """The HTML ``<table>`` of ``t`` (cells escaped; marked cells get class ``mark``), e.g. for
    ``IPython.display.HTML`` in a notebook."""
    marks = set(map(tuple, t.marks))
    out = ["<table>"]
    if t.caption:
        out.append(f"<caption>{_esc(t.caption)}</caption>")
    out.append("<tr>" + "".join(f"<th>{_esc(h)}</th>" for h in t.header) + "</tr>")
    for i, row in enumerate(t.rows):
        cells = []
        for j, v in enumerate(row):
            cls = ' class="mark" style="background:#ffe0b3"' if (i, j) in marks else ""
            if isinstance(v, str) and j > 0:
                cls += ' style="text-align:left"' if not cls else ""
            cells.append(f"<td{cls}>{_esc(format_value(v))}</td>")
        out.append("<tr>" + "".join(cells) + "</tr>")
    out.append("</table>")
    return "\n".join(out)


def _section_html(s: Section, root: Path, level: int = 2) -> str:
    out = [f'<section id="{_esc(s.anchor)}">' if s.anchor else "<section>"]
    out.append(f"<h{level}>{_esc(s.title)}</h{level}>")
    for p in s.paragraphs:
        out.append(f"<p>{_esc(p)}</p>")
    if s.links:
        out.append('<p class="links">')
        for href, label in s.links:
            _check_ref(root, href, f"section {s.title!r}: link")
            out.append(f'<a href="{_esc(href)}">{_esc(label)}</a>')
        out.append("</p>")
    for t in s.tables:
        out.append(table_html(t))
    for f in s.figures:
        _check_ref(root, f.path, f"section {s.title!r}: figure")
        out.append(
            f'<figure><a href="{_esc(f.path)}"><img src="{_esc(f.path)}" '
            f'alt="{_esc(f.caption or f.path)}"></a>'
            f"<figcaption>{_esc(f.caption)}</figcaption></figure>"
        )
    for sub in s.subsections:
        out.append(_section_html(sub, root, level + 1).replace("<section", "<div", 1)[:-10])
        out.append("</div>")
    out.append("</section>")
    return "\n".join(out)


def write_report(
    path: str | Path,
    title: str,
    sections: Sequence[Section],
    subtitle: str = "",
    overwrite: bool = False,
) -> Path:
    """Write the HTML report to ``path`` (its folder holds every referenced file).

    Raises :class:`ReportError` if a figure or link is missing or not inside the folder, and
    ``FileExistsError`` if ``path`` exists and not ``overwrite``.
    """
    path = Path(path)
    root = path.parent
    if path.exists() and not overwrite:
        raise FileExistsError(f"{path}: exists; not overwritten")
    if not sections:
        raise ReportError(f"{path}: a report needs at least one section")
    stamp = datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC")
    body = [_section_html(s, root) for s in sections]
    nav = " ".join(f'<a href="#{_esc(s.anchor)}">{_esc(s.title)}</a>' for s in sections if s.anchor)
    doc = f"""<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<title>{_esc(title)}</title>
<style>{_CSS}</style>
</head>
<body>
<header><h1>{_esc(title)}</h1><p>{_esc(subtitle)} &middot; generated {_esc(stamp)}</p></header>
<nav>{nav}</nav>
<main>
{chr(10).join(body)}
</main>
</body>
</html>
"""
    root.mkdir(parents=True, exist_ok=True)
    path.write_text(doc, encoding="utf-8")
    return path
