"""Broken platform FMUs for the fault tests, built from our Hexapod6DOF FMU.

Each keeps the hexapod's modelDescription (names, GUID, interface) and its model sources,
and changes one thing: the binary is recompiled with a fault-injecting ``fmi2DoStep``
(``faulty_platform.c``: SIGSEGV, busy-loop hang or fmi2Error, after N steps in the
process and/or while an input exceeds a value), or with its inputs rewired (two swapped,
one negated: a wiring mistake the XML does not show, ``kind="rewired"``), or it lacks
``fmi2DoStep``, or it is garbage, or for another CPU, or missing; or the zip member
holding it is corrupt; or the XML is edited (names, causality, units: see
:func:`define_unit`); or the file is not a zip at all. The faithful
copy (``kind="faithful"``) goes through the same wrapper with no fault, so results can be
compared with it bit for bit; ``kind="original"`` keeps the original binary (for XML
edits alone).
"""

from __future__ import annotations

import random
import shutil
import struct
import subprocess
import tempfile
import zipfile
from collections.abc import Mapping
from pathlib import Path

HERE = Path(__file__).resolve().parent
FAULT_SOURCE = HERE / "faulty_platform.c"
MODEL = "MCAPlatforms.Hexapod6DOF"
IDENT = "Hexapod6DOF"
SO = f"binaries/linux64/{IDENT}.so"

FAULT_KINDS = {"faithful": 0, "crash": 1, "hang": 2, "error": 3}
OTHER_KINDS = ("original", "rewired", "no_dostep", "garbage_so", "foreign_arch", "no_binary",
               "corrupt_member", "bad_crc_member", "not_a_zip")
ELF_MACHINE_OFFSET = 18  # e_machine, a 16-bit field of the ELF header
EM_X86_64, EM_AARCH64 = 62, 183


def source_fmu() -> Path:
    """Our built hexapod FMU (built on first use)."""
    from mcatune.builder import ensure_fmu

    return Path(ensure_fmu(MODEL))


def input_value_reference(name: str, fmu: Path | None = None) -> int:
    """The value reference of a variable of the hexapod FMU."""
    from fmpy import read_model_description

    md = read_model_description(str(fmu or source_fmu()), validate=False)
    return next(v.valueReference for v in md.modelVariables if v.name == name)


def build_faulty_fmu(
    out: Path,
    kind: str,
    *,
    after_steps: int = 0,
    input_name: str | None = None,
    input_above: float | None = None,
    xml_replace: Mapping[str, str] | None = None,
    source: Path | None = None,
    swap: tuple[str, str] | None = None,
    flip: str | None = None,
) -> Path:
    """Write a broken copy of the hexapod FMU (``source``, default our built one) to
    ``out`` and return ``out``.

    ``kind`` is one of :data:`FAULT_KINDS` (a recompiled binary whose ``fmi2DoStep``
    faults once ``after_steps`` steps were made in the process and, with ``input_name``,
    while ``|input| > input_above``) or of :data:`OTHER_KINDS`. ``xml_replace`` maps
    text of modelDescription.xml to its replacement (each must occur). ``kind="rewired"``:
    values set on the inputs named ``swap`` go to each other, values set on ``flip`` are
    negated (fmi2SetReal and fmi2SetRealInputDerivatives alike).
    """
    if kind not in FAULT_KINDS and kind not in OTHER_KINDS:
        raise ValueError(f"unknown fault kind {kind!r}")
    out = Path(out)
    if kind == "not_a_zip":
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_bytes(random.Random(5).randbytes(4096))
        return out
    src_fmu = Path(source) if source is not None else source_fmu()
    with tempfile.TemporaryDirectory(prefix="faulty-fmu-build-") as tmp:
        root = Path(tmp) / "fmu"
        with zipfile.ZipFile(src_fmu) as zf:
            zf.extractall(root)
        so = root / SO
        if kind == "rewired":
            if swap is None and flip is None:
                raise ValueError("kind 'rewired' needs swap and/or flip")
            defines: dict[str, object] = {"FAULT_KIND": 0, "REWIRE": 1}
            if swap is not None:
                defines["REWIRE_SWAP_A"] = input_value_reference(swap[0], src_fmu)
                defines["REWIRE_SWAP_B"] = input_value_reference(swap[1], src_fmu)
            if flip is not None:
                defines["REWIRE_FLIP"] = input_value_reference(flip, src_fmu)
            _compile(root / "sources", so, defines, with_fault_step=True, rewire=True)
        elif kind in FAULT_KINDS or kind == "no_dostep":
            defines = {}
            if kind != "no_dostep":
                defines = {"FAULT_KIND": FAULT_KINDS[kind], "FAULT_AFTER_STEPS": after_steps}
                if input_name is not None:
                    defines["FAULT_INPUT_VR"] = input_value_reference(input_name, src_fmu)
                    defines["FAULT_INPUT_ABOVE"] = repr(float(input_above))
            _compile(root / "sources", so, defines, with_fault_step=kind != "no_dostep")
        elif kind == "garbage_so":
            so.write_bytes(random.Random(14).randbytes(so.stat().st_size))
        elif kind == "foreign_arch":
            data = bytearray(so.read_bytes())
            (machine,) = struct.unpack_from("<H", data, ELF_MACHINE_OFFSET)
            other = EM_AARCH64 if machine == EM_X86_64 else EM_X86_64
            struct.pack_into("<H", data, ELF_MACHINE_OFFSET, other)
            so.write_bytes(bytes(data))
        elif kind == "no_binary":
            shutil.rmtree(root / "binaries" / "linux64")
            win = root / "binaries" / "win64"
            win.mkdir(parents=True)
            (win / f"{IDENT}.dll").write_bytes(b"MZ" + bytes(64))
        if xml_replace:
            xml_path = root / "modelDescription.xml"
            xml = xml_path.read_text(encoding="utf-8")
            for old, new in xml_replace.items():
                if old not in xml:
                    raise ValueError(f"{old!r} is not in the modelDescription")
                xml = xml.replace(old, new)
            xml_path.write_text(xml, encoding="utf-8")
        out.parent.mkdir(parents=True, exist_ok=True)
        with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as zf:
            for path in sorted(root.rglob("*")):
                if path.is_file():
                    zf.write(path, path.relative_to(root).as_posix())
    if kind in ("corrupt_member", "bad_crc_member"):
        _corrupt_member(out, SO, at_start=kind == "corrupt_member")
    return out


