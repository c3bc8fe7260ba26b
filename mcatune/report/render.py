"""The report's figures drawn and rendered on two cores, and its PDF written beside them.

A report has about a dozen figures; drawing them with matplotlib is most of the report's
time after the PDF (docs/report.md, "How fast"). :func:`render_report_files` forks one
helper process (Linux and other POSIX systems with ``fork``, from a single-threaded
process): the helper draws part of the figures (the data are already in its copy of the
memory: nothing is pickled but the PNGs coming back), then imports WeasyPrint while this
process draws the rest, and writes the PDF of the HTML it is sent. This process writes
the HTML.

Inside :func:`pdf_helper_ahead` (``mt.write_report`` and :func:`mcatune.report.build.
build_report` open it before they collect the run's data) a PDF helper is forked first:
it imports WeasyPrint while this process waits for the re-evaluation of the run's sets,
and the figures' helper, forked once the data are there, only draws. As soon as the page's
text is made, the PDF helper is sent the page with a placeholder of each figure's size
(known before it is drawn, :mod:`mcatune.report.figure_size`): it lays the PDF out and
writes it while the figures are drawn, and puts their pixels in at the end
(:mod:`mcatune.report.pdf_images`), so the PDF no longer starts after the last figure.

Where forking is not possible, or a helper dies or stops answering, this process does the
missing work itself: the files are the same either way, and an error is raised here,
from this process's own attempt (one line, as without the helper).
"""

from __future__ import annotations

import os
import queue
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from multiprocessing import Pipe
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

from matplotlib.figure import Figure

import mcatune.report.plots as plots
from mcatune.files import write_whole
from mcatune.report import pdf_images
from mcatune.report.figure_size import figure_size_px
from mcatune.report.pages import write_pdf, write_pdf_ahead

Progress = Callable[[str], None] | None
"""Where progress lines go (one call per line, e.g. "report: figures 3/11"), or None."""

FigureJob = tuple[str, str, Callable[[], Figure]]
"""A figure of the report: (key, caption, a call that draws it)."""

HELPER_TIMEOUT_S = 120.0
"""Longest wait for one message of the helper (a figure, the PDF) before it is killed and
this process does the rest: a figure takes well under a second, the PDF a few seconds."""

WEASYPRINT_COST = 2.5
"""WeasyPrint's import in units of :func:`_cost` (~0.6 s of CPU): the helper, which
imports it after its figures (unless a PDF helper of :func:`pdf_helper_ahead` does), gets
that much less figure work."""

PREPARE_COST = 1.5
"""The page's text (``prepare`` of :func:`render_report_files`: the verdict, the tables,
the template; ~0.35 s of CPU) in units of :func:`_cost`: this process's head start."""


def _cost(key: str) -> float:
    """Relative cost of drawing a figure, a unit ~0.23 s of CPU (measured on the demo run,
    docs/report.md): twelve-panel time plots 3, the four-panel Bode plots 1.3 (their
    minor ticks as markers), the parameters 0.4, the rest 1."""
    if key.endswith("signals") or key in ("perceived", "pose"):
        return 3.0
    if key.startswith("omct:"):
        return 1.3
    if key == "parameters":
        return 0.4
    return 1.0


def split(keys: Sequence[str], weasyprint_cost: float = WEASYPRINT_COST,
          prepare_cost: float = 0.0) -> tuple[list[int], list[int]]:
    """Indices of the figures this process draws and of those the helper draws: the
    costliest first, each to the side with less work so far, this process's side starting
    ``prepare_cost`` behind (the page's text it makes first) and the helper's
    ``weasyprint_cost`` (it imports WeasyPrint after its figures; 0 when a PDF helper of
    :func:`pdf_helper_ahead` does)."""
    mine: list[int] = []
    helper: list[int] = []
    load = [prepare_cost, weasyprint_cost]
    for i in sorted(range(len(keys)), key=lambda i: -_cost(keys[i])):
        side = 0 if load[0] <= load[1] else 1
        (mine if side == 0 else helper).append(i)
        load[side] += _cost(keys[i])
    return sorted(mine), sorted(helper)


