"""The report as a document: a list of blocks, rendered to Markdown or to one self-contained HTML file.

A report (``hiform reproduce``'s, ``hiform compare``'s) is built once as blocks —
:class:`Heading`, :class:`Paragraph`, :class:`Bullets`, :class:`Table`, :class:`Figure` — and
rendered twice: :func:`to_markdown` gives ``report.md``, :func:`to_html` gives ``report.html``,
which embeds every figure as a ``data:`` URI and links nothing outside itself, so that it reads
offline. Text in headings, paragraphs, lists and tables is the small Markdown subset the reports
use (``**bold**``, ``*italic*``, ```code```, backslash escapes such as ``2\\*pi``), which
:func:`inline_html` turns into HTML as CommonMark reads it; a figure's caption is plain text
(escaped for Markdown by :func:`md_escape`, shown as it is in HTML).

:class:`Animation` is the hook for a movie of a run (a GIF, embedded like a figure): the report
modules put one where a caller passes its file; hiform draws none itself yet (see
:mod:`hiform.report.html`).
"""

from __future__ import annotations

import base64
import html
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Sequence, Union

__all__ = ["Heading", "Paragraph", "Bullets", "Table", "Figure", "Animation", "Block",
           "to_markdown", "to_html", "inline_html", "plain_text", "md_escape", "md_table"]


@dataclass(frozen=True)
class Heading:
    """A heading of ``level`` 1-6 (``#`` .. ``######``); ``trailing_blank`` as for
    :class:`Paragraph`."""

    level: int
    text: str
    trailing_blank: bool = False


@dataclass(frozen=True)
class Paragraph:
    """A paragraph (inline Markdown); ``trailing_blank`` adds an empty line after it in Markdown
    (report.md's layout as it was before the document model, kept byte for byte)."""

    text: str
    trailing_blank: bool = False


@dataclass(frozen=True)
class Bullets:
    """A bullet list; an item may hold continuation lines (``"\\n  ..."``); ``marker`` is the
    Markdown bullet (``*`` or ``-``)."""

    items: tuple[str, ...]
    trailing_blank: bool = False
    marker: str = "*"

    def __init__(self, items: Iterable[str], trailing_blank: bool = False, marker: str = "*"):
        object.__setattr__(self, "items", tuple(items))
        object.__setattr__(self, "trailing_blank", bool(trailing_blank))
        object.__setattr__(self, "marker", marker)


@dataclass(frozen=True)
class Table:
    """A table of text cells (inline Markdown), one row per sequence."""

    headers: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]
    trailing_blank: bool = False

    def __init__(self, headers: Sequence, rows: Iterable[Sequence], trailing_blank: bool = False):
        object.__setattr__(self, "headers", tuple(str(h) for h in headers))
        object.__setattr__(self, "rows", tuple(tuple(str(c) for c in r) for r in rows))
        object.__setattr__(self, "trailing_blank", bool(trailing_blank))


@dataclass(frozen=True)
class Figure:
    """A figure: an image ``file`` relative to the report's directory, and its caption (plain
    text, not Markdown);
    ``trailing_blank`` as for :class:`Paragraph`."""

    file: str
    caption: str
    trailing_blank: bool = False


@dataclass(frozen=True)
class Animation:
    """A movie of a run (GIF) relative to the report's directory, and its caption (plain text)."""

    file: str
    caption: str


Block = Union[Heading, Paragraph, Bullets, Table, Figure, Animation]


def md_table(headers: Sequence, rows: Iterable[Sequence]) -> str:
    """A GitHub-flavoured Markdown table."""
    lines = ["| " + " | ".join(str(h) for h in headers) + " |", "|" + "---|" * len(headers)]
    for r in rows:
        lines.append("| " + " | ".join(str(c) for c in r) + " |")
    return "\n".join(lines)


