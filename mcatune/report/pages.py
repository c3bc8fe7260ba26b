"""Self-contained HTML pages (and their PDF) in the report's look, for ``compare`` and
``sensitivity``: the report template's stylesheet, inline SVG figures, and the one place
that writes a PDF (:func:`write_pdf`, WeasyPrint; the report uses it too).

WeasyPrint is a dependency and the only PDF engine: when it cannot be imported (its system
libraries, Pango, are missing) or fails to render, the PDF is not written and the error
says so in one line; no second engine stands in with a different document.

An existing output directory with files in it is refused unless ``force``.
"""

from __future__ import annotations

import html as html_lib
import logging
import os
import re
from collections.abc import Sequence
from pathlib import Path

from matplotlib.figure import Figure

from mcatune.errors import McatuneError, RunError
from mcatune.report.plots import to_svg

REPORT_TEMPLATE = Path(__file__).parent / "report.html"


def report_css(footer: str) -> str:
    """The report template's stylesheet, its page footer naming ``footer``."""
    text = REPORT_TEMPLATE.read_text(encoding="utf-8")
    m = re.search(r"<style>(.*?)</style>", text, flags=re.S)
    css = m.group(1) if m else ""
    css = re.sub(r"\{\{.*?\}\}", footer.replace('"', "'"), css)
    return re.sub(r"\{%.*?%\}", "", css)


def esc(value: object) -> str:
    """HTML-escaped text."""
    return html_lib.escape(str(value))


def table_html(header: Sequence[str], rows: Sequence[Sequence[object]],
               numeric_from: int = 1, classes: str = "") -> str:
    """A table; columns from ``numeric_from`` on are right-aligned numbers (cells are
    escaped unless they are already ``<...>`` markup)."""
    def cell(v: object, num: bool) -> str:
        text = str(v)
        body = text if text.startswith("<") else esc(text)
        return f'<td class="num">{body}</td>' if num else f"<td>{body}</td>"

    head = "".join(f'<th class="num">{esc(h)}</th>' if i >= numeric_from else f"<th>{esc(h)}</th>"
                   for i, h in enumerate(header))
    body = "\n".join("<tr>" + "".join(cell(v, i >= numeric_from) for i, v in enumerate(r))
                     + "</tr>" for r in rows)
    cls = f' class="{classes}"' if classes else ""
    return f"<table{cls}><tr>{head}</tr>\n{body}\n</table>"


def figure_html(fig: Figure, caption: str, salt: str) -> str:
    """A figure as inline SVG with its caption."""
    return (f"<figure>{to_svg(fig, salt)}<figcaption>{esc(caption)}</figcaption>"
            "</figure>")


def page_html(title: str, subtitle: str, body: str) -> str:
    """A whole page: the report's style, a title, a subtitle, the body."""
    return (f'<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n'
            f'<meta name="viewport" content="width=device-width, initial-scale=1">\n'
            f"<title>{esc(title)}</title>\n<style>{report_css(title)}</style>\n</head>\n"
            f'<body>\n<h1>{esc(title)}</h1>\n<p class="sub">{subtitle}</p>\n{body}\n'
            "</body>\n</html>\n")


def check_out_dir(out: Path, force: bool) -> None:
    """RunError when ``out`` is a file, or (unless ``force``) a folder that holds files."""
    if out.exists() and not out.is_dir():
        raise RunError(f"--out {out} is a file; give a directory")
    if out.is_dir() and any(out.iterdir()) and not force:
        raise RunError(f"--out {out} exists and is not empty; choose another or add --force")


def prepare_out_dir(out: Path, force: bool) -> None:
    """Create ``out`` after :func:`check_out_dir`."""
    check_out_dir(out, force)
    out.mkdir(parents=True, exist_ok=True)


PDF_PRODUCER = "WeasyPrint"
"""How the PDFs written here name their producer (the PDF's ``/Producer`` entry)."""


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


def write_pdf(html: str, path: Path) -> str:
    """Write ``html`` as the PDF ``path`` with WeasyPrint (relative URLs against its
    folder); returns ``"WeasyPrint <version>"``.

    A WeasyPrint that cannot be imported or fails to render is a
    :class:`~mcatune.errors.McatuneError` naming the file and the reason, and no PDF is
    left behind (it is written to a temporary name and renamed when complete).
    """
    path = Path(path)
    try:
        import weasyprint
    except Exception as exc:  # ImportError, or OSError from its system libraries
        raise McatuneError(f"{path}: cannot write the PDF, WeasyPrint does not load "
                           f"({_one_line(exc)}; it needs the Pango library)") from exc
    # WeasyPrint's CSS parser warns about every SVG presentation property of the inline
    # figures ("unknown property stroke"), which its SVG renderer then applies: silence it.
    logger = logging.getLogger("weasyprint")
    level = logger.level
    logger.setLevel(logging.ERROR)
    partial = path.with_name(f".{path.name}.{os.getpid()}.part")
    try:
        weasyprint.HTML(string=html, base_url=str(path.parent)).write_pdf(str(partial))
        os.replace(partial, path)
    except Exception as exc:
        partial.unlink(missing_ok=True)
        raise McatuneError(f"{path}: WeasyPrint failed to render the PDF "
                           f"({_one_line(exc)})") from exc
    finally:
        logger.setLevel(level)
    return f"{PDF_PRODUCER} {weasyprint.__version__}"


def write_page(out: Path, stem: str, html: str) -> tuple[Path, Path]:
    """Write ``<stem>.html`` and ``<stem>.pdf`` into ``out`` (prepared by the caller)."""
    html_path, pdf_path = out / f"{stem}.html", out / f"{stem}.pdf"
    html_path.write_text(html, encoding="utf-8")
    write_pdf(html, pdf_path)
    return html_path, pdf_path
