"""Build an FMI 2.0 Co-Simulation FMU from a Modelica model, with a build cache."""

from __future__ import annotations

import functools
import json
import os
import re
import shutil
import subprocess
import tempfile
import uuid
import zipfile
from dataclasses import dataclass, replace
from pathlib import Path

import casadi as ca

from mcatune import build_hash
from mcatune.build_hash import (
    BUILD_INFO,
    DEFAULT_FMU_DIR,
    DEFAULT_MODELICA_DIR,
    cached_hash,
    model_identifier,
)
from mcatune.errors import CompilerNotFoundError, ExportError
from mcatune.files import write_whole

from .model import (
    KINKS,
    SOLVER_STEP_DEFAULT_S,
    SolvedModel,
    shell_config_lines,
    solve_model,
    strip_comments,
)
from .model_description import model_description_xml

_HERE = Path(__file__).resolve().parent
_SHELL = _HERE / "fmi2_shell.c"
LINEAR_RESOURCE = "resources/mcatune_linear.json"
"""The model's equations as serialised CasADi functions, for ``mcatune.frequency.linear``."""
LINEAR_FORMAT = 1


@dataclass(frozen=True)
class BuildOptions:
    """How the generated C code is compiled; part of the build hash.

    ``-fno-math-errno`` lets the compiler use the ``sqrtsd`` instruction without a libm
    fallback call that only sets ``errno`` (nothing in an FMU reads it); results are
    unchanged. ``inline_min_max`` replaces CasADi's ``fmin``/``fmax`` calls (libm functions
    under C99) by comparisons, which the compiler turns into ``minsd``/``maxsd``: the
    same value for finite arguments, and a NaN propagates instead of being dropped, so a
    diverging state is still caught. No ``-ffast-math`` (it would break the shell's
    ``isfinite`` checks) and no ``-march=native`` (the FMU must run on other machines).
    ``rk_order``: 4, the classical Runge-Kutta method, or 2, the explicit midpoint rule
    (half the right-hand-side evaluations; measured in ``benchmarks/substeps.py``); None
    (the default): the order the model declares (:func:`declared_rk_order`), else 4. With
    ``W_INTERPOLATE`` and a ``w`` that is smooth but not affine in the inputs (the
    platforms), the middle stages see ``w`` to O(dt^2), so RK4 is second order there
    (docs/exporter.md, "Integration order").

    ``-funroll-loops`` and ``lto`` (``-flto``, link-time optimisation: the shell and the
    generated model functions are two C files, and LTO lets the compiler inline across
    them): together 13 % fewer instructions per evaluation of the 90 s lap (hexapod
    171.6 -> 148.7 M, the FMUs' own code 18 % fewer; callgrind, ``benchmarks/
    instructions.py``) and 1-7 % less CPU time, the same numbers bit for bit
    (docs/speed.md).
    ``-flto`` is passed to GCC only: clang needs a linker plugin for it that is often
    missing, and without the plugin the link fails.
    """

    cflags: tuple[str, ...] = ("-O2", "-fno-math-errno", "-funroll-loops")
    inline_min_max: bool = True
    rk_order: int | None = None
    lto: bool = True

    def __post_init__(self) -> None:
        if self.rk_order not in (2, 4, None):
            raise ExportError(f"BuildOptions.rk_order must be 2 or 4, got {self.rk_order!r}")

    def tag(self) -> str:
        return (f"cflags={' '.join(self.cflags)} inline_min_max={self.inline_min_max} "
                f"rk_order={self.rk_order} lto={self.lto}")

    def compiler_flags(self, compiler: str | None = None) -> list[str]:
        """The flags for ``compiler`` (``-flto`` only when it is GCC)."""
        lto = ["-flto"] if self.lto and compiler is not None and _is_gcc(compiler) else []
        return [*self.cflags, *lto,
                *([f"-DRK_ORDER={self.rk_order}"] if self.rk_order == 2 else [])]


@functools.lru_cache(maxsize=8)
def _is_gcc(compiler: str) -> bool:
    """Whether ``compiler`` is GCC (its ``--version`` names the Free Software Foundation;
    clang's, also when installed as ``cc`` or ``gcc``, does not)."""
    try:
        proc = subprocess.run([compiler, "--version"], capture_output=True, text=True,
                              timeout=30)
    except (OSError, subprocess.SubprocessError):
        return False
    return proc.returncode == 0 and "Free Software Foundation" in proc.stdout \
        and "clang" not in proc.stdout.lower()


DEFAULT_BUILD = BuildOptions()
LEGACY_BUILD = BuildOptions(cflags=("-O2",), inline_min_max=False, rk_order=4, lto=False)
"""The compilation before issue 17 (kept so the benchmarks and tests can compare)."""


