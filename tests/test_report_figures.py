"""The report's figures: downsampled for display without losing an extreme, drawn as PNG,
on two cores through a forked helper that gives the same files as drawing them here (and
whose failure costs time, not the report), angles in deg, no label over another."""

from __future__ import annotations

import io
import math
import os
from functools import partial
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from mcatune.conventions import MOTION, POSE, G
from mcatune.frequency.omct_catalog import OMCT_TESTS
from mcatune.frequency.omct_report import display_gain
from mcatune.report import plots, render
from mcatune.report.pages import page_html


def test_m4_keeps_every_extreme_in_time_order():
    """Invariants of the display downsampling, against the raw signal itself: the whole
    signal's min and max (value and time), the first and last sample, time order, and
    every raw sample lies between the smallest and the largest kept sample within one
    bin width of it (its own bin's min and max are kept)."""
    rng = np.random.default_rng(7)
    n = 100_003
    t = np.linspace(0.0, 10.0, n)
    y = np.sin(t) + 0.05 * rng.standard_normal(n)
    y[12_345], y[54_321] = 7.0, -5.0
    max_points = 1000
    te, ye = plots.envelope(t, y, max_points=max_points)
    assert len(te) <= max_points
    assert np.all(np.diff(te) > 0)
    assert ye.max() == y.max() == 7.0 and ye.min() == y.min() == -5.0
    assert te[np.argmax(ye)] == t[12_345] and te[np.argmin(ye)] == t[54_321]
    assert te[0] == t[0] and te[-1] == t[-1] and ye[0] == y[0] and ye[-1] == y[-1]
    idx = np.searchsorted(t, te)
    assert np.array_equal(t[idx], te) and np.array_equal(y[idx], ye)  # raw samples only
    width = math.ceil(n / (max_points // 4))  # samples per bin
    lo = np.searchsorted(idx, np.arange(n) - width, side="left")
    hi = np.searchsorted(idx, np.arange(n) + width, side="right")
    for i in range(0, n, 97):  # every 97th raw sample (all of them: 100k windows)
        window = ye[lo[i]:hi[i]]
        assert window.min() <= y[i] <= window.max()
    short = np.arange(5.0)
    assert plots.envelope(short, short)[0] is short


def test_m4_keeps_the_non_finite_samples():
    t = np.arange(20_000) * 0.01
    y = np.cos(t)
    y[777] = np.nan
    te, ye = plots.envelope(t, y, max_points=400)
    assert np.isnan(ye).sum() == 1 and te[np.isnan(ye)][0] == t[777]


def _figure(k: int):
    fig = plots.new_figure(2.0)
    ax = fig.subplots()
    ax.plot(np.arange(10), np.arange(10) ** (1 + k % 3))
    ax.set_title(f"figure {k}")
    return fig


def test_png_is_opaque_rgb_at_the_report_dpi():
    png = plots.to_png(_figure(0))
    with Image.open(io.BytesIO(png)) as im:
        assert im.mode == "RGB"  # no alpha: WeasyPrint would split it into a second image
        assert im.size == (round(plots.WIDTH_IN * plots.DPI), round(2.0 * plots.DPI))
    img = plots.png_img(png, 'a "quoted" <caption>')
    assert img.startswith('<img src="data:image/png;base64,') and "&quot;quoted&quot;" in img
    assert f'width="{round(96 * plots.WIDTH_IN)}"' in img


def test_split_balances_the_work_and_covers_every_figure():
    keys = ["parameters", "signals", "convergence", "pose", "actuators", "workspace",
            *(f"omct:{i}" for i in range(5))]
    mine, theirs = render.split(keys)
    assert sorted(mine + theirs) == list(range(len(keys)))
    cost = [render._cost(k) for k in keys]
    load_mine = sum(cost[i] for i in mine)
    load_theirs = sum(cost[i] for i in theirs) + render.WEASYPRINT_COST
    assert abs(load_mine - load_theirs) <= max(cost)


def _jobs(n: int, kill_in_helper_at: int | None = None) -> list[render.FigureJob]:
    parent = os.getpid()

    def draw(k: int):
        if k == kill_in_helper_at and os.getpid() != parent:
            os._exit(3)  # the helper dies, as a crash would end it
        return _figure(k)

    return [(f"f{k}", f"caption {k}", partial(draw, k)) for k in range(n)]


def _page(images: dict[str, str]) -> str:
    return page_html("figures", "test", "".join(f"<figure>{v}</figure>"
                                                for v in images.values()))


@pytest.mark.slow
@pytest.mark.skipif(not render.can_fork(), reason="no fork here")
@pytest.mark.parametrize("kill_at", [None, 0, 1])
def test_the_helper_gives_the_same_files_and_its_death_costs_nothing(tmp_path, kill_at):
    """The forked helper's HTML is byte for byte the serial one (the same PNGs), and its PDF
    has the same pages; a helper that dies before or after sending a figure leaves the
    work to this process, with the same result and no process left behind."""
    lines: list[str] = []
    children_before = _children()
    serial, forked = tmp_path / "serial", tmp_path / "forked"
    serial.mkdir()
    forked.mkdir()
    n = 8
    render.render_report_files(_jobs(n), _page, serial / "r.html", serial / "r.pdf",
                               parallel=False)
    kill = None if kill_at is None else render.split([f"f{k}" for k in range(n)])[1][kill_at]
    render.render_report_files(_jobs(n, kill), _page, forked / "r.html", forked / "r.pdf",
                               progress=lines.append)
    assert (forked / "r.html").read_bytes() == (serial / "r.html").read_bytes()
    assert _pages(forked / "r.pdf") == _pages(serial / "r.pdf") >= 1
    assert lines == [f"report: figures {k}/{n}" for k in range(1, n + 1)] + ["report: PDF"]
    assert sorted(p.name for p in forked.iterdir()) == ["r.html", "r.pdf"]  # no temporary
    # no process of the report's left behind, zombies included (a test process may hold
    # other children: the workers that earlier tests of this process started ahead)
    assert _children() <= children_before


@pytest.mark.slow
@pytest.mark.skipif(not render.can_fork(), reason="no fork here")
@pytest.mark.parametrize("kill_pdf_helper", [False, True])
def test_a_pdf_helper_started_ahead_gives_the_same_files(tmp_path, kill_pdf_helper):
    """With the PDF helper forked ahead (it imports WeasyPrint while the data are being
    collected) the figures' helper only draws: the HTML is byte for byte the serial one,
    the PDF has its pages, a PDF helper that died leaves the PDF to this process, and no
    process is left; one the block did not use is stopped at its end."""
    children_before = _children()
    serial, ahead = tmp_path / "serial", tmp_path / "ahead"
    serial.mkdir()
    ahead.mkdir()
    n = 6
    render.render_report_files(_jobs(n), _page, serial / "r.html", serial / "r.pdf",
                               parallel=False)
    with render.pdf_helper_ahead():
        assert len(render._AHEAD) == 1
        if kill_pdf_helper:
            os.kill(render._AHEAD[0].pid, 9)
        render.render_report_files(_jobs(n), _page, ahead / "r.html", ahead / "r.pdf")
        assert not render._AHEAD  # taken by the report
    assert (ahead / "r.html").read_bytes() == (serial / "r.html").read_bytes()
    assert _pages(ahead / "r.pdf") == _pages(serial / "r.pdf") >= 1
    assert sorted(p.name for p in ahead.iterdir()) == ["r.html", "r.pdf"]
    with render.pdf_helper_ahead():
        unused = render._AHEAD[0].pid
        assert unused in _children()
    assert not render._AHEAD and unused not in _children()
    assert _children() <= children_before


def pdf_images(pdf: bytes) -> list[bytes]:
    """The RGB images of a PDF, each as a PNG made of its stream (the PDF's
    ``/FlateDecode`` data with PNG predictors are a PNG's IDAT data: PDF 32000-1 7.4.4.4),
    for Pillow to decode independently of the writer."""
    import re
    import struct
    import zlib

    def chunk(kind: bytes, body: bytes) -> bytes:
        return (struct.pack(">I", len(body)) + kind + body
                + struct.pack(">I", zlib.crc32(kind + body)))

    out = []
    for m in re.finditer(rb"/Subtype\s*/Image", pdf):
        start = pdf.rfind(b" obj", 0, m.start())
        at = pdf.index(b"stream", m.end())
        head = pdf[start:at]
        assert b"/DeviceRGB" in head and b"/Predictor 15" in head
        w, h, n = (int(re.search(rb"/" + k + rb"\s+(\d+)", head)[1])
                   for k in (b"Width", b"Height", b"Length"))
        at += 7 if pdf[at + 6:at + 7] == b"\n" else 8  # "stream" and its end of line
        header = struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0)  # 8-bit RGB, not interlaced
        out.append(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header)
                   + chunk(b"IDAT", pdf[at:at + n]) + chunk(b"IEND", b""))
    return out


