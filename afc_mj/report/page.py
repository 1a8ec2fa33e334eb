"""One report page per output folder: ``index.html`` and ``report.md``.

:func:`write_report` lists what a run left under a folder, with links relative to it (so
the folder can be moved, zipped or served as it is): every metrics table (``metrics.md``,
rendered as a table, with its ``.csv``), every figure (``.png``), every video (``.mp4``,
playable in the page) and every recording (``.npz``), grouped by sub-folder. Files whose
name starts with a dot (temporary files) are skipped. Both files are written atomically.
"""

from __future__ import annotations

import html
from collections.abc import Iterable
from pathlib import Path
from urllib.parse import quote

from ..files import write_text

KINDS = {"metrics": "metrics.md", "figures": "*.png", "videos": "*.mp4", "recordings": "*.npz"}

_STYLE = """
body { font-family: sans-serif; margin: 1.5em; max-width: 1400px; color: #222; }
h1 { font-size: 1.5em; } h2 { font-size: 1.25em; border-bottom: 1px solid #ccc; }
h3 { font-size: 1.05em; }
table { border-collapse: collapse; font-size: 0.8em; margin: 0.5em 0 1em 0; display: block;
        overflow-x: auto; }
th, td { border: 1px solid #bbb; padding: 2px 6px; text-align: right; white-space: nowrap; }
th { background: #eee; }
.grid { display: flex; flex-wrap: wrap; gap: 12px; }
figure { margin: 0; width: 440px; } figure img, figure video { width: 100%; border: 1px solid #ddd; }
figcaption { font-size: 0.8em; color: #555; word-break: break-all; }
"""


def _files(folder: Path, pattern: str) -> list[Path]:
    """Matching files under ``folder``, hidden ones skipped; the folder's own first, then by path."""
    found = [p for p in folder.rglob(pattern)
             if p.is_file() and not any(part.startswith(".") for part in p.relative_to(folder).parts)]
    return sorted(found, key=lambda p: (len(p.relative_to(folder).parts), p.as_posix()))


def _link(folder: Path, path: Path) -> str:
    return quote(path.relative_to(folder).as_posix())


def _group(folder: Path, paths: Iterable[Path]) -> dict[str, list[Path]]:
    groups: dict[str, list[Path]] = {}
    for p in paths:
        groups.setdefault(p.parent.relative_to(folder).as_posix(), []).append(p)
    return groups


def _table_rows(markdown: str) -> list[list[str]]:
    """The cells of a Markdown table (the separator row dropped)."""
    rows = []
    for line in markdown.splitlines():
        line = line.strip()
        if not line.startswith("|"):
            continue
        cells = [c.strip() for c in line.strip("|").split("|")]
        if all(set(c) <= set("-: ") for c in cells):
            continue
        rows.append(cells)
    return rows


def _html_table(markdown: str) -> str:
    rows = _table_rows(markdown)
    if not rows:
        return f"<pre>{html.escape(markdown)}</pre>"
    head = "".join(f"<th>{html.escape(c)}</th>" for c in rows[0])
    body = "".join("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in r) + "</tr>"
                   for r in rows[1:])
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def _where(group: str) -> str:
    return "this folder" if group == "." else group


def write_report(folder: str | Path, *, title: str | None = None) -> tuple[Path, Path]:
    """Write ``folder/index.html`` and ``folder/report.md``; their paths (module docstring)."""
    folder = Path(folder)
    if not folder.is_dir():
        raise FileNotFoundError(f"not a folder: {folder}")
    title = title or f"afc_mj results: {folder.resolve().name}"
    found = {kind: _files(folder, pattern) for kind, pattern in KINDS.items()}
    h = [f"<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>{html.escape(title)}"
         f"</title><style>{_STYLE}</style></head><body>", f"<h1>{html.escape(title)}</h1>"]
    md = [f"# {title}", ""]
    counts = ", ".join(f"{len(v)} {k}" for k, v in found.items())
    h.append(f"<p>{html.escape(counts)}; links are relative to this page.</p>")
    md += [counts + "; links are relative to this page.", ""]

    h.append("<h2>Metrics</h2>")
    md += ["## Metrics", ""]
    for table in found["metrics"]:
        where = _where(table.parent.relative_to(folder).as_posix())
        text = table.read_text()
        csv = table.with_suffix(".csv")
        links = f'<a href="{_link(folder, table)}">{html.escape(table.name)}</a>'
        md_links = f"[{table.name}]({_link(folder, table)})"
        if csv.is_file():
            links += f', <a href="{_link(folder, csv)}">{html.escape(csv.name)}</a>'
            md_links += f", [{csv.name}]({_link(folder, csv)})"
        h += [f"<h3>{html.escape(where)} ({links})</h3>", _html_table(text)]
        md += [f"### {where} ({md_links})", "", text.strip(), ""]
    if not found["metrics"]:
        h.append("<p>none</p>")
        md += ["none", ""]

    for kind, heading in (("videos", "Videos"), ("figures", "Figures")):
        h.append(f"<h2>{heading}</h2>")
        md += [f"## {heading}", ""]
        for group, paths in _group(folder, found[kind]).items():
            h += [f"<h3>{html.escape(_where(group))}</h3>", '<div class="grid">']
            md += [f"### {_where(group)}", ""]
            for p in paths:
                src, name = _link(folder, p), html.escape(p.name)
                media = (f'<video controls preload="metadata" src="{src}"></video>' if kind == "videos"
                         else f'<a href="{src}"><img src="{src}" alt="{name}" loading="eager"></a>')
                h.append(f"<figure>{media}<figcaption>{name}</figcaption></figure>")
                md.append(f"[{p.name}]({src})" if kind == "videos" else f"![{p.stem}]({src})")
            h.append("</div>")
            md.append("")
        if not found[kind]:
            h.append("<p>none</p>")
            md += ["none", ""]

    h.append("<h2>Recordings</h2><ul>")
    md += ["## Recordings", ""]
    for p in found["recordings"]:
        src = _link(folder, p)
        h.append(f'<li><a href="{src}">{html.escape(p.relative_to(folder).as_posix())}</a></li>')
        md.append(f"- [{p.relative_to(folder).as_posix()}]({src})")
    h.append("</ul><p>Load a recording with numpy alone: <code>z = np.load(path); "
             "json.loads(str(z[\"metadata\"]))</code>, or with "
             "<code>afc_mj.run.recording.Recording.load(path)</code>.</p></body></html>")
    md.append("")
    index = write_text(folder / "index.html", "\n".join(h) + "\n")
    report = write_text(folder / "report.md", "\n".join(md) + "\n")
    return index, report
