"""Export a parameter set for the simulator: JSON or CSV (names, values, units, declared
ranges, search bounds, descriptions), a Modelica model that extends the washout with the
values as modifiers, a washout FMU rebuilt by the exporter from that model (the values
are its parameters' start values, so the FMU run with no parameter set is the tuned
washout), or a run's whole tuned system as an SSP package (:mod:`mcatune.delivery.ssp`).

An existing output file is never replaced unless ``force``; a file is written whole
(a temporary name, then a rename) or not at all.
"""

from __future__ import annotations

import csv
import io
import json
import re
import shutil
import tempfile
import warnings
import zipfile
from pathlib import Path
from typing import Any

from mcatune.delivery.parameter_sets import ParameterSet, run_best_set
from mcatune.delivery.ssp import write_ssp
from mcatune.errors import ConfigError, ExportError, RunError
from mcatune.files import write_whole
from mcatune.runs.layout import EXPORT_DIR
from mcatune.version import __version__

FORMATS: dict[str, str] = {"json": ".json", "csv": ".csv", "modelica": ".mo", "fmu": ".fmu",
                           "ssp": ".ssp"}
"""Export format -> file suffix."""

CSV_COLUMNS = ("name", "value", "unit", "min", "max", "default", "free", "search_lower",
               "search_upper", "description")
BUILD_INFO = "resources/mcatune_build.json"


def class_name(pset: ParameterSet, model: str) -> str:
    """A Modelica identifier for the exported class: ``<Washout>_<label>``."""
    base = f"{model.rpartition('.')[2]}_{pset.label}"
    ident = re.sub(r"\W", "_", base)
    return ident if ident[:1].isalpha() else f"W_{ident}"


def washout_model_name(pset: ParameterSet) -> str:
    """The Modelica class of the set's washout FMU (its model description's modelName)."""
    import fmpy

    return fmpy.read_model_description(str(pset.washout_fmu)).modelName


def rows(pset: ParameterSet) -> list[dict[str, Any]]:
    """One row per tunable parameter: value, unit, declared range, default, whether the
    run searched it and within which bounds, description."""
    out = []
    for p in pset.parameters:
        lo, hi = pset.search_bounds.get(p.name, (None, None))
        out.append(dict(name=p.name, value=pset.values[p.name], unit=p.unit, min=p.lower,
                        max=p.upper, default=p.default, free=p.name in pset.free,
                        search_lower=lo, search_upper=hi, description=p.description))
    return out


def json_text(pset: ParameterSet, model: str) -> str:
    """The set as JSON (reads back with :func:`~mcatune.delivery.load_parameter_file`)."""
    data = {
        "exported_by": f"mcatune {__version__}",
        "washout_model": model,
        "washout_fmu": str(pset.washout_fmu),
        "source": pset.source,
        "label": pset.label,
        "optimizer": pset.optimizer,
        "fitness": pset.fitness,
        "units": "as declared by the washout FMU (SI; '1' = dimensionless)",
        "parameters": rows(pset),
    }
    return json.dumps(data, indent=2) + "\n"


def csv_text(pset: ParameterSet) -> str:
    """The set as CSV, one row per parameter (values written to round-trip exactly)."""
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=CSV_COLUMNS, lineterminator="\n")
    w.writeheader()
    for r in rows(pset):
        w.writerow({k: (repr(v) if isinstance(v, float) else ("" if v is None else v))
                    for k, v in r.items()})
    return buf.getvalue()


def _comment(text: str) -> str:
    return " ".join(text.split()).replace("*/", "* /")


def modelica_text(pset: ParameterSet, model: str, name: str) -> str:
    """A Modelica model ``name`` that extends ``model`` with every tunable value as a
    modifier (all of them, so it does not depend on the library's defaults)."""
    free = ", ".join(pset.free) if pset.free else "none (not a tuning run)"
    fit = f", fitness {pset.fitness:.6g}" if pset.fitness is not None else ""
    lines = [
        f'model {name} "{model} with the values of {_comment(pset.label)}{fit}"',
        f"  // Exported by mcatune {__version__} from {_comment(pset.source)}.",
        f"  // Free parameters of the run: {free}.",
        f"  // Units as declared by {model}; values are exact (shortest round-trip decimals).",
        f"  extends {model}(",
    ]
    params = list(pset.parameters)
    for i, p in enumerate(params):
        sep = "," if i < len(params) - 1 else ""
        unit = f"[{p.unit}] " if p.unit and p.unit != "1" else ""
        tag = "free; " if p.name in pset.free else ""
        default = "" if pset.values[p.name] != p.default else " (default)"
        lines.append(f"    {p.name} = {pset.values[p.name]!r}{sep}  "
                     f"// {tag}{unit}{_comment(p.description)}{default}")
    lines += ["  );", f"end {name};", ""]
    return "\n".join(lines)