def _pixels(png: bytes) -> bytes:
    with Image.open(io.BytesIO(png)) as im:
        return im.convert("RGB").tobytes()


def test_the_pngs_go_into_the_pdf_as_they_are(tmp_path):
    """WeasyPrint writes the figures' own IDAT data (no second encoding): the PDF's
    images decode to the figures' pixels, and the PDF has the pages of WeasyPrint's own
    rendering."""
    import weasyprint

    from mcatune.report import pdf_images as pi
    from mcatune.report.pages import write_pdf

    pngs = [plots.to_png(_figure(k)) for k in range(3)]
    assert all(pi.png_idat(p) is not None for p in pngs)
    html = _page({f"f{k}": plots.png_img(p, f"f{k}") for k, p in enumerate(pngs)})
    write_pdf(html, tmp_path / "ours.pdf")
    weasyprint.HTML(string=html).write_pdf(tmp_path / "theirs.pdf")
    ours = pdf_images((tmp_path / "ours.pdf").read_bytes())
    assert sorted(map(_pixels, ours)) == sorted(map(_pixels, pngs))
    assert [pi.png_idat(p)[2] for p in ours] == [pi.png_idat(p)[2] for p in pngs]
    assert _pages(tmp_path / "ours.pdf") == _pages(tmp_path / "theirs.pdf") >= 1
    # not an RGB PNG: left to WeasyPrint
    buf = io.BytesIO()
    Image.new("RGBA", (4, 3)).save(buf, format="PNG")
    assert pi.png_idat(buf.getvalue()) is None and pi.png_idat(b"GIF89a") is None