def can_fork() -> bool:
    """Whether a helper process may be forked here: ``os.fork`` exists (not on Windows;
    macOS's system libraries do not support it), and every thread but this one is a
    daemon (tqdm's monitor, say): a non-daemon thread may hold a lock the child would
    wait on forever."""
    others = [t for t in threading.enumerate() if t is not threading.current_thread()]
    return (hasattr(os, "fork") and sys.platform != "darwin"
            and threading.current_thread() is threading.main_thread()
            and all(t.daemon for t in others))


def render_report_files(jobs: Sequence[FigureJob], make_html: Callable[[dict[str, str]], str],
                        html_path: Path, pdf_path: Path, chosen_by: str | None = None,
                        progress: Progress = None, parallel: bool = True,
                        prepare: Callable[[], None] | None = None) -> None:
    """Draw every figure of ``jobs`` as PNG, write ``make_html({key: <img> element})`` to
    ``html_path`` and its PDF to ``pdf_path`` (each whole, :func:`mcatune.files.
    write_whole`): on two cores through a forked helper when ``parallel`` and
    :func:`can_fork`, else here, one after the other. ``prepare`` (the page's text, say)
    is called here once the helper is started, before this process's figures: it counts
    as :data:`PREPARE_COST` of figure work in the split."""
    keys = [k for k, _, _ in jobs]
    say = progress or (lambda _line: None)
    images: dict[str, str] = {}
    pngs: dict[str, bytes] = {}

    def done(key: str, png: bytes) -> None:
        pngs[key] = png
        images[key] = plots.png_img(png, f"figure {key}")  # the caption is beside it
        say(f"report: figures {len(images)}/{len(jobs)}")

    pdf_helper = _AHEAD.pop() if _AHEAD and parallel else None
    helper = (_Helper.start(jobs, pdf=pdf_helper is None,
                            prepare_cost=PREPARE_COST if prepare is not None else 0.0)
              if parallel and len(jobs) > 1 and can_fork() else None)
    pdf_helper = pdf_helper or helper
    try:
        if prepare is not None:
            prepare()
        ahead = pdf_helper is not None and pdf_helper.lay_out(jobs, make_html, pdf_path,
                                                              chosen_by)
        mine = range(len(jobs)) if helper is None else helper.mine
        for i in mine:
            done(keys[i], plots.to_png(jobs[i][2]()))
            if helper is not None:
                helper.collect(done, wait=False)
        if helper is not None:
            helper.collect(done, wait=True)
        for i, key in enumerate(keys):  # what a failed helper did not send
            if key not in images:
                done(key, plots.to_png(jobs[i][2]()))
        html = make_html({k: images[k] for k in keys})
        write_whole(html_path, html, chosen_by=chosen_by)
        say("report: PDF")
        if pdf_helper is None or not pdf_helper.write_pdf(html, pdf_path, chosen_by,
                                                          pngs if ahead else None):
            write_pdf(html, pdf_path, chosen_by)
    finally:
        for h in {id(h): h for h in (helper, pdf_helper) if h is not None}.values():
            h.stop()


PLACEHOLDER_SRC = "mcatune-placeholder:"
"""The ``src`` of figure ``i`` in the page sent to be laid out ahead (``...:<i>``): the PDF
helper puts a placeholder PNG of the figure's size there (:mod:`mcatune.report.
pdf_images`), which keeps the message small."""


def _placeholder_page(jobs: Sequence[FigureJob], make_html: Callable[[dict[str, str]], str]
                      ) -> tuple[str, list[tuple[str, tuple[int, int]]]] | None:
    """The page with each figure a placeholder of its size, and (key, size in px) per
    figure; None when a figure's size is not known before it is drawn."""
    sizes = []
    for key, _, draw in jobs:
        size = figure_size_px(draw, plots.DPI)
        if size is None:
            return None
        sizes.append((key, size))
    elements = {key: plots.img_element(f"{PLACEHOLDER_SRC}{i}", size, f"figure {key}")
                for i, (key, size) in enumerate(sizes)}
    return make_html(elements), sizes


_AHEAD: list[_Helper] = []
"""The PDF helper :func:`pdf_helper_ahead` started, until :func:`render_report_files`
takes it."""


