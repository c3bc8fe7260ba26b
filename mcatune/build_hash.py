"""Where the project's FMUs live and whether one is up to date, without the exporter.

A command that runs the project's FMUs (``mcatune tune``, ``demo``, ``simulate``...) asks
first whether each FMU it names is fresh. Answering must not import what building needs:
casadi and pymoca, and the exporter's modules with scipy.sparse, cost ~0.6 s on a quiet
2-core machine and 2 s under load (``python -X importtime``), against a few milliseconds
for hashing the Modelica library and the exporter's sources. So the build hash lives here,
in the base layer, with the tools' versions read from their installed metadata
(``importlib.metadata``); the exporter (:mod:`mcatune.builder.build`) uses this same hash
and these folders. It lives outside ``mcatune/builder/`` because every source file there
is part of the hash and importing any module there runs the package's ``__init__`` (the exporter).
Building when stale is :func:`mcatune.fmu.freshness.ensure_fmu`'s (a layer above the
exporter).
"""

from __future__ import annotations

import hashlib
import json
import os
import zipfile
from importlib import metadata
from pathlib import Path

PROJECT_ROOT = Path(__file__).resolve().parents[1]
"""The folder above the package: the source checkout when mcatune runs from one (from an
installed wheel, ``site-packages``' parent, where nothing may be written)."""
DEFAULT_MODELICA_DIR = Path(__file__).resolve().parent / "modelica"
FMU_DIR_VARIABLE = "MCATUNE_FMU_DIR"
BUILD_INFO = "resources/mcatune_build.json"
"""The member of a built FMU that records its build hash (``source_hash``)."""
_BUILDER = Path(__file__).resolve().parent / "builder"
EXPORTER_SOURCES = sorted(_BUILDER.glob("*.py")) + [_BUILDER / "fmi2_shell.c",
                                                    _BUILDER.parent / "conventions.py"]
"""The exporter's own files, and the conventions it writes into every FMU (the rest
inputs' starts, g): a change to any of them rebuilds every FMU."""
TOOLS = ("casadi", "pymoca")


def in_source_checkout(root: Path = PROJECT_ROOT) -> bool:
    """Whether ``root`` is a writable mcatune source checkout: its ``pyproject.toml`` names
    the project (an editable install runs from one too)."""
    try:
        text = (root / "pyproject.toml").read_text(encoding="utf-8")
    except OSError:
        return False
    return 'name = "mcatune"' in text and os.access(root, os.W_OK)


def default_fmu_dir() -> Path:
    """Where the project's FMUs are built: ``$MCATUNE_FMU_DIR`` if set; else the checkout's
    ``fmus/`` when running from a writable source checkout; else the user cache,
    ``$XDG_CACHE_HOME/mcatune/fmus`` (``~/.cache/mcatune/fmus`` without it), so an
    installed package never writes next to its own files (docs/install.md)."""
    given = os.environ.get(FMU_DIR_VARIABLE)
    if given:
        return Path(given).expanduser().resolve()
    if in_source_checkout(PROJECT_ROOT):
        return PROJECT_ROOT / "fmus"
    cache = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(cache).expanduser().resolve() / "mcatune" / "fmus"


DEFAULT_FMU_DIR = default_fmu_dir()
"""Read once, when the module is imported (set ``MCATUNE_FMU_DIR`` before that)."""


def mo_files(modelica_dir: Path) -> list[Path]:
    """All Modelica sources of the library folder, in a stable order."""
    return sorted(p for p in Path(modelica_dir).rglob("*.mo") if p.is_file())


def model_identifier(model: str) -> str:
    """``MCATune.ClassicalWashout`` -> ``ClassicalWashout``."""
    return model.split(".")[-1]


def tool_version(name: str) -> str:
    """The installed version of the exporter's tool ``name`` (its package metadata; the
    module's ``__version__`` where there is none, e.g. a copy on ``sys.path``)."""
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        import importlib

        return str(importlib.import_module(name).__version__)


def source_hash(model: str, modelica_dir: Path, options_tag: str | None = None) -> str:
    """Hash of everything a build depends on: the Modelica library, the exporter itself,
    the versions of the tools and, for a build other than the default, its options
    (``options_tag``: :meth:`mcatune.builder.build.BuildOptions.tag`)."""
    h = hashlib.sha256()
    h.update(model.encode())
    for path in mo_files(modelica_dir):
        h.update(str(path.relative_to(modelica_dir)).encode())
        h.update(path.read_bytes())
    for path in EXPORTER_SOURCES:
        h.update(path.name.encode())
        h.update(path.read_bytes())
    h.update(" ".join(f"{t}={tool_version(t)}" for t in TOOLS).encode())
    if options_tag is not None:
        h.update(options_tag.encode())
    return h.hexdigest()


def cached_hash(fmu: Path) -> str | None:
    """The build hash a built FMU recorded (None: not one of ours, or unreadable)."""
    try:
        with zipfile.ZipFile(fmu) as zf:
            return json.loads(zf.read(BUILD_INFO))["source_hash"]
    except (OSError, KeyError, ValueError, zipfile.BadZipFile):
        return None


def fmu_path(model: str, out_dir: Path | None = None) -> Path:
    """Where the FMU of ``model`` is built: ``<out_dir>/<LastName>.fmu``."""
    return Path(out_dir or DEFAULT_FMU_DIR) / f"{model_identifier(model)}.fmu"


def is_up_to_date(model: str, modelica_dir: Path | None = None, out_dir: Path | None = None,
                  options_tag: str | None = None) -> bool:
    """True when the FMU exists and was built from the current sources (default build,
    unless ``options_tag``)."""
    fmu = fmu_path(model, out_dir)
    return fmu.exists() and cached_hash(fmu) == source_hash(
        model, Path(modelica_dir or DEFAULT_MODELICA_DIR), options_tag)