def test_a_pdf_laid_out_ahead_gets_the_figures_or_nothing(tmp_path):
    """Laid out with placeholders of the figures' sizes and written with their pixels at
    the end, the PDF holds the figures; figures of another size are refused and leave
    no file (the report then renders the final page again)."""
    from mcatune.report import pdf_images as pi
    from mcatune.report.pages import write_pdf_ahead

    pngs = {f"f{k}": plots.to_png(_figure(k)) for k in range(3)}
    sizes = {k: Image.open(io.BytesIO(p)).size for k, p in pngs.items()}
    holders = {k: pi.placeholder_png(sizes[k], k) for k in pngs}
    html = _page({k: plots.png_img(p, k) for k, p in holders.items()})
    write_pdf_ahead(html, holders, tmp_path / "a.pdf", lambda: pngs)
    assert sorted(map(_pixels, pdf_images((tmp_path / "a.pdf").read_bytes()))) == sorted(
        map(_pixels, pngs.values()))
    wrong = {**pngs, "f1": plots.to_png(plots.new_figure(2.5))}
    with pytest.raises(pi.AheadFailed):
        write_pdf_ahead(html, holders, tmp_path / "b.pdf", lambda: wrong)
    with pytest.raises(pi.AheadFailed):
        write_pdf_ahead(html, holders, tmp_path / "c.pdf", lambda: None)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.pdf"]


