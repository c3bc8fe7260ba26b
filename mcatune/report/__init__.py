"""The tuning report of a run: one self-contained HTML file (inline SVG) and a PDF.

``build_report(run_dir, out_dir) -> (html_path, pdf_path)`` is the entry point; the parts
(``collect`` a run, ``verdict``, ``make_report``, ``render_html``; the PDF is
``mcatune.report.pages.write_pdf``) are exposed for scripts. The report opens with the verdict
(:mod:`mcatune.runs.verdict`): one green/amber/red line per check a platform operator
needs, before any headline number.

The builder's names are resolved on first use (PEP 562): a run that computes its verdict
imports ``mcatune.runs.results`` and ``mcatune.runs.verdict`` only, not matplotlib and the
PDF writer of ``mcatune.report.build`` (0.14 s of imports, and matplotlib's config folder in
the user's home).
"""

from __future__ import annotations

from typing import Any

from mcatune.runs.results import ReportData, collect
from mcatune.runs.verdict import Check, Verdict, verdict

_BUILD = ("HTML_NAME", "PDF_NAME", "Report", "build_report", "make_report", "render_html",
          "write_report")

__all__ = [  # the builder's names are resolved by __getattr__
    "HTML_NAME", "PDF_NAME", "Check", "Report", "ReportData", "Verdict", "build_report",
    "collect", "make_report", "render_html", "verdict", "write_report",
]


def __getattr__(name: str) -> Any:
    if name not in _BUILD:
        raise AttributeError(f"module 'mcatune.report' has no attribute {name!r}")
    from mcatune.report import build

    return getattr(build, name)