def find_c_compiler() -> str:
    """The C compiler: ``$CC``, else ``cc`` or ``gcc`` on the PATH."""
    for candidate in (os.environ.get("CC"), "cc", "gcc"):
        if candidate and shutil.which(candidate):
            return shutil.which(candidate)  # type: ignore[return-value]
    raise CompilerNotFoundError(
        "no C compiler found (set CC or install gcc: apt-get install gcc)"
    )


def fmi_headers() -> Path:
    """The folder of the FMI 2.0 C headers (``fmi2Functions.h``...) that fmpy ships: what
    the FMU shell and the C co-simulation loops (:mod:`mcatune.fmu.master`) compile
    against."""
    import fmpy

    path = Path(fmpy.__file__).parent / "c-code"
    if not (path / "fmi2Functions.h").exists():
        raise ExportError(f"FMI 2.0 headers not found in {path} (fmpy installation broken?)")
    return path


def source_hash(model: str, modelica_dir: Path, options: BuildOptions = DEFAULT_BUILD) -> str:
    """Hash of everything a build depends on (:func:`mcatune.build_hash.source_hash`: the
    Modelica library, the exporter itself, the tools' versions) and the build options."""
    return build_hash.source_hash(model, modelica_dir,
                                  None if options == DEFAULT_BUILD else options.tag())


def is_up_to_date(model: str, modelica_dir: Path | None = None, out_dir: Path | None = None,
                  options: BuildOptions = DEFAULT_BUILD) -> bool:
    """True when the FMU exists and was built from the current sources."""
    return build_hash.is_up_to_date(model, modelica_dir, out_dir,
                                    None if options == DEFAULT_BUILD else options.tag())


def build_fmu(
    model: str,
    modelica_dir: Path | str | None = None,
    out_dir: Path | str | None = None,
    force: bool = False,
    options: BuildOptions = DEFAULT_BUILD,
) -> Path:
    """Compile the Modelica class ``model`` into ``<out_dir>/<LastName>.fmu``.

    Skipped when the FMU exists and its recorded source hash matches (unless ``force``).
    ``options``: how the C code is compiled (:class:`BuildOptions`).
    Raises :class:`~mcatune.errors.ExportError` (or a subclass) with a one-line message.
    """
    modelica_dir = Path(modelica_dir or DEFAULT_MODELICA_DIR)
    out_dir = Path(out_dir or DEFAULT_FMU_DIR)
    if not modelica_dir.is_dir():
        raise ExportError(f"Modelica folder not found: {modelica_dir}")
    if options != DEFAULT_BUILD and out_dir.resolve() == DEFAULT_FMU_DIR.resolve():
        raise ExportError(f"{model}: non-default build options need an out_dir of their own "
                          f"(not {DEFAULT_FMU_DIR}, where the default builds live)")
    ident = model_identifier(model)
    fmu_path = out_dir / f"{ident}.fmu"
    digest = source_hash(model, modelica_dir, options)
    if not force and fmu_path.exists() and cached_hash(fmu_path) == digest:
        return fmu_path
    if options.rk_order is None:
        options = replace(options, rk_order=declared_rk_order(model, modelica_dir) or 4)
    compiler = find_c_compiler()
    solved = solve_model(modelica_dir, model)
    guid = str(uuid.uuid5(uuid.NAMESPACE_URL, f"mcatune:{model}:{digest}"))
    out_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix=f"mcatune-{ident}-") as tmp:
        tmp_path = Path(tmp)
        _package(solved, ident, guid, digest, compiler, tmp_path, fmu_path, options)
    return fmu_path


_RK_ORDER = re.compile(r"\b__MCATune\s*\(\s*rkOrder\s*=\s*([^\s)]+)\s*\)")
_EXTENDS = re.compile(r"^\s*extends\s+([A-Za-z_][\w.]*)", re.M)
_EXTENDS_DEPTH = 8
"""Classes followed up an ``extends`` chain for a declared order (a cycle ends there)."""