@pytest.mark.slow
@pytest.mark.skipif(not render.can_fork(), reason="no fork here")
def test_a_figure_that_misstates_its_size_still_gets_its_pixels_into_the_pdf(tmp_path):
    """A figure drawn at another size than it announced: the PDF laid out ahead does not
    fit it, and the helper renders the final page again: the same HTML as a serial
    build, the PDF's images the figures' pixels."""
    def misstated():
        fig = plots.new_figure(2.0)
        fig.set_size_inches(plots.WIDTH_IN, 2.6)
        fig.subplots().plot([0, 1], [1, 0])
        return fig

    jobs = [*_jobs(3), ("odd", "caption", misstated)]
    serial, ahead = tmp_path / "serial", tmp_path / "ahead"
    serial.mkdir()
    ahead.mkdir()
    render.render_report_files(jobs, _page, serial / "r.html", serial / "r.pdf",
                               parallel=False)
    with render.pdf_helper_ahead():
        render.render_report_files(jobs, _page, ahead / "r.html", ahead / "r.pdf")
    assert (ahead / "r.html").read_bytes() == (serial / "r.html").read_bytes()
    html = (serial / "r.html").read_text()
    import base64
    import re

    figures = [base64.b64decode(m) for m in re.findall(r'base64,([^"]+)"', html)]
    assert sorted(map(_pixels, pdf_images((ahead / "r.pdf").read_bytes()))) == sorted(
        map(_pixels, figures))


def test_minor_ticks_drawn_as_marks_are_the_same_pixels():
    """A log axis's minor ticks drawn as one line of tick markers
    (:func:`mcatune.report.omct_plots.minor_ticks_as_marks`) give the PNG the Tick
    objects give, pixel for pixel, and leave no minor Tick to draw."""
    from mcatune.report.omct_plots import minor_ticks_as_marks

    def draw(marks: bool) -> bytes:
        fig = plots.new_figure(2.0)
        ax = fig.subplots()
        w = np.logspace(-1.3, 1.5, 50)
        ax.plot(w, 1 / (1 + w), color="0.5")
        ax.set_xscale("log")
        ax.set_xlim(w[0], w[-1])
        if marks:
            minor_ticks_as_marks(ax)
            assert ax.xaxis.get_minorticklocs().size == 0
        return plots.to_png(fig)

    ticks, marks = (np.asarray(Image.open(io.BytesIO(draw(m)))) for m in (False, True))
    assert ticks.shape == marks.shape
    assert np.array_equal(ticks, marks)


def _children() -> set[int]:
    """This process's child processes, live or zombie (Linux /proc: every process's stat
    names its parent)."""
    me, out = os.getpid(), set()
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == me:
            out.add(int(stat.parent.name))
    return out


def _pages(pdf: Path) -> int:
    """The page count of a PDF (its /Pages /Count, object streams inflated)."""
    import re
    import zlib

    data = pdf.read_bytes()
    parts = [data]
    for m in re.finditer(rb"stream\r?\n", data):
        try:
            parts.append(zlib.decompressobj().decompress(data[m.end():]))
        except zlib.error:
            pass
    counts = re.findall(rb"/Type\s*/Pages\b[^>]*?/Count\s+(\d+)", b"\n".join(parts))
    return int(counts[0]) if counts else 0


def test_cross_coupling_gains_are_shown_in_deg():
    """(m/s^2)/rad shown as (m/s^2)/deg: the number is the SI gain times pi/180; a
    rad/(m/s^2) gain times 180/pi; same-kind tests unchanged."""
    by_id = {t.id: t for t in OMCT_TESTS}
    for test in OMCT_TESTS:
        factor, unit = display_gain(test)
        assert "rad" not in unit
        if test.input_kind == test.output_kind:
            assert factor == 1.0 and unit == "1"
        elif test.input_kind == "angle":  # force per angle: per deg is smaller
            assert factor == pytest.approx(np.pi / 180) and unit == "(m/s^2)/(deg)"
        else:
            assert factor == pytest.approx(180 / np.pi) and unit == "(deg)/(m/s^2)"
    assert display_gain(by_id["pitch_to_surge"])[0] * 180 / np.pi == pytest.approx(1.0)