@contextmanager
def pdf_helper_ahead(parallel: bool = True) -> Iterator[None]:
    """Within this block, a report written by :func:`render_report_files` has its PDF
    written by a helper forked here, at the block's start, which imports WeasyPrint
    meanwhile (while the caller collects the run's data: ~0.5 s of CPU off the figures'
    time). Nothing is started when ``parallel`` is false or forking is not possible; a
    helper not taken by the end of the block is stopped."""
    helper = _Helper.start([], pdf=True) if parallel and can_fork() else None
    if helper is not None:
        _AHEAD.append(helper)
    try:
        yield
    finally:
        if helper is not None:
            if helper in _AHEAD:
                _AHEAD.remove(helper)
            helper.stop()


class _Helper:
    """The forked helper process, seen from this process."""

    def __init__(self, pid: int, conn: Connection, mine: list[int], theirs: list[int],
                 keys: list[str]) -> None:
        self.pid: int | None = pid
        self.conn, self.mine, self.keys = conn, mine, keys
        self.pending = {keys[i] for i in theirs}
        self.alive = True
        # A thread receives the helper's messages as they come: the helper would otherwise
        # wait, blocked on a full pipe, until this process is done drawing a figure.
        self.inbox: queue.Queue[Any] = queue.Queue()
        self.reader = threading.Thread(target=self._read, name="report-helper", daemon=True)
        self.reader.start()

    def _read(self) -> None:
        while True:
            try:
                message = self.conn.recv()
            except (EOFError, OSError):
                self.inbox.put(None)
                return
            self.inbox.put(message)

    @classmethod
    def start(cls, jobs: Sequence[FigureJob], pdf: bool = True, prepare_cost: float = 0.0
              ) -> _Helper | None:
        """Fork a helper that draws its share of ``jobs`` (:func:`split`) and, if ``pdf``,
        then imports WeasyPrint and writes the PDFs it is sent (without ``pdf`` it ends
        once it has sent its figures)."""
        keys = [k for k, _, _ in jobs]
        mine, theirs = split(keys, WEASYPRINT_COST if pdf else 0.0, prepare_cost)
        # Modules the helper needs, imported before the fork: an import in a forked child
        # re-reads them from disk, and every import it does not need to do is time saved.
        from matplotlib.backends import backend_agg  # noqa: F401
        from PIL import Image  # noqa: F401
        from tsdownsample import M4Downsampler  # noqa: F401

        parent, child = Pipe(duplex=True)
        try:
            pid = os.fork()
        except OSError:
            parent.close()
            child.close()
            return None
        if pid == 0:  # the helper: never returns
            parent.close()
            _helper_main(child, [jobs[i] for i in theirs], pdf)
        child.close()
        return cls(pid, parent, mine, theirs, keys)

    def collect(self, done: Callable[[str, bytes], None], wait: bool) -> None:
        """Hand the figures the helper has sent to ``done``; with ``wait``, until it has
        sent them all (or failed: then :meth:`stop`, and the rest is drawn here)."""
        while self.alive and self.pending:
            message = self._recv(HELPER_TIMEOUT_S if wait else None)
            if message is _NOTHING:
                return
            if message is None or message[0] != "png":
                self.stop()
                return
            _, key, png = message
            self.pending.discard(key)
            done(key, png)

    def lay_out(self, jobs: Sequence[FigureJob], make_html: Callable[[dict[str, str]], str],
                pdf_path: Path, chosen_by: str | None) -> bool:
        """Send the helper the page with placeholders of the figures' sizes, to lay out and
        write as PDF while the figures are drawn (:func:`mcatune.report.pages.
        write_pdf_ahead`); whether it was sent (not when a size is unknown ahead)."""
        # Whether this WeasyPrint can is for the helper to find out: here the check would
        # import WeasyPrint, ~1 s of CPU (and a dozen gcc runs of ctypes' find_library).
        if not self.alive:
            return False
        page = _placeholder_page(jobs, make_html)
        if page is None:
            return False
        try:
            self.conn.send(("layout", page[0], page[1], str(pdf_path), chosen_by))
        except OSError:
            self.stop()
            return False
        return True

    def write_pdf(self, html: str, pdf_path: Path, chosen_by: str | None,
                  pngs: dict[str, bytes] | None = None) -> bool:
        """Whether the helper wrote the PDF (False: it failed or is gone; this process
        then writes it, and raises what went wrong). ``pngs``: the figures of the page
        the helper laid out ahead (:meth:`lay_out`); if they do not fit it, the helper
        renders ``html`` again."""
        if not self.alive:
            return False
        if pngs is not None:
            # The helper says when its PDF waits for the figures (or that it failed): the
            # figures (~1.3 MB) are sent only then, so no send waits on a stuck helper.
            message = self._recv(HELPER_TIMEOUT_S)
            if message in (None, _NOTHING):
                return False
            if message[0] == "ready":
                try:
                    self.conn.send(("images", pngs))
                except OSError:
                    self.stop()
                    return False
                message = self._recv(HELPER_TIMEOUT_S)
                if message in (None, _NOTHING):
                    return False
                if message[0] == "pdf-written":
                    return True
        try:
            self.conn.send(("pdf", html, str(pdf_path), chosen_by))
        except OSError:
            self.stop()
            return False
        message = self._recv(HELPER_TIMEOUT_S)
        return message not in (None, _NOTHING) and message[0] == "pdf-written"

    def _recv(self, timeout_s: float | None) -> Any:
        """The helper's next message; None: it is gone or timed out after ``timeout_s``
        (it is stopped); ``_NOTHING``: none waiting (``timeout_s`` None)."""
        try:
            if timeout_s is None:
                return self.inbox.get_nowait()
            message = self.inbox.get(timeout=timeout_s)
        except queue.Empty:
            if timeout_s is None:
                return _NOTHING
            message = None
        if message is None:
            self.stop()
        return message

    def stop(self) -> None:
        """End the helper (asked, then killed after a second) and reap it."""
        if self.pid is None:
            return
        try:
            self.conn.send(("exit",))
        except OSError:
            pass
        deadline = time.monotonic() + 1.0
        while time.monotonic() < deadline:
            if os.waitpid(self.pid, os.WNOHANG)[0]:
                break
            time.sleep(0.01)
        else:
            try:
                os.kill(self.pid, 9)
            except ProcessLookupError:
                pass
            os.waitpid(self.pid, 0)
        self.conn.close()
        self.alive, self.pid = False, None


