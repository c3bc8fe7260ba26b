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
import re
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

from matplotlib.figure import Figure

from mcatune.errors import McatuneError, RunError
from mcatune.files import WriteError, write_whole
from mcatune.report import pdf_images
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
    """Create ``out`` after :func:`check_out_dir` (a folder that cannot be made is a
    :class:`~mcatune.files.WriteError` naming it and ``--out``)."""
    check_out_dir(out, force)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise WriteError(out, exc, "--out") from exc


PDF_PRODUCER = "WeasyPrint"
"""How the PDFs written here name their producer (the PDF's ``/Producer`` entry)."""


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


def write_pdf(html: str, path: Path, chosen_by: str | None = None) -> str:
    """Write ``html`` as the PDF ``path`` with WeasyPrint (relative URLs against its
    folder); returns ``"WeasyPrint <version>"``. Its RGB PNG figures go into the PDF as
    they are (:func:`mcatune.report.pdf_images.pass_pngs_through`).

    A WeasyPrint that cannot be imported or fails to render is a
    :class:`~mcatune.errors.McatuneError` naming the file and the reason; a full disk is
    a :class:`~mcatune.files.WriteError` naming it (and ``chosen_by``, what chose the
    folder). Either way no PDF is left behind, and a previous one stays as it was (it is
    written whole to a temporary name and renamed, :func:`mcatune.files.write_whole`).
    """
    path = Path(path)

    def write(tmp: Path) -> None:
        if pdf_images.supported():
            document, cache = pdf_images.render(html, path.parent)
            pdf_images.pass_pngs_through(cache)
            document.write_pdf(str(tmp))
        else:
            import weasyprint

            weasyprint.HTML(string=html, base_url=str(path.parent)).write_pdf(str(tmp))

    return _write_with_weasyprint(path, write, chosen_by)


def write_pdf_ahead(html: str, placeholders: Mapping[str, bytes], path: Path,
                    wait_images: Callable[[], Mapping[str, bytes] | None],
                    chosen_by: str | None = None) -> str:
    """Lay ``html`` out and write it as the PDF ``path`` as :func:`write_pdf` does, its
    figures still ``placeholders`` ({key: placeholder PNG}, each in ``html``), their
    pixels taken from ``wait_images()`` at the end
    (:func:`mcatune.report.pdf_images.write_pdf_ahead`). Raises
    :class:`~mcatune.report.pdf_images.AheadFailed` (nothing written) when the figures
    do not fit their placeholders; other errors as :func:`write_pdf`."""
    path = Path(path)

    def write(tmp: Path) -> None:
        document, cache = pdf_images.render(html, path.parent)
        pdf_images.write_pdf_ahead(document, cache, placeholders, tmp, wait_images)

    return _write_with_weasyprint(path, write, chosen_by)


def _write_with_weasyprint(path: Path, write: Callable[[Path], None],
                           chosen_by: str | None) -> str:
    """``write(tmp)`` with WeasyPrint, whole (:func:`write_pdf`'s errors)."""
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
    try:
        write_whole(path, write, chosen_by=chosen_by)
    except (WriteError, pdf_images.AheadFailed):
        raise
    except Exception as exc:
        raise McatuneError(f"{path}: WeasyPrint failed to render the PDF "
                           f"({_one_line(exc)})") from exc
    finally:
        logger.setLevel(level)
    return f"{PDF_PRODUCER} {weasyprint.__version__}"


def write_page(out: Path, stem: str, html: str, chosen_by: str | None = "--out"
               ) -> tuple[Path, Path]:
    """Write ``<stem>.html`` and ``<stem>.pdf`` into ``out`` (prepared by the caller),
    each whole (:func:`mcatune.files.write_whole`); ``chosen_by`` names what chose
    ``out`` in the message of a failed write."""
    html_path, pdf_path = out / f"{stem}.html", out / f"{stem}.pdf"
    write_whole(html_path, html, chosen_by=chosen_by)
    write_pdf(html, pdf_path, chosen_by)
    return html_path, pdf_path