def _check_out(out: Path, fmt: str, force: bool, made_here: bool = False) -> None:
    """Refuse an ``out`` of the wrong suffix, a folder, an existing file (unless ``force``)
    or one under a missing folder (the run's own export folder, ``made_here``, is made)."""
    if out.suffix != FORMATS[fmt]:
        raise ConfigError(f"--out {out}: a {fmt} export is written to a {FORMATS[fmt]} file")
    if out.is_dir():
        raise ConfigError(f"--out {out} is a directory; give a file name")
    if out.exists() and not force:
        raise RunError(f"{out} exists; choose another --out or add --force to replace it")
    if made_here and not out.parent.exists():
        out.parent.mkdir()
    if not out.parent.is_dir():
        raise ConfigError(f"--out {out}: directory {out.parent} does not exist")


def _build_info(fmu: Path) -> dict[str, Any]:
    try:
        with zipfile.ZipFile(fmu) as zf:
            return json.loads(zf.read(BUILD_INFO))
    except (OSError, KeyError, ValueError, zipfile.BadZipFile):
        return {}


def build_tuned_fmu(pset: ParameterSet, model: str, name: str, out: Path,
                    modelica_dir: Path | None = None) -> Path:
    """Rebuild the washout with the set's values as start values: the Modelica model of
    :func:`modelica_text`, next to a copy of the Modelica library, through
    :func:`mcatune.builder.build_fmu`; checked with ``fmpy.validation.validate_fmu``."""
    from fmpy.validation import validate_fmu

    # lazy: +0.5 s on import (casadi, pymoca): only to build an FMU
    from mcatune.builder import build_fmu
    from mcatune.builder.build import DEFAULT_MODELICA_DIR, source_hash  # lazy: as above

    lib = Path(modelica_dir or DEFAULT_MODELICA_DIR)
    info = _build_info(pset.washout_fmu)
    if info.get("model") != model:
        raise ExportError(f"{pset.washout_fmu.name} was not built by mcatune's exporter "
                          f"(model {model}); only our washouts can be rebuilt as an FMU "
                          "(export --format modelica or json instead)")
    if info.get("source_hash") != source_hash(model, lib):
        warnings.warn(f"{pset.washout_fmu.name} was built from other sources than {lib} "
                      "holds now; the exported FMU is built from the current ones and may "
                      "not reproduce the run's fitness", stacklevel=2)
    with tempfile.TemporaryDirectory(prefix="mcatune-export-") as tmp:
        tmp_lib = Path(tmp) / "modelica"
        shutil.copytree(lib, tmp_lib, ignore=shutil.ignore_patterns("*.md", "*.part"))
        (tmp_lib / f"{name}.mo").write_text(modelica_text(pset, model, name),
                                             encoding="utf-8")
        built = build_fmu(name, tmp_lib, Path(tmp) / "out", force=True)
        problems = validate_fmu(str(built))
        if problems:
            raise ExportError(f"the exported FMU fails fmpy's validation: {problems[0]}")
        write_whole(out, built.read_bytes(), chosen_by="--out")
    return out


def export_parameter_set(pset: ParameterSet, fmt: str, out: str | Path | None = None,
                         force: bool = False, name: str | None = None) -> Path:
    """Write ``pset`` as ``fmt`` (json, csv, modelica, fmu, ssp) to ``out``; returns the path.

    ``out``'s default: ``<run>/export/<Washout>_<label>.<suffix>`` for a run's set (beside
    its report), ``./<Washout>_<label>.<suffix>`` for a parameter file or the defaults.
    The Modelica class (and the FMU's model identifier) is ``name``, else ``out``'s stem
    when it is an identifier."""
    if fmt not in FORMATS:
        raise ConfigError(f"unknown export format {fmt!r} (use {', '.join(FORMATS)})")
    model = washout_model_name(pset)
    if name is not None and not re.fullmatch(r"[A-Za-z]\w*", name):
        raise ConfigError(f"--name {name!r}: not a Modelica identifier (letters, digits, _)")
    if name is None and out is not None and re.fullmatch(r"[A-Za-z]\w*", Path(out).stem):
        name = Path(out).stem
    name = name or class_name(pset, model)
    folder = Path(pset.run_dir) / EXPORT_DIR if pset.run_dir is not None else Path.cwd()
    path = Path(out) if out is not None else folder / f"{name}{FORMATS[fmt]}"
    _check_out(path, fmt, force, made_here=out is None)
    if fmt == "fmu":
        return build_tuned_fmu(pset, model, name, path)
    if fmt == "ssp":  # the tuned system: both FMUs, the wiring, the values (delivery/ssp.py)
        return write_ssp(pset, path)
    text = {"json": lambda: json_text(pset, model), "csv": lambda: csv_text(pset),
            "modelica": lambda: modelica_text(pset, model, name)}[fmt]()
    write_whole(path, text, chosen_by="--out")  # whole: a full disk keeps the old file
    return path


def export_run(run_dir: str | Path, fmt: str, out: str | Path | None = None, *,
               optimizer: str | None = None, force: bool = False,
               name: str | None = None) -> Path:
    """Export a run's best set (or ``optimizer``'s): :func:`export_parameter_set` of
    :func:`~mcatune.delivery.run_best_set`."""
    return export_parameter_set(run_best_set(run_dir, optimizer), fmt, out, force=force,
                                name=name)