def _texts(fig):
    """(owner, bbox) of every visible text of ``fig``: tick labels, axis labels, titles
    (owner: its axes), legends and the suptitle (owner: the figure)."""
    out = []
    renderer = fig.canvas.get_renderer()
    for ax in fig.axes:
        if not ax.get_visible():
            continue
        drawn = [t.label1 for axis in (ax.xaxis, ax.yaxis)
                 for t in axis._update_ticks()]  # the ticks inside the view, drawn
        texts = [*drawn, ax.xaxis.label,
                 ax.yaxis.label, ax.title, ax._left_title, ax._right_title,
                 ax.xaxis.get_offset_text(), ax.yaxis.get_offset_text()]
        out += [(ax, t.get_window_extent(renderer)) for t in texts
                if t.get_visible() and t.get_text()]
    for leg in fig.legends:
        out.append((fig, leg.get_window_extent(renderer)))
    if fig._suptitle is not None and fig._suptitle.get_text():
        out.append((fig, fig._suptitle.get_window_extent(renderer)))
    return out


def assert_no_overlap(fig) -> None:
    """No text of one axes (or of the figure) on a text of another, and every text inside
    the figure."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig).draw()
    texts = _texts(fig)
    w, h = fig.bbox.width, fig.bbox.height
    for _, b in texts:
        assert b.x0 >= -1 and b.y0 >= -1 and b.x1 <= w + 1 and b.y1 <= h + 1, b
    for i, (oi, bi) in enumerate(texts):
        for oj, bj in texts[i + 1:]:
            if oi is not oj:
                assert not bi.overlaps(bj) or _touch(bi, bj), (bi, bj)


def _touch(a, b, tol_px: float = 1.0) -> bool:
    """Overlapping by at most ``tol_px`` (anti-aliased edges)."""
    return (min(a.x1, b.x1) - max(a.x0, b.x0) <= tol_px
            or min(a.y1, b.y1) - max(a.y0, b.y0) <= tol_px)


@pytest.mark.parametrize("scale", [1e-3, 1.0, 250.0])
def test_time_plots_keep_their_labels_apart(scale):
    """The twelve-panel time plots at small, unit and large signal values (tick labels of
    every width): no label of a panel on its neighbour's, none outside the figure."""
    t = np.arange(0.0, 60.0, 0.01)
    motion = np.stack([scale * np.sin((k + 1) * 0.2 * t) for k in range(6)], axis=1)
    motion[:, 2] += G
    felt = 0.6 * motion
    assert_no_overlap(plots.signals_figure(t, motion, felt, 0.9 * motion))
    pose = np.stack([scale * 0.01 * np.sin((k + 1) * 0.1 * t) for k in range(len(POSE))],
                    axis=1)
    assert_no_overlap(plots.pose_figure(t, (pose, 0.5 * pose), (pose, 0.5 * pose)))
    assert len(MOTION) == 6


@pytest.mark.parametrize("scale", [1e-3, 1.0, 250.0])
def test_actuator_convergence_and_workspace_plots_keep_their_labels_apart(scale):
    """The figures placed by ``grid_layout`` besides the time plots (actuator lengths, the
    convergence, the workspace use) at small, unit and large values: no label of a panel
    on its neighbour's, none outside the figure."""
    import pandas as pd

    t = np.arange(0.0, 60.0, 0.01)
    lengths = 1.0 + scale * 0.1 * np.stack([np.sin((k + 1) * 0.1 * t) for k in range(6)],
                                           axis=1)
    assert_no_overlap(plots.actuator_figure(t, (lengths, 0.5 + 0.5 * lengths),
                                            (1.0 - 0.2 * scale, 1.0 + 0.2 * scale), 0.9,
                                            (0.0, 12.5 * scale)))
    n = np.arange(40)
    ev = pd.DataFrame({"fitness": 1.0 + scale * (1 + np.cos(n)) / (1 + n),
                       "wall_time_s": np.full(40, 0.01 * scale)})
    ev["best_fitness"] = ev["fitness"].cummin()
    assert_no_overlap(plots.convergence_figure([("ga", ev, 0.4 * scale),
                                                ("cmaes", ev * 1.01, 0.5 * scale)],
                                               1.0 + 2 * scale))
    index = [f"actuator {i + 1}" for i in range(6)]
    ws = pd.DataFrame({"stroke_fraction": scale * np.linspace(0.2, 0.9, 6),
                       "limit_time_s": scale * np.linspace(0.0, 3.0, 6)}, index=index)
    assert_no_overlap(plots.workspace_figure(ws, 0.8 * ws))