def _markdown(block: Block) -> str:
    if isinstance(block, Heading):
        text = "#" * block.level + " " + block.text
    elif isinstance(block, Paragraph):
        text = block.text
    elif isinstance(block, Bullets):
        text = "\n".join(f"{block.marker} {item}" for item in block.items)
    elif isinstance(block, Table):
        text = md_table(block.headers, block.rows)
    elif isinstance(block, (Figure, Animation)):
        caption = md_escape(block.caption)
        text = f"![{caption}]({block.file})\n\n*{caption}*"
    else:
        raise TypeError(f"not a report block: {block!r}")
    return text + ("\n" if getattr(block, "trailing_blank", False) else "")


def to_markdown(blocks: Iterable[Block]) -> str:
    """The blocks as Markdown: one empty line between blocks, a newline at the end."""
    return "\n\n".join(_markdown(b) for b in blocks) + "\n"


# CommonMark's inline rules, the subset the reports use: a backslash before ASCII punctuation is
# that character; a code span is literal; ``**`` and ``*`` open only before a non-space and close
# only after one, and a ``*`` inside emphasis is an escaped one.
_INLINE = re.compile(r"\\([!-/:-@\[-`{-~])"
                     r"|`([^`]+)`"
                     r"|\*\*(?=\S)((?:\\.|[^\\])+?)(?<=\S)\*\*"
                     r"|\*(?=[^\s*])((?:\\.|[^\\*])+?)(?<=\S)\*")

_MD_SPECIAL = re.compile(r"([\\`*\[\]<])|(?<![A-Za-z0-9])_|_(?![A-Za-z0-9])")


def md_escape(text: str) -> str:
    r"""Plain text as Markdown that means that text: ``\``, backticks, ``*``, ``[``, ``]``,
    ``<`` and an ``_`` at a word's edge get a backslash (an ``_`` inside a word, as in
    ``KE_max``, is already literal).

    Examples
    --------
    >>> print(md_escape("2*pi*0.05 rad/s, KE_max [J]"))
    2\*pi\*0.05 rad/s, KE_max \[J\]
    """
    return _MD_SPECIAL.sub(lambda m: "\\" + m.group(0), text)


def inline_html(text: str) -> str:
    r"""The report's inline Markdown as HTML: ```code```, ``**bold**``, ``*italic*``, backslash
    escapes (``\*`` is a literal ``*``), the rest escaped.

    Examples
    --------
    >>> inline_html("**LQR-I** ends *within* `2 %` of x < y")
    '<strong>LQR-I</strong> ends <em>within</em> <code>2 %</code> of x &lt; y'
    >>> inline_html(r"2\*pi\*0.05 and a * b * c")
    '2*pi*0.05 and a * b * c'
    """
    out, pos = [], 0
    for m in _INLINE.finditer(text):
        out.append(html.escape(text[pos:m.start()], quote=False))
        escaped, code, bold, em = m.groups()
        if escaped is not None:
            out.append(html.escape(escaped, quote=False))
        elif code is not None:
            out.append(f"<code>{html.escape(code, quote=False)}</code>")
        elif bold is not None:
            out.append(f"<strong>{inline_html(bold)}</strong>")
        else:
            out.append(f"<em>{inline_html(em)}</em>")
        pos = m.end()
    out.append(html.escape(text[pos:], quote=False))
    return "".join(out)


def plain_text(text: str) -> str:
    r"""What the report's inline Markdown reads as, without markup (a page's title).

    Examples
    --------
    >>> plain_text(r"Reproduction of *A \*B\** and `c*d`")
    'Reproduction of A *B* and c*d'
    """
    return html.unescape(re.sub(r"<[^>]+>", "", inline_html(text)))


_MIME = {".png": "image/png", ".gif": "image/gif", ".jpg": "image/jpeg", ".jpeg": "image/jpeg",
         ".svg": "image/svg+xml"}


def _data_uri(path: Path) -> str:
    mime = _MIME.get(path.suffix.lower(), "application/octet-stream")
    return f"data:{mime};base64,{base64.b64encode(path.read_bytes()).decode('ascii')}"


