"""The one way the project writes a file: whole, or not at all.

:func:`write_whole` writes text, bytes, or what a writer function puts in a path (a
figure's ``savefig``, WeasyPrint's ``write_pdf``, pandas' ``to_csv``) to a temporary name
in the target's folder, on disk (fsync), then renames it into place. A full disk, a file
size limit or a crash therefore leave the previous file as it was (or no file), never a
truncated one, and no temporary file stays behind. A failed write is one
:class:`WriteError` that names the file (and the option or config key that chose its
folder, when the caller knows it).

It lives in the base layer so that every layer (signals' trace exports up to delivery's)
writes through it; :mod:`mcatune.tuning.durable` builds the record's JSON writes on it.
"""

from __future__ import annotations

import errno as errno_lib
import itertools
import os
import re
from collections.abc import Callable
from pathlib import Path

from mcatune.errors import McatuneError

_counter = itertools.count()
_NAME_MAX = 255
"""Bytes in one file name on the file systems we write to (ext4, xfs, tmpfs, btrfs)."""


class WriteError(McatuneError, OSError):
    """A file could not be written (disk full, file size limit, no permission...): the
    message names the file, the reason and, when known, what chose its folder. An
    :class:`OSError` too (``errno``, ``filename``), so code that handles those still
    does."""

    def __init__(self, path: Path, cause: OSError, chosen_by: str | None = None) -> None:
        reason = cause.strerror or str(cause) or type(cause).__name__
        super().__init__(cause.errno, reason, str(path))
        self.path = Path(path)
        self.reason = reason
        self.chosen_by = chosen_by

    def __str__(self) -> str:
        where = f" (folder chosen by {self.chosen_by})" if self.chosen_by else ""
        return f"cannot write {self.path}{where}: {self.reason}"

    def __reduce__(self):  # picklable across processes (an OSError's args differ)
        return (_rebuild, (self.path, self.errno, self.reason, self.chosen_by))


def _rebuild(path: Path, code: int | None, reason: str, chosen_by: str | None) -> WriteError:
    return WriteError(path, OSError(code, reason), chosen_by)


def temporary_name(path: Path, keep_suffix: bool = False) -> Path:
    """Where :func:`write_whole` writes ``path`` first: ``.<name>.<pid>-<n>.tmp`` in the
    same folder (hidden, unique per process and call, within the 255-byte name limit when
    ``path``'s name is: a long name is shortened). ``keep_suffix``: ``path``'s suffix
    after that, for writers that choose a format by it (a figure, a Parquet trace)."""
    tag = f".{os.getpid()}-{next(_counter)}.tmp"
    suffix = path.suffix if keep_suffix and len(path.suffix) <= 16 else ""
    name = path.name if not suffix else path.stem
    while name and len(f".{name}{tag}{suffix}".encode()) > _NAME_MAX:
        name = name[:-1]
    return path.with_name(f".{name}{tag}{suffix}")


_TEMPORARY = re.compile(r"^\..*\.(\d+(-\d+)?\.tmp(\.[^.]{1,16})?|part)$")


def is_temporary(name: str) -> bool:
    """Whether a file name is a write cut short: :func:`temporary_name`'s, or the older
    ``.<name>.<pid>.tmp`` / ``.part`` (a killed process leaves one; its target is intact)."""
    return bool(_TEMPORARY.match(name))


def write_whole(path: str | Path, data: str | bytes | Callable[[Path], object], *,
                chosen_by: str | None = None, encoding: str = "utf-8",
                keep_suffix: bool = False) -> Path:
    """Replace ``path`` with ``data`` whole: text (``encoding``), bytes, or a function that
    writes the file it is given (``keep_suffix``: one that picks the format by the
    suffix). Written to :func:`temporary_name`, fsynced, renamed.

    Any :class:`OSError` on the way (``ENOSPC``, ``EFBIG``, ``EACCES``, ``EROFS``, a
    folder that is missing or a file) is a :class:`WriteError` naming ``path`` and
    ``chosen_by`` (e.g. ``"--out"``, ``"[run] output_dir"``); the previous file is
    untouched and the temporary one removed. Returns ``path``."""
    path = Path(path)
    tmp = temporary_name(path, keep_suffix)
    try:
        if callable(data):
            data(tmp)
            with open(tmp, "rb+") as fh:
                os.fsync(fh.fileno())
        else:
            blob = data.encode(encoding) if isinstance(data, str) else bytes(data)
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
            with open(fd, "wb") as fh:
                fh.write(blob)
                fh.flush()
                os.fsync(fh.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        if isinstance(exc, WriteError):
            raise
        if exc.errno == errno_lib.ENOENT and not path.parent.is_dir():
            exc = OSError(exc.errno, f"folder {path.parent} does not exist")
        raise WriteError(path, exc, chosen_by) from exc
    finally:
        try:
            tmp.unlink(missing_ok=True)
        except OSError:  # the folder went away or is not ours: nothing of ours is left
            pass
    return path