def declared_rk_order(model: str, modelica_dir: Path | str | None = None) -> int | None:
    """The integration order the model's class declares in its own file
    (``<Package>/<Name>.mo``) with the vendor annotation ``annotation(__MCATune(rkOrder =
    2));`` (2: the explicit midpoint rule, 4: RK4), else the order of the class it extends
    (a tuned set exported as ``extends MCATune.ClassicalWashout(...)`` integrates as its
    parent), or None. A per-model choice because the accuracy is: the classical washout's
    filters are as accurate at 10 ms with RK2 as with RK4 against 1 ms RK4 sub-steps, the
    hexapod's end stops are not (docs/exporter.md)."""
    root = Path(modelica_dir or DEFAULT_MODELICA_DIR)
    for _ in range(_EXTENDS_DEPTH):
        path = root.joinpath(*model.split(".")).with_suffix(".mo")
        if not path.is_file():
            return None
        text = strip_comments(path.read_text(encoding="utf-8"))
        found = _RK_ORDER.search(text)
        if found is None and "__MCATune" in text:
            raise ExportError(f"{path}: an __MCATune annotation mcatune cannot read; write "
                              "annotation(__MCATune(rkOrder = 2)); or 4")
        if found is not None:
            if found.group(1) not in ("2", "4"):
                raise ExportError(f"{path}: __MCATune(rkOrder = {found.group(1)}): the order "
                                  "must be 2 or 4")
            return int(found.group(1))
        parent = _EXTENDS.search(text)
        if parent is None:
            return None
        model = parent.group(1)
    return None


def ensure_fmu(model: str, modelica_dir: Path | str | None = None,
               out_dir: Path | str | None = None, options: BuildOptions = DEFAULT_BUILD
               ) -> Path:
    """The FMU of ``model``, built first if it is missing or stale."""
    return build_fmu(model, modelica_dir, out_dir, force=False, options=options)


def _expand(f: ca.Function) -> ca.Function:
    """SX code is flat and fast; fall back to MX where a node cannot be expanded."""
    try:
        return f.expand()
    except Exception:
        return f


def linear_resource(solved: SolvedModel) -> dict:
    """What :func:`mcatune.frequency.linear.linear_model` needs to linearise the model: its
    equations as two serialised CasADi functions over the free parameters (derived ones
    substituted) and the names and start values of every vector.

    ``model(x, u, p, t, z) -> (dx, y, r)``: state derivatives, outputs and the residual of the
    output loop ``z`` (empty without one); ``init(u, p, t) -> (x0, z0)``: the initial state
    and the loop's first guess. ``Function.serialize``/``deserialize`` is CasADi's own text
    format (tied to its version, which is in the source hash, so a CasADi upgrade rebuilds).
    """
    kind = ca.SX if solved.ode.is_a("SXFunction") else ca.MX
    x = kind.sym("x", len(solved.states))
    u = kind.sym("u", len(solved.inputs))
    pf = kind.sym("p", len(solved.params))
    t = kind.sym("t")
    z = kind.sym("z", len(solved.loop_variables))
    p = ca.vertcat(pf, solved.derive(pf))
    dx = solved.ode(x, u, p, t, solved.ode_pre(u, p, t))
    y = solved.out(x, u, p, t, z)
    r = solved.residual(z, x, u, p, t)
    x0, z0 = solved.init(u, p, t)
    model = ca.Function("mcatune_model", [x, u, pf, t, z], [dx, y, r],
                        ["x", "u", "p", "t", "z"], ["dx", "y", "r"])
    init = ca.Function("mcatune_init", [u, pf, t], [x0, z0], ["u", "p", "t"], ["x0", "z0"])
    return {
        "format": LINEAR_FORMAT,
        "model_name": solved.name,
        "casadi": ca.__version__,
        "states": [v.name for v in solved.states],
        "inputs": [v.name for v in solved.inputs],
        "input_starts": [float(v.start) for v in solved.inputs],
        "outputs": [v.name for v in solved.outputs],
        "parameters": [v.name for v in solved.params],
        "parameter_starts": [float(v.start) for v in solved.params],
        "loop_variables": [v.name for v in solved.loop_variables],
        "model": model.serialize(),
        "init": init.serialize(),
    }


def w_interpolates(ode_pre: ca.Function) -> bool:
    """Whether the shell may take ``mdl_ode_pre(u, p, t)`` at the middle of a sub-step as
    the mean of its values at the ends (``fmi2_shell.c`` ``pre_sub_step``), the inputs being
    linear in time inside a step: when it is affine in the inputs and the time (its
    Jacobian by them does not depend on them: exact up to rounding, a washout's filter
    inputs), or an SX function without a kink (``model.smooth_parametric`` moved a clamp of
    the command into the right-hand side: a platform's inverse kinematics, O(dt^2), within
    the 1 ms reference's accuracy: docs/exporter.md)."""
    if ode_pre.numel_out(0) == 0:
        return True
    kind = ca.SX if ode_pre.is_a("SXFunction") else ca.MX
    u = kind.sym("u", ode_pre.size1_in(0))
    p = kind.sym("p", ode_pre.size1_in(1))
    t = kind.sym("t")
    ut = ca.vertcat(u, t)
    if not ca.depends_on(ca.jacobian(ode_pre(u, p, t), ut), ut):
        return True
    if kind is not ca.SX:
        return False
    return not any(ode_pre.instruction_id(k) in KINKS for k in range(ode_pre.n_instructions()))