_STYLE = """
body { font-family: system-ui, -apple-system, "Segoe UI", sans-serif; max-width: 1200px;
       margin: 2em auto; padding: 0 1em; line-height: 1.45; color: #222; }
table { border-collapse: collapse; margin: 0.8em 0; font-size: 0.88em; display: block;
        overflow-x: auto; }
th, td { border: 1px solid #ccc; padding: 0.25em 0.55em; text-align: left; white-space: nowrap; }
th { background: #f2f2f2; }
tr:nth-child(even) td { background: #fafafa; }
figure { margin: 1.2em 0; }
figure img { max-width: 100%; height: auto; border: 1px solid #ddd; }
figcaption { font-style: italic; font-size: 0.9em; }
code { background: #f4f4f4; padding: 0 0.2em; }
nav ul { columns: 2; }
""".strip()


def _slug(text: str, used: set[str]) -> str:
    base = re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-") or "section"
    slug, k = base, 2
    while slug in used:
        slug, k = f"{base}-{k}", k + 1
    used.add(slug)
    return slug


def to_html(blocks: Sequence[Block], *, base_dir: str | Path, title: str | None = None) -> str:
    """The blocks as one self-contained HTML page.

    Every :class:`Figure` and :class:`Animation` is read from ``base_dir`` and embedded as a
    ``data:`` URI; the page has its style inline, a table of contents of the level-2 headings,
    and no reference to anything outside itself.

    Parameters
    ----------
    blocks : sequence of Block
    base_dir : path
        The directory the figures' files are relative to (the report's).
    title : str, optional
        The page title, plain text (default: the first heading's text without its markup,
        :func:`plain_text`).

    Raises
    ------
    FileNotFoundError
        For a figure whose file is missing.
    """
    base_dir = Path(base_dir)
    if title is None:
        title = next((plain_text(b.text) for b in blocks if isinstance(b, Heading)),
                     "hiform report")
    used: set[str] = set()
    ids = {i: _slug(b.text, used) for i, b in enumerate(blocks) if isinstance(b, Heading)}
    toc = [f'<li><a href="#{ids[i]}">{inline_html(b.text)}</a></li>'
           for i, b in enumerate(blocks) if isinstance(b, Heading) and b.level == 2]
    body = []
    for i, b in enumerate(blocks):
        if isinstance(b, Heading):
            level = min(max(int(b.level), 1), 6)
            body.append(f'<h{level} id="{ids[i]}">{inline_html(b.text)}</h{level}>')
            if level == 1 and toc:
                body.append("<nav><ul>" + "".join(toc) + "</ul></nav>")
        elif isinstance(b, Paragraph):
            body.append(f"<p>{inline_html(b.text)}</p>")
        elif isinstance(b, Bullets):
            items = ["<li>" + "<br>".join(inline_html(part.strip()) for part in item.split("\n"))
                     + "</li>" for item in b.items]
            body.append("<ul>" + "".join(items) + "</ul>")
        elif isinstance(b, Table):
            head = "".join(f"<th>{inline_html(h)}</th>" for h in b.headers)
            rows = "".join("<tr>" + "".join(f"<td>{inline_html(c)}</td>" for c in r) + "</tr>"
                           for r in b.rows)
            body.append(f"<table><thead><tr>{head}</tr></thead><tbody>{rows}</tbody></table>")
        elif isinstance(b, (Figure, Animation)):
            kind = "animation" if isinstance(b, Animation) else "figure"
            alt = html.escape(b.caption)
            body.append(f'<figure class="{kind}"><img src="{_data_uri(base_dir / b.file)}" '
                        f'alt="{alt}" data-file="{html.escape(b.file)}">'
                        f"<figcaption>{html.escape(b.caption, quote=False)}</figcaption></figure>")
        else:
            raise TypeError(f"not a report block: {b!r}")
    return "\n".join(['<!DOCTYPE html>', '<html lang="en">', "<head>", '<meta charset="utf-8">',
                      '<meta name="viewport" content="width=device-width, initial-scale=1">',
                      f"<title>{html.escape(title)}</title>", f"<style>\n{_STYLE}\n</style>",
                      "</head>", "<body>", *body, "</body>", "</html>"]) + "\n"
