"""The report's PNG figures into the PDF as they are, and the PDF laid out before they exist.

WeasyPrint decodes every PNG of a page and encodes it again for the PDF (zlib's default
level), ~0.05 s of CPU per figure. An 8-bit RGB PNG without interlacing already holds what
a PDF image stream with ``/FlateDecode`` and PNG predictors takes (PDF 32000-1, 7.4.4.4:
``/Predictor 15`` says "PNG rows, each with its own filter byte"; img2pdf embeds PNGs the
same way), so :func:`pass_pngs_through` hands WeasyPrint the PNG's own IDAT data: the
same pixels, lossless, without the second encoding.

:func:`write_pdf_ahead` lays the page out and writes the whole PDF with *placeholders*
of the figures (white PNGs of the same pixel size, so the page's boxes and page breaks
are the same), and fills the real figures' pixels into the image streams at the very
end (WeasyPrint's ``finisher`` hook, called after the PDF's objects are made and before
they are serialised). The report's PDF helper does that while the figures are still
being drawn (:mod:`mcatune.report.render`): what is left after the last figure is
writing the file.

Both rely on two internals of WeasyPrint's ``RasterImage`` (``_get_png_data`` and
``get_x_object``, WeasyPrint 60-70): :func:`supported` checks they are there; without
them the PDF is rendered the ordinary way (the same document, slower).
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
PLACEHOLDER_KEY = "mcatune-placeholder"
"""The PNG text chunk that makes each placeholder unique (WeasyPrint merges equal images)."""


class AheadFailed(Exception):
    """The real figures do not fit the placeholders the PDF was laid out with (or never
    came): the PDF has to be rendered again from the final HTML."""


def supported() -> bool:
    """Whether this WeasyPrint has the internals :func:`pass_pngs_through` and
    :func:`write_pdf_ahead` use."""
    try:
        from weasyprint.images import RasterImage
    except Exception:
        return False
    return callable(getattr(RasterImage, "_get_png_data", None)) and callable(
        getattr(RasterImage, "get_x_object", None))


def png_idat(png: bytes) -> tuple[int, int, bytes] | None:
    """(width, height, the IDAT data joined) of an 8-bit RGB PNG without interlacing, the
    data a PDF ``/FlateDecode`` image stream with ``/Predictor 15 /Colors 3`` takes as it is;
    None for any other PNG (palette, alpha, 16 bit, interlaced) or bytes that are not one."""
    if not png.startswith(PNG_SIGNATURE):
        return None
    pos, size = len(PNG_SIGNATURE), None
    chunks: list[bytes] = []
    while pos + 8 <= len(png):
        length, kind = struct.unpack(">I4s", png[pos:pos + 8])
        body = png[pos + 8:pos + 8 + length]
        if len(body) != length:
            return None
        if kind == b"IHDR":
            width, height, depth, color, _, _, interlace = struct.unpack(">IIBBBBB", body)
            if depth != 8 or color != 2 or interlace != 0:
                return None
            size = (width, height)
        elif kind == b"IDAT":
            chunks.append(body)
        elif kind == b"IEND":
            break
        pos += 12 + length
    if size is None or not chunks:
        return None
    return size[0], size[1], b"".join(chunks)


def placeholder_png(size_px: tuple[int, int], key: str) -> bytes:
    """A PNG header of an 8-bit RGB image of ``size_px`` (width, height), unique per
    ``key`` (a text chunk), whose data hold one white row only: WeasyPrint reads just its
    header (the size, for the layout) on the way of :func:`write_pdf_ahead`, which puts
    the figure's pixels in its place (a whole white image would cost ~17 ms to encode)."""
    w, h = size_px

    def chunk(kind: bytes, body: bytes) -> bytes:
        return (struct.pack(">I", len(body)) + kind + body
                + struct.pack(">I", zlib.crc32(kind + body)))

    return (PNG_SIGNATURE + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
            + chunk(b"tEXt", PLACEHOLDER_KEY.encode() + b"\0" + key.encode("utf-8"))
            + chunk(b"IDAT", zlib.compress(b"\0" + b"\xff" * (3 * w)))
            + chunk(b"IEND", b""))


