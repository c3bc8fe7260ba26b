"""A figure's size before it is drawn: the report's PDF is laid out with placeholders of
that size while the figures are still being drawn (:mod:`mcatune.report.pdf_images`).

Each figure function of the report says its size first (:func:`announce_size`;
:func:`mcatune.report.plots.new_figure` does it), so :func:`figure_size_px` can stop it
there, before any costly work.
"""

from __future__ import annotations

from collections.abc import Callable


class _SizeKnown(Exception):
    """Stops a figure function inside :func:`figure_size_px` once its size is known."""

    def __init__(self, size_in: tuple[float, float]) -> None:
        super().__init__()
        self.size_in = size_in


_PROBING: list[bool] = [False]


def announce_size(width_in: float, height_in: float) -> None:
    """A figure function's size, said before it draws anything (:func:`new_figure` does
    it): inside :func:`figure_size_px` the function stops here."""
    if _PROBING[0]:
        raise _SizeKnown((width_in, height_in))


def figure_size_px(draw: Callable[[], object], dpi: float) -> tuple[int, int] | None:
    """(width, height) in pixels of the PNG ``plots.to_png`` makes at ``dpi`` of the
    figure ``draw()`` returns, known before it is drawn: ``draw`` is called up to its
    :func:`announce_size` and stopped there. None when it announces no size (it was
    drawn, and the work is lost) or fails first."""
    _PROBING[0] = True
    try:
        draw()
    except _SizeKnown as known:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        # As the Agg canvas sizes it (7 x 4.6 in at 200 dpi: 1400 x 920 px; the product
        # 4.6 * 200 is 919.99...), from an empty figure of that size (~1 ms).
        canvas = FigureCanvasAgg(Figure(figsize=known.size_in, dpi=dpi))
        w_px, h_px = canvas.get_width_height(physical=True)
        return int(w_px), int(h_px)
    except Exception:
        return None
    finally:
        _PROBING[0] = False
    return None
