"""A small document model written both as Markdown (``report.md``) and HTML (``report.html``).

The report is a list of blocks (headings, paragraphs, bullet lists, tables, images, and the
"paper / ours / why" comparison each result carries).  Markdown references the figures beside it
by relative path; the HTML embeds them as base64 so it is one self-contained file.  Inline text
may use ``**bold**`` and ```code```; everything else is escaped.
"""

from __future__ import annotations

import base64
import html
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path


@dataclass(frozen=True)
class Heading:
    level: int
    text: str


@dataclass(frozen=True)
class Para:
    text: str


@dataclass(frozen=True)
class Bullets:
    items: tuple[str, ...]


@dataclass(frozen=True)
class Table:
    header: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]
    caption: str = ""


@dataclass(frozen=True)
class Figure:
    """An image file (path relative to the report folder) with a caption."""

    path: str
    caption: str
    width_px: int | None = None


@dataclass(frozen=True)
class Compare:
    """The paper's number, ours, and one sentence on what agrees or differs and why."""

    paper: str
    ours: str
    why: str


Block = Heading | Para | Bullets | Table | Figure | Compare


@dataclass
class Document:
    title: str
    blocks: list[Block] = field(default_factory=list)

    def h(self, level: int, text: str) -> None:
        self.blocks.append(Heading(level, text))

    def p(self, text: str) -> None:
        self.blocks.append(Para(text))

    def bullets(self, items: Sequence[str]) -> None:
        self.blocks.append(Bullets(tuple(items)))

    def table(self, header: Sequence[str], rows: Sequence[Sequence[object]], caption: str = "") -> None:
        self.blocks.append(Table(tuple(header), tuple(tuple(str(c) for c in r) for r in rows), caption))

    def figure(self, path: str, caption: str, width_px: int | None = None) -> None:
        self.blocks.append(Figure(path, caption, width_px))

    def compare(self, paper: str, ours: str, why: str) -> None:
        self.blocks.append(Compare(paper, ours, why))

    # ------------------------------------------------------------------ writers
    def markdown(self) -> str:
        out = [f"# {self.title}", ""]
        for b in self.blocks:
            if isinstance(b, Heading):
                out += ["#" * (b.level + 1) + " " + b.text, ""]
            elif isinstance(b, Para):
                out += [b.text, ""]
            elif isinstance(b, Bullets):
                out += [f"- {i}" for i in b.items] + [""]
            elif isinstance(b, Table):
                if b.caption:
                    out += [f"*{b.caption}*", ""]
                out.append("| " + " | ".join(_md_cell(c) for c in b.header) + " |")
                out.append("|" + "|".join("---" for _ in b.header) + "|")
                out += ["| " + " | ".join(_md_cell(c) for c in r) + " |" for r in b.rows]
                out.append("")
            elif isinstance(b, Figure):
                out += [f"![{_md_cell(b.caption)}]({b.path})", "", f"*{b.caption}*", ""]
            elif isinstance(b, Compare):
                out += [f"> **Paper:** {b.paper}  ", f"> **Ours:** {b.ours}  ", f"> **Why:** {b.why}", ""]
        return "\n".join(out).rstrip() + "\n"

    def html(self, base_dir: str | Path) -> str:
        base = Path(base_dir)
        body = [f"<h1>{_inline(self.title)}</h1>"]
        for b in self.blocks:
            if isinstance(b, Heading):
                body.append(f"<h{b.level + 1}>{_inline(b.text)}</h{b.level + 1}>")
            elif isinstance(b, Para):
                body.append(f"<p>{_inline(b.text)}</p>")
            elif isinstance(b, Bullets):
                body.append("<ul>" + "".join(f"<li>{_inline(i)}</li>" for i in b.items) + "</ul>")
            elif isinstance(b, Table):
                cap = f"<caption>{_inline(b.caption)}</caption>" if b.caption else ""
                head = "".join(f"<th>{_inline(c)}</th>" for c in b.header)
                rows = "".join("<tr>" + "".join(f"<td>{_inline(c)}</td>" for c in r) + "</tr>" for r in b.rows)
                body.append(f"<table>{cap}<thead><tr>{head}</tr></thead><tbody>{rows}</tbody></table>")
            elif isinstance(b, Figure):
                data = base64.b64encode((base / b.path).read_bytes()).decode("ascii")
                style = f' style="max-width:{b.width_px}px"' if b.width_px else ""
                body.append(f'<figure><img src="data:image/png;base64,{data}" alt="{html.escape(b.caption)}"{style}>'
                            f"<figcaption>{_inline(b.caption)}</figcaption></figure>")
            elif isinstance(b, Compare):
                body.append('<div class="cmp">'
                            f"<div><b>Paper:</b> {_inline(b.paper)}</div>"
                            f"<div><b>Ours:</b> {_inline(b.ours)}</div>"
                            f"<div><b>Why:</b> {_inline(b.why)}</div></div>")
        return _HTML.format(title=html.escape(self.title), body="\n".join(body))

    def write(self, out_dir: str | Path) -> tuple[Path, Path]:
        """Write ``report.md`` and ``report.html`` into ``out_dir``."""
        d = Path(out_dir)
        d.mkdir(parents=True, exist_ok=True)
        md, ht = d / "report.md", d / "report.html"
        md.write_text(self.markdown(), encoding="utf-8")
        ht.write_text(self.html(d), encoding="utf-8")
        return md, ht


def _md_cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


_INLINE = re.compile(r"(\*\*[^*]+\*\*|`[^`]+`)")


def _inline(text: str) -> str:
    parts = []
    for piece in _INLINE.split(text):
        if piece.startswith("**") and piece.endswith("**") and len(piece) > 4:
            parts.append(f"<b>{html.escape(piece[2:-2])}</b>")
        elif piece.startswith("`") and piece.endswith("`") and len(piece) > 2:
            parts.append(f"<code>{html.escape(piece[1:-1])}</code>")
        else:
            parts.append(html.escape(piece))
    return "".join(parts)


_HTML = """<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{title}</title>
<style>
body {{ font-family: system-ui, sans-serif; max-width: 1100px; margin: 2em auto; padding: 0 1em;
       line-height: 1.45; color: #222; }}
table {{ border-collapse: collapse; margin: 0.8em 0; font-size: 0.92em; }}
th, td {{ border: 1px solid #ccc; padding: 0.25em 0.55em; text-align: left; vertical-align: top; }}
th {{ background: #f2f2f4; }}
caption {{ caption-side: top; text-align: left; font-style: italic; padding-bottom: 0.3em; }}
figure {{ margin: 1em 0; }} img {{ max-width: 100%; border: 1px solid #ddd; }}
figcaption {{ font-size: 0.9em; color: #555; }}
.cmp {{ border-left: 4px solid #7a9cc6; background: #f5f8fc; padding: 0.4em 0.8em; margin: 0.8em 0; }}
code {{ background: #f2f2f2; padding: 0 0.2em; }}
</style></head><body>
{body}
</body></html>
"""