def _compile(sources: Path, so: Path, defines: Mapping[str, object], with_fault_step: bool,
             rewire: bool = False) -> None:
    """Recompile the FMU's sources, its fmi2DoStep (and with ``rewire`` its fmi2SetReal and
    fmi2SetRealInputDerivatives) renamed, with the fault wrapper."""
    shell = (sources / "fmi2_shell.c").read_text()
    functions = ["fmi2DoStep"] + (["fmi2SetReal", "fmi2SetRealInputDerivatives"]
                                  if rewire else [])
    for function in functions:
        head = f"fmi2Status {function}("
        if shell.count(head) != 1:
            raise RuntimeError(f"fmi2_shell.c: expected exactly one {function} definition")
        shell = shell.replace(head, f"fmi2Status model_{function}(")
    renamed = sources / "fmi2_shell_renamed.c"
    renamed.write_text(shell)
    files = [renamed, sources / "model_funcs.c"]
    if with_fault_step:
        files.append(FAULT_SOURCE)
    cmd = [shutil.which("gcc") or "cc", "-shared", "-fPIC", "-O2", "-fvisibility=hidden",
           "-std=c99", "-w", "-I", str(sources),
           *[f"-D{k}={v}" for k, v in defines.items()], *map(str, files), "-o", str(so), "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"compiling the faulty FMU failed: {proc.stderr[:500]}")
    renamed.unlink()


def _corrupt_member(fmu: Path, member: str, at_start: bool) -> None:
    """Overwrite some of ``member``'s compressed bytes: the zip directory stays valid (the
    FMU opens, its XML reads), extracting that member fails. ``at_start``: the first
    deflate block header becomes the reserved type 3 (zlib: "invalid block type"); else
    64 bytes in the middle change (the data inflates, its CRC-32 does not match)."""
    with zipfile.ZipFile(fmu) as zf:
        info = zf.getinfo(member)
    data = bytearray(fmu.read_bytes())
    header = info.header_offset
    name_len, extra_len = struct.unpack_from("<HH", data, header + 26)
    start = header + 30 + name_len + extra_len
    if at_start:
        data[start : start + 4] = b"\xff" * 4
    else:
        middle = start + info.compress_size // 2
        data[middle : middle + 64] = random.Random(3).randbytes(64)
    fmu.write_bytes(bytes(data))


def define_unit(name: str, factor: float, offset: float = 0.0, **exponents: int
                ) -> dict[str, str]:
    """An ``xml_replace`` edit adding ``<Unit name=...><BaseUnit .../></Unit>`` to the
    UnitDefinitions (FMI 2.0: base unit value = factor * value + offset; ``exponents``
    such as ``m=1`` or ``m=1, s=-1``). Combine with :func:`declare_unit`."""
    attrs = " ".join(f'{k}="{v}"' for k, v in exponents.items())
    off = f' offset="{offset!r}"' if offset else ""
    return {"<UnitDefinitions>": f'<UnitDefinitions>\n    <Unit name="{name}"><BaseUnit '
                                 f'{attrs} factor="{factor!r}"{off}/></Unit>'}


def declare_unit(fmu: Path, variable: str, unit: str | None) -> dict[str, str]:
    """An ``xml_replace`` edit setting the declared unit of ``variable`` of ``fmu``
    (which must declare one now) to ``unit``; None removes the declaration."""
    with zipfile.ZipFile(fmu) as zf:
        xml = zf.read("modelDescription.xml").decode("utf-8")
    start = xml.index(f'<ScalarVariable name="{variable}"')
    end = xml.index("</ScalarVariable>", start)
    block = xml[start:end]
    head, sep, rest = block.partition(' unit="')
    if not sep:
        raise ValueError(f"{variable} declares no unit")
    old_unit = rest.split('"', 1)[0]
    if unit is None:
        return {block: head + rest[len(old_unit) + 1:]}
    return {block: f'{head} unit="{unit}{rest[len(old_unit):]}'}
