"""The building blocks of the HTML report (`report.html`): escaped text, tables, embedded images, plotly
figures and the page around them — one self-contained file, nothing fetched when it is viewed.

The interactive figures use plotly.js (MIT licence), which the `plotly` Python package ships. Its minified
library is 4.8 MB, nearly all of the report's size budget (5 MB for Table I with steps), so the page carries
it once, gzip-compressed and base64-encoded (≈ 2 MB), and unpacks it with the browser's own
`DecompressionStream` (Chromium 80, Firefox 113, Safari 16.4 and later); each figure is its plotly JSON in a
``<script type="application/json">`` drawn once the library is loaded. ``window.avpReport`` is a promise of
the number of figures drawn (it rejects if one fails). Tables and images are plain HTML: they need no script.
"""

from __future__ import annotations

import base64
import gzip
import html
import json
import re
from collections.abc import Sequence
from functools import cache

CSS = """
body { font: 14px/1.45 system-ui, -apple-system, "Segoe UI", Roboto, sans-serif; color: #1d2329; margin: 0; }
main { max-width: 1600px; margin: 0 auto; padding: 0 24px 48px; }
header { background: #24384f; color: #fff; padding: 18px 24px; }
header h1 { margin: 0 0 4px; font-size: 22px; }
header p { margin: 0; opacity: .85; }
nav { position: sticky; top: 0; background: #f3f5f8; border-bottom: 1px solid #d8dde3; padding: 6px 24px;
      z-index: 10; font-size: 13px; }
nav a { margin-right: 14px; color: #24384f; text-decoration: none; }
h2 { border-bottom: 2px solid #24384f; padding-bottom: 3px; margin-top: 36px; }
h3 { margin: 22px 0 6px; }
table { border-collapse: collapse; margin: 8px 0 4px; font-size: 13px; }
th, td { border: 1px solid #d8dde3; padding: 3px 6px; text-align: right; white-space: nowrap; }
th { background: #eef1f5; white-space: normal; overflow-wrap: anywhere; vertical-align: bottom; max-width: 7.5em; }
td.text, th.text { text-align: left; }
tr:nth-child(even) td { background: #fafbfc; }
.scroll { overflow-x: auto; }
ul.notes { margin: 4px 0; padding-left: 20px; color: #4b5563; font-size: 13px; }
figure { margin: 12px 0; }
figure img { max-width: 100%; height: auto; border: 1px solid #e5e7eb; }
figcaption { color: #4b5563; font-size: 13px; margin-top: 4px; }
.plot { width: 100%; min-height: 420px; }
.noscript { color: #9a3412; }
pre { background: #f6f8fa; padding: 10px; overflow-x: auto; font-size: 12px; border: 1px solid #e5e7eb; }
details summary { cursor: pointer; font-weight: 600; margin: 6px 0; }
dl.facts { display: grid; grid-template-columns: max-content 1fr; gap: 2px 14px; margin: 6px 0; }
dl.facts dt { color: #4b5563; }
dl.facts dd { margin: 0; font-family: ui-monospace, monospace; font-size: 12.5px; word-break: break-all; }
"""

LOADER = """
window.avpReport = (async () => {
  const packed = document.getElementById("avp-plotly");
  const specs = document.querySelectorAll("script[data-avp-figure]");
  if (!specs.length) return 0;
  const bytes = Uint8Array.from(atob(packed.textContent.trim()), c => c.charCodeAt(0));
  const stream = new Blob([bytes]).stream().pipeThrough(new DecompressionStream("gzip"));
  const library = document.createElement("script");
  library.textContent = await new Response(stream).text();
  document.head.appendChild(library);
  let drawn = 0;
  for (const spec of specs) {
    const target = document.getElementById(spec.dataset.avpFigure);
    const fig = JSON.parse(spec.textContent);
    await Plotly.newPlot(target, fig.data, fig.layout, {responsive: true, displaylogo: false});
    target.dataset.drawn = "true";
    drawn += 1;
  }
  document.body.dataset.figuresDrawn = String(drawn);
  return drawn;
})();
window.avpReport.catch(err => console.error("avp report: a figure could not be drawn:", err));
"""


def esc(value: object) -> str:
    """`value` as HTML text (``&``, ``<``, ``>`` and quotes escaped)."""
    return html.escape(str(value), quote=True)


_NUMERIC = re.compile(r"^[–\-+]?[\d.]+( %)?( \[.*\]| \(n too small\))?$|^–$")


def table(header: Sequence[str], rows: Sequence[Sequence[str]], table_id: str | None = None) -> str:
    """An HTML table of text cells (numbers right-aligned, text left-aligned), in a horizontally scrolling box."""
    ident = f' id="{esc(table_id)}"' if table_id else ""

    def cell(tag: str, text: str) -> str:
        kind = "" if _NUMERIC.match(text) else ' class="text"'
        return f"<{tag}{kind}>{esc(text)}</{tag}>"

    head = "".join(cell("th", h) for h in header)
    body = "\n".join("<tr>" + "".join(cell("td", c) for c in r) + "</tr>" for r in rows)
    return f'<div class="scroll"><table{ident}><thead><tr>{head}</tr></thead>\n<tbody>\n{body}\n</tbody></table></div>'