def _c_array(name: str, values: list[float]) -> str:
    body = ", ".join(repr(float(v)) for v in values) if values else "0.0"
    return f"static const double {name}[] = {{{body}}};"


_LIBM_MIN_MAX = {"return fmax(x, y);": "return x>y ? x : y;",
                 "return fmin(x, y);": "return x<y ? x : y;"}


def _write_sources(solved: SolvedModel, guid: str, src: Path,
                   options: BuildOptions = DEFAULT_BUILD) -> list[str]:
    cg = ca.CodeGenerator("model_funcs.c", {"with_header": True, "with_mem": False})
    for f in (solved.ode, solved.ode_pre, solved.out, solved.derive, solved.init, solved.loop,
              solved.residual):
        cg.add(_expand(f))
    cwd = os.getcwd()
    try:
        os.chdir(src)
        cg.generate()
    finally:
        os.chdir(cwd)
    if options.inline_min_max:
        funcs = src / "model_funcs.c"
        text = funcs.read_text()
        for old, new in _LIBM_MIN_MAX.items():
            text = text.replace(old, new)
        funcs.write_text(text)
    loop_names = ", ".join(v.name for v in solved.loop_variables)
    config = [
        "/* Generated by the mcatune exporter: sizes and defaults of this model. */",
        "#ifndef MODEL_CONFIG_H",
        "#define MODEL_CONFIG_H",
        f'#define MODEL_GUID "{guid}"',
        f"#define N_P {len(solved.params)}",
        f"#define N_PD {len(solved.derived)}",
        f"#define N_U {len(solved.inputs)}",
        f"#define N_Y {len(solved.outputs)}",
        f"#define N_X {len(solved.states)}",
        f"#define N_Z {len(solved.loop_variables)}",
        f"#define N_W {solved.ode_pre.size1_out(0)}",
        f"#define W_INTERPOLATE {int(w_interpolates(solved.ode_pre))}",
        f'#define LOOP_NAMES "{loop_names}"',
        f"#define SOLVER_STEP_DEFAULT {SOLVER_STEP_DEFAULT_S!r}",
        _c_array("P_DEFAULT", [v.start for v in solved.params]),
        _c_array("U_DEFAULT", [v.start for v in solved.inputs]),
        *shell_config_lines(solved),
        "#endif",
    ]
    (src / "model_config.h").write_text("\n".join(config) + "\n")
    shutil.copy(_SHELL, src / "fmi2_shell.c")
    return ["fmi2_shell.c", "model_funcs.c"]


def _package(solved: SolvedModel, ident: str, guid: str, digest: str, compiler: str,
             tmp: Path, fmu_path: Path, options: BuildOptions = DEFAULT_BUILD) -> None:
    root = tmp / "fmu"
    src = root / "sources"
    binary_dir = root / "binaries" / "linux64"
    for d in (src, binary_dir, root / "resources"):
        d.mkdir(parents=True)
    c_files = _write_sources(solved, guid, src, options)
    for header in ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h"):
        shutil.copy(fmi_headers() / header, src / header)
    cmd = [
        compiler, "-shared", "-fPIC", *options.compiler_flags(compiler), "-fvisibility=hidden",
        "-std=c99",
        "-Wno-unused-parameter", "-Wno-unused-variable",
        "-I", str(src), *[str(src / f) for f in c_files],
        "-o", str(binary_dir / f"{ident}.so"), "-lm",
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        first = (proc.stderr.strip().splitlines() or ["(no output)"])[0]
        raise ExportError(f"C compilation of {ident} failed: {first}")
    (root / "modelDescription.xml").write_text(
        model_description_xml(solved, ident, guid, c_files, options.rk_order), encoding="utf-8"
    )
    (root / BUILD_INFO).write_text(
        json.dumps({"model": solved.name, "source_hash": digest, "guid": guid}, indent=1)
    )
    (root / LINEAR_RESOURCE).write_text(json.dumps(linear_resource(solved)))
    # A name of this process's own: two processes building the same model at once (test
    # workers, parallel runs) must not write into one zip; the last replace wins, whole
    # (a full disk keeps the previous FMU and names the file).
    def _zip(partial: Path) -> None:
        with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as zf:
            for path in sorted(root.rglob("*")):
                if path.is_file():
                    zf.write(path, path.relative_to(root).as_posix())

    write_whole(fmu_path, _zip)