def _raster_images(cache: Mapping[Any, Any]) -> list[Any]:
    from weasyprint.images import RasterImage

    return [v for v in cache.values() if isinstance(v, RasterImage)]


def _source(image: Any) -> bytes | None:
    """The bytes an image was loaded from (kept as they are for a PNG WeasyPrint does not
    convert), or None."""
    data = getattr(getattr(image, "image_data", None), "data", None)
    return data if isinstance(data, bytes) else None


def pass_pngs_through(cache: Mapping[Any, Any]) -> int:
    """Make every RGB PNG image of a rendered document's ``cache`` (the dict given to
    WeasyPrint's ``render(cache=...)``) write its own IDAT data into the PDF instead of
    a second encoding of its pixels; the number of images changed."""
    n = 0
    for image in _raster_images(cache):
        source = _source(image)
        parsed = png_idat(source) if source is not None else None
        if (parsed is None or getattr(image, "format", None) != "PNG"
                or getattr(image, "mode", None) != "RGB"
                or (parsed[0], parsed[1]) != (image.width, image.height)):
            continue
        image._get_png_data = lambda _pillow_image, data=parsed[2]: data
        n += 1
    return n


def render(html: str, base_url: Path) -> tuple[Any, dict[Any, Any]]:
    """WeasyPrint's laid-out document of ``html`` and its image cache."""
    import weasyprint

    cache: dict[Any, Any] = {}
    document = weasyprint.HTML(string=html, base_url=str(base_url)).render(cache=cache)
    return document, cache


def write_pdf_ahead(document: Any, cache: Mapping[Any, Any], placeholders: Mapping[str, bytes],
                    target: Path, wait_images: Callable[[], Mapping[str, bytes] | None]
                    ) -> None:
    """Write the laid-out ``document`` (of an HTML whose figures are ``placeholders``,
    {key: placeholder PNG}) to ``target`` with each placeholder's pixels replaced by the
    figure ``wait_images()`` returns for its key, called once the rest of the PDF is made.
    :class:`AheadFailed` when a figure is missing or not an RGB PNG of its placeholder's
    size, or when ``wait_images`` returns None (nothing of ``target`` is left to keep:
    the caller writes it to a temporary name)."""
    if not supported():
        raise AheadFailed("this WeasyPrint has no RasterImage._get_png_data/get_x_object")
    by_bytes = {png: key for key, png in placeholders.items()}
    found: dict[str, Any] = {}
    for image in _raster_images(cache):
        key = by_bytes.get(_source(image) or b"")
        if key is not None and getattr(image, "mode", None) == "RGB":
            found[key] = image
    if set(found) != set(placeholders):
        raise AheadFailed(f"placeholders not found: {sorted(set(placeholders) - set(found))}")
    streams: dict[str, tuple[Any, float]] = {}
    for key, image in found.items():
        image._get_png_data = lambda _pillow_image: b""  # its pixels come at the end
        original = image.get_x_object

        def get_x_object(interpolate: bool, dpi_ratio: float, key: str = key,
                         original: Callable[..., Any] = original) -> Any:
            stream = original(interpolate, dpi_ratio)
            streams[key] = (stream, dpi_ratio)
            return stream

        image.get_x_object = get_x_object

    def finisher(_document: Any, _pdf: Any) -> None:
        images = wait_images()
        if images is None:
            raise AheadFailed("the figures did not come")
        for key, (stream, dpi_ratio) in streams.items():
            parsed = png_idat(images.get(key, b""))
            image = found[key]
            if dpi_ratio != 1 or parsed is None or (parsed[0], parsed[1]) != (
                    image.width, image.height):
                raise AheadFailed(f"figure {key} does not fit its placeholder")
            stream.stream = [parsed[2]]

    document.write_pdf(str(target), finisher=finisher)