def _split_row(line: str) -> list[str]:
    """The cells of one markdown table row (``\\|`` is a literal bar; ``**bold**`` shown as plain text)."""
    inner = line.strip()[1:-1] if line.strip().endswith("|") else line.strip()[1:]
    cells = re.split(r"(?<!\\)\|", inner)
    return [c.strip().replace("\\|", "|").replace("**", "") for c in cells]


def markdown_blocks(markdown: str, table_id: str | None = None) -> str:
    """Markdown of pipe tables and plain lines (what `avp zoo table` prints) as HTML: each table a `table`,
    each ``- item`` a list item, other lines paragraphs. Tables are numbered ``table_id-N`` from 1."""
    out, lines, n = [], markdown.splitlines(), 0
    i = 0
    while i < len(lines):
        line = lines[i]
        if line.lstrip().startswith("|"):
            block = []
            while i < len(lines) and lines[i].lstrip().startswith("|"):
                block.append(lines[i])
                i += 1
            rows = [_split_row(b) for b in block if not re.fullmatch(r"\|?[\s:|-]+\|?", b.strip())]
            n += 1
            out.append(table(rows[0], rows[1:], f"{table_id}-{n}" if table_id else None))
            continue
        text = line.strip()
        if text.startswith("## "):
            out.append(f"<h3>{esc(text[3:])}</h3>")
        elif text.startswith("- "):
            out.append(f'<ul class="notes"><li>{esc(text[2:])}</li></ul>')
        elif text:
            out.append(f"<p>{esc(text)}</p>")
        i += 1
    return "\n".join(out)


def notes(items: Sequence[str]) -> str:
    """A list of notes under a table (each ends with a full stop)."""
    if not items:
        return ""
    return '<ul class="notes">' + "".join(f"<li>{esc(n.rstrip('.'))}.</li>" for n in items) + "</ul>"


def image(data: bytes, mime: str, alt: str, caption: str = "", image_id: str | None = None) -> str:
    """An image embedded as a data URI (``image/png``, ``image/svg+xml``), with its caption."""
    ident = f' id="{esc(image_id)}"' if image_id else ""
    src = f"data:{mime};base64,{base64.b64encode(data).decode('ascii')}"
    cap = f"<figcaption>{esc(caption)}</figcaption>" if caption else ""
    return f'<figure><img{ident} src="{src}" alt="{esc(alt)}">{cap}</figure>'


def _script_json(value: object) -> str:
    """JSON that can stand inside a ``<script>`` element (no ``</`` that would end it, no ``<!--``)."""
    return json.dumps(value, separators=(",", ":"), allow_nan=False).replace("</", "<\\/").replace("<!--", "<\\!--")


def plot(figure: dict, figure_id: str, caption: str = "", height: int = 460) -> str:
    """A plotly figure ({"data": [...], "layout": {...}}) drawn into a div once the library is unpacked."""
    cap = f"<figcaption>{esc(caption)}</figcaption>" if caption else ""
    return (
        f'<figure><div class="plot" id="{esc(figure_id)}" style="height:{height}px"></div>{cap}'
        f'<script type="application/json" data-avp-figure="{esc(figure_id)}">{_script_json(figure)}</script>'
        "</figure>"
    )


@cache
def plotly_library() -> str:
    """plotly.min.js of the installed plotly package, gzip-compressed (no timestamp: the same bytes every
    time) and base64-encoded, in a non-executed script element."""
    from importlib.resources import files

    js = files("plotly").joinpath("package_data", "plotly.min.js").read_bytes()
    packed = base64.b64encode(gzip.compress(js, compresslevel=9, mtime=0)).decode("ascii")
    return f'<script type="application/octet-stream" id="avp-plotly">{packed}</script>'


def plotly_version() -> str:
    from importlib.metadata import version

    return version("plotly")


def page(title: str, subtitle: str, sections: Sequence[tuple[str, str, str]], interactive: bool) -> str:
    """The whole document: a header, a navigation bar and one ``<section id=…>`` per (id, heading, body);
    with `interactive`, the packed plotly library and its loader."""
    nav = "".join(f'<a href="#{esc(i)}">{esc(h)}</a>' for i, h, _ in sections)
    body = "\n".join(f'<section id="{esc(i)}">\n<h2>{esc(h)}</h2>\n{b}\n</section>' for i, h, b in sections)
    scripts = f"{plotly_library()}\n<script>{LOADER}</script>" if interactive else ""
    noscript = (
        '<noscript><p class="noscript">The interactive figures need JavaScript; the tables and images do not.'
        "</p></noscript>"
        if interactive
        else ""
    )
    return (
        "<!DOCTYPE html>\n"
        '<html lang="en">\n<head>\n<meta charset="utf-8">\n'
        '<meta name="viewport" content="width=device-width, initial-scale=1">\n'
        f"<title>{esc(title)}</title>\n<style>{CSS}</style>\n</head>\n<body>\n"
        f"<header><h1>{esc(title)}</h1><p>{esc(subtitle)}</p></header>\n<nav>{nav}</nav>\n"
        f"<main>\n{noscript}\n{body}\n</main>\n{scripts}\n</body>\n</html>\n"
    )