_NOTHING = object()


def _helper_main(conn: Connection, jobs: Sequence[FigureJob], pdf: bool = True) -> None:
    """The helper's life: its figures, then (``pdf``) WeasyPrint's import, then the PDF it
    is sent. Any failure ends it quietly (this process does the work and reports the
    error); ``os._exit``: no exit handler of the parent's copy runs here (they would stop
    the parent's worker processes)."""
    code = 0
    try:
        for key, _, draw in jobs:
            conn.send(("png", key, plots.to_png(draw())))
        if not pdf:
            return
        import weasyprint  # noqa: F401  (imported while the parent draws its figures)

        while True:
            message = conn.recv()
            if message[0] == "images":  # not expected: a page laid out ahead asks for them
                continue
            if message[0] == "layout":
                conn.send(("pdf-written",) if _write_ahead(conn, *message[1:])
                          else ("pdf-failed",))
                continue
            if message[0] != "pdf":
                break
            _, html, path, chosen_by = message
            try:
                write_pdf(html, Path(path), chosen_by)
                conn.send(("pdf-written",))
            except Exception:
                conn.send(("pdf-failed",))
    except BaseException:
        code = 1
    finally:
        os._exit(code)


def _write_ahead(conn: Connection, html: str, sizes: Sequence[tuple[str, tuple[int, int]]],
                 path: str, chosen_by: str | None) -> bool:
    """In the helper: lay out and write the PDF of ``html`` (figure ``i`` at ``src``
    ``PLACEHOLDER_SRC<i>``, of ``sizes[i]``) while the parent draws, then say "ready" and
    fill in the figures it sends (``("images", {key: png})``); whether the PDF was
    written. An "exit" from the parent ends the helper."""
    import base64

    placeholders = {}
    for i, (key, size) in enumerate(sizes):
        placeholders[key] = pdf_images.placeholder_png(tuple(size), key)
        data = base64.b64encode(placeholders[key]).decode("ascii")
        html = html.replace(f'src="{PLACEHOLDER_SRC}{i}"', f'src="data:image/png;base64,{data}"')

    def wait_images() -> dict[str, bytes] | None:
        conn.send(("ready",))
        message = conn.recv()
        if message[0] == "exit":
            raise SystemExit(0)
        return message[1] if message[0] == "images" else None

    try:
        write_pdf_ahead(html, placeholders, Path(path), wait_images, chosen_by)
    except Exception:
        return False
    return True
