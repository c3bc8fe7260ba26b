"""The floor of an evaluation's FMU stepping: the model's own arithmetic per step, timed
without the FMI shell, the master loop or Python.

Each FMU built by the project's exporter carries its CasADi-generated C code
(``sources/model_funcs.c``: ``mdl_ode``, ``mdl_ode_pre``, ``mdl_out``, ``mdl_loop``, ...).
:func:`bare_step_ns` compiles that file with a small C harness (the build's own flags),
calls each function in a tight loop (CPU time of the thread, inputs fixed: the parameters
at their defaults, states and inputs small non-zero values) and sums what one step of the
FMU needs at least:

- RK4: the right-hand side 4 times, RK2 (midpoint): twice (the order the FMU was built
  with, from its model description, unless given); its state-independent part
  (``mdl_ode_pre``) once per sub-step where the shell interpolates it at the middle
  (``W_INTERPOLATE``), else twice (issue 26);
- the outputs once (``mdl_out``);
- a model with an algebraic loop (the leg-space hexapod's forward kinematics): one residual
  (``mdl_residual``): the least a solve with the Jacobian kept from solve to solve needs
  (session 32; before, one Newton iteration, ``mdl_loop``, was counted). The shell's
  triangular solves are left out.

What the FMUs spend beyond that is the shell (FMI calls, checks, the further residuals, a
Jacobian and its LU now and then), the master loop and the recording.

:func:`shell_step_ns` times the whole FMU instead, its shell included, as the evaluation's
C master loop drives it (``mcatune/fmu/cosim_loop.c`` ``drive``: per step the inputs, their
slopes, ``fmi2DoStep``, the outputs), from C (``dlopen`` of the FMU's binary), so that
neither Python nor the master's recording is in the figure: CPU ns per communication step
of each run over a recorded input sequence, and the number of calls of each generated
function per step (the FMU's sources compiled again with a counter in each call).
"""

from __future__ import annotations

import ctypes
import subprocess
import tempfile
import zipfile
from pathlib import Path

import numpy as np

from mcatune.builder import DEFAULT_BUILD
from mcatune.builder.build import find_c_compiler

HARNESS = r"""
#include <string.h>
#include <stdlib.h>
#include <time.h>
#include "model_funcs.h"
#include "model_config.h"

typedef int (*fn_t)(const casadi_real **, casadi_real **, casadi_int *, casadi_real *, int);
typedef int (*work_t)(casadi_int *, casadi_int *, casadi_int *, casadi_int *);
typedef casadi_int (*n_t)(void);
typedef const casadi_int *(*sp_t)(casadi_int);
typedef struct { const char *name; fn_t f; work_t w; n_t n_in, n_out; sp_t sp_in, sp_out; } Fn;
#define E(x) {#x, mdl_##x, mdl_##x##_work, mdl_##x##_n_in, mdl_##x##_n_out, \
              mdl_##x##_sparsity_in, mdl_##x##_sparsity_out}
static Fn table[] = {E(ode), E(ode_pre), E(out), E(loop), E(residual)};

/* CasADi's compressed column format; {nrow, ncol, 1} is its dense shorthand */
static casadi_int nnz(const casadi_int *sp) { return sp[2] == 1 ? sp[0] * sp[1] : sp[2 + sp[1]]; }

static void call_derive(double *p) {
    casadi_int a, r, i, w;
    mdl_derive_work(&a, &r, &i, &w);
    const casadi_real **arg = calloc(a + 1, sizeof *arg);
    casadi_real **res = calloc(r + 1, sizeof *res);
    casadi_int *iw = calloc(i + 1, sizeof *iw);
    casadi_real *wk = calloc(w + 1, sizeof *wk);
    arg[0] = p;
    res[0] = p + N_P;
    mdl_derive(arg, res, iw, wk, 0);
    free(arg); free(res); free(iw); free(wk);
}

/* ns of CPU time per call of `name` over n calls; -1 if the model has no such function */
double bare_ns(const char *name, long n) {
    Fn *f = NULL;
    casadi_int j, q, a_sz, r_sz, iw_sz, w_sz;
    long i;
    int k;
    double p[N_P + N_PD + 1];
    struct timespec t0, t1;
    for (k = 0; k < (int)(sizeof table / sizeof table[0]); k++)
        if (!strcmp(table[k].name, name)) f = &table[k];
    if (!f) return -1.0;
    for (j = 0; j < N_P; j++) p[j] = P_DEFAULT[j];
    call_derive(p);
    f->w(&a_sz, &r_sz, &iw_sz, &w_sz);
    const casadi_real **arg = calloc(a_sz + 1, sizeof *arg);
    casadi_real **res = calloc(r_sz + 1, sizeof *res);
    casadi_int *iw = calloc(iw_sz + 1, sizeof *iw);
    casadi_real *w = calloc(w_sz + 1, sizeof *w);
    for (j = 0; j < f->n_in(); j++) {
        casadi_int m = nnz(f->sp_in(j));
        double *v = calloc(m + 1, sizeof *v);
        if (m == N_P + N_PD) memcpy(v, p, m * sizeof *v);
        else for (q = 0; q < m; q++) v[q] = 0.01 * (q + 1);
        arg[j] = v;
    }
    for (j = 0; j < f->n_out(); j++) res[j] = calloc(nnz(f->sp_out(j)) + 1, sizeof **res);
    f->f(arg, res, iw, w, 0);
    clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t0);
    for (i = 0; i < n; i++) f->f(arg, res, iw, w, 0);
    clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t1);
    return ((t1.tv_sec - t0.tv_sec) * 1e9 + (t1.tv_nsec - t0.tv_nsec)) / (double)n;
}
"""


def _library(fmu: Path, folder: Path) -> ctypes.CDLL:
    src = folder / fmu.stem
    with zipfile.ZipFile(fmu) as z:
        z.extractall(src)
    (src / "harness.c").write_text(HARNESS)
    target = src / "bare.so"
    flags = [f for f in DEFAULT_BUILD.compiler_flags() if not f.startswith("-flto")]
    subprocess.run([find_c_compiler(), "-shared", "-fPIC", *flags, "-I", str(src / "sources"),
                    str(src / "sources" / "model_funcs.c"), str(src / "harness.c"),
                    "-o", str(target), "-lm"], check=True, capture_output=True)
    lib = ctypes.CDLL(str(target))
    lib.bare_ns.restype = ctypes.c_double
    lib.bare_ns.argtypes = [ctypes.c_char_p, ctypes.c_long]
    return lib


def bare_step_ns(fmu: Path, rk_order: int | None = None, calls: int = 100_000
                 ) -> dict[str, float]:
    """ns of CPU per call of each generated function of ``fmu`` and ``step_ns``: one step's
    least arithmetic (module docstring), one sub-step per step; ``rk_order`` None: the
    order the FMU was built with."""
    with tempfile.TemporaryDirectory(prefix="mcatune-bare-") as tmp:
        lib = _library(fmu, Path(tmp))
        per = {name: lib.bare_ns(name.encode(), calls)
               for name in ("ode", "ode_pre", "out", "loop", "residual")}
    if rk_order is None:
        rk_order = 2 if _rk_flag(fmu) else 4
    config = _config(fmu)
    stages = 4 if rk_order == 4 else 2
    pre_calls = 1 if "W_INTERPOLATE 1" in config else 2
    loop = per["residual"] if "N_Z 0\n" not in config else 0.0
    step = stages * per["ode"] + pre_calls * per["ode_pre"] + per["out"] + loop
    return {**{f"{k}_ns": v for k, v in per.items()}, "algebraic_loop": loop > 0,
            "step_ns": step}


STEP_HARNESS = r"""
#include <dlfcn.h>
#include <stdlib.h>
#include <time.h>
#include "fmi2Functions.h"

static void logger(fmi2ComponentEnvironment e, fmi2String n, fmi2Status s, fmi2String c,
                   fmi2String m, ...) { (void)e; (void)n; (void)s; (void)c; (void)m; }
static void *alloc(size_t n, size_t sz) { return calloc(n, sz); }

/* CPU ns of each of `repeats` runs into ns[]; the last run's outputs into out (row-major,
 * (n_steps + 1) x n_out); 0, or the failing step + 1, or -1 (cannot load). */
int step_runs(const char *so, const char *guid, int n_p, const unsigned *p_vr,
              const double *p_val, int n_in, const unsigned *in_vr, const double *u,
              int n_out, const unsigned *out_vr, double *out, int n_steps, double h,
              int interpolate, int repeats, double *ns) {
    void *lib = dlopen(so, RTLD_NOW | RTLD_LOCAL);
    fmi2CallbackFunctions cb = {logger, alloc, free, NULL, NULL};
    fmi2Component c;
    fmi2Integer order[256];
    double der[256];
    struct timespec t0, t1;
    int r, k, i;
    if (!lib || n_in > 256) return -1;
    fmi2InstantiateTYPE *inst = (fmi2InstantiateTYPE *)dlsym(lib, "fmi2Instantiate");
    fmi2ResetTYPE *reset = (fmi2ResetTYPE *)dlsym(lib, "fmi2Reset");
    fmi2SetRealTYPE *set = (fmi2SetRealTYPE *)dlsym(lib, "fmi2SetReal");
    fmi2GetRealTYPE *get = (fmi2GetRealTYPE *)dlsym(lib, "fmi2GetReal");
    fmi2SetRealInputDerivativesTYPE *setd =
        (fmi2SetRealInputDerivativesTYPE *)dlsym(lib, "fmi2SetRealInputDerivatives");
    fmi2SetupExperimentTYPE *setup = (fmi2SetupExperimentTYPE *)dlsym(lib, "fmi2SetupExperiment");
    fmi2EnterInitializationModeTYPE *enter =
        (fmi2EnterInitializationModeTYPE *)dlsym(lib, "fmi2EnterInitializationMode");
    fmi2ExitInitializationModeTYPE *exit_ =
        (fmi2ExitInitializationModeTYPE *)dlsym(lib, "fmi2ExitInitializationMode");
    fmi2DoStepTYPE *step = (fmi2DoStepTYPE *)dlsym(lib, "fmi2DoStep");
    fmi2FreeInstanceTYPE *freei = (fmi2FreeInstanceTYPE *)dlsym(lib, "fmi2FreeInstance");
    if (!inst || !reset || !set || !get || !setd || !setup || !enter || !exit_ || !step)
        return -1;
    c = inst("bench", fmi2CoSimulation, guid, "", &cb, fmi2False, fmi2False);
    if (!c) return -1;
    for (i = 0; i < 256; i++) order[i] = 1;
    for (r = 0; r < repeats; r++) {
        if (reset(c) || set(c, p_vr, n_p, p_val) || setup(c, fmi2False, 0, 0, fmi2False, 0)
            || enter(c) || set(c, in_vr, n_in, u) || exit_(c)
            || get(c, out_vr, n_out, out)) return 1;
        clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t0);
        for (k = 0; k < n_steps; k++) {
            const double *u0 = u + (size_t)k * n_in, *u1 = u0 + n_in;
            if (set(c, in_vr, n_in, u0)) return k + 1;
            if (interpolate) {
                for (i = 0; i < n_in; i++) der[i] = (u1[i] - u0[i]) / h;
                if (setd(c, in_vr, n_in, order, der)) return k + 1;
            }
            if (step(c, k * h, h, fmi2True)) return k + 1;
            if (get(c, out_vr, n_out, out + (size_t)(k + 1) * n_out)) return k + 1;
        }
        clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t1);
        ns[r] = (t1.tv_sec - t0.tv_sec) * 1e9 + (t1.tv_nsec - t0.tv_nsec);
    }
    freei(c);
    return 0;
}

#ifdef STEP_MAIN
#include <stdio.h>
/* The same runs as a program, for callgrind: argv = so guid inputs.bin n_steps h interpolate
 * n_p (vr value)... n_in vr... n_out vr...; the inputs file holds (n_steps + 1) x n_in doubles. */
int main(int argc, char **argv) {
    int n_steps = atoi(argv[4]), interp = atoi(argv[6]), a = 7, i, n_p, n_in, n_out;
    double h = atof(argv[5]), ns;
    unsigned p_vr[256], in_vr[256], out_vr[256];
    double p_val[256], *u, *out;
    FILE *f = fopen(argv[3], "rb");
    (void)argc;
    n_p = atoi(argv[a++]);
    for (i = 0; i < n_p; i++) { p_vr[i] = (unsigned)atoi(argv[a++]); p_val[i] = atof(argv[a++]); }
    n_in = atoi(argv[a++]);
    for (i = 0; i < n_in; i++) in_vr[i] = (unsigned)atoi(argv[a++]);
    n_out = atoi(argv[a++]);
    for (i = 0; i < n_out; i++) out_vr[i] = (unsigned)atoi(argv[a++]);
    u = malloc(sizeof(double) * (size_t)(n_steps + 1) * n_in);
    out = malloc(sizeof(double) * (size_t)(n_steps + 1) * n_out);
    if (!f || fread(u, sizeof(double), (size_t)(n_steps + 1) * n_in, f)
        != (size_t)(n_steps + 1) * n_in) return 2;
    fclose(f);
    return step_runs(argv[1], argv[2], n_p, p_vr, p_val, n_in, in_vr, u, n_out, out_vr, out,
                     n_steps, h, interp, 1, &ns);
}
#endif
"""

COUNTED = ("mdl_ode", "mdl_ode_pre", "mdl_out", "mdl_loop", "mdl_residual")


def _counting_shell(text: str) -> str:
    """The shell's source with a counter in every call of a generated function (``call5``
    is the one place they are called from) and ``bench_counts`` to read them."""
    counter = ("static long bench_n[5];\n"
               "void bench_counts(long *n) { int i; for (i = 0; i < 5; i++) n[i] = bench_n[i]; }\n"
               "static void bench_count(CasadiFn f) {\n"
               + "".join(f"    if (f == {name}) bench_n[{i}]++;\n"
                         for i, name in enumerate(COUNTED)) + "}\n")
    anchor = "/* Call a generated CasADi function; 0 (with a message) if it returns non-zero. */"
    if anchor not in text or "    ret = f(c->arg, c->res, c->iw, c->w, 0);" not in text:
        raise RuntimeError("the shell's call5 is not where the benchmark expects it")
    text = text.replace(anchor, counter + anchor, 1)
    return text.replace("    ret = f(c->arg, c->res, c->iw, c->w, 0);",
                        "    bench_count(f);\n    ret = f(c->arg, c->res, c->iw, c->w, 0);", 1)


def _step_library(fmu: Path, folder: Path, counting: bool) -> tuple[ctypes.CDLL, Path]:
    """The FMU's binary (or its sources compiled again with call counters) and the harness."""
    src = folder / (fmu.stem + ("-counting" if counting else ""))
    with zipfile.ZipFile(fmu) as z:
        z.extractall(src)
    so = next((src / "binaries" / "linux64").glob("*.so"))
    cc = find_c_compiler()
    if counting:
        shell = src / "sources" / "fmi2_shell.c"
        shell.write_text(_counting_shell(shell.read_text()))
        so = src / "counting.so"
        flags = [f for f in DEFAULT_BUILD.compiler_flags() if not f.startswith("-flto")]
        config = (src / "sources" / "model_config.h").read_text()
        rk = [] if "RK_ORDER" in config else _rk_flag(fmu)
        subprocess.run([cc, "-shared", "-fPIC", *flags, *rk, "-std=c99", "-I", str(src / "sources"),
                        str(shell), str(src / "sources" / "model_funcs.c"), "-o", str(so), "-lm"],
                       check=True, capture_output=True)
    (src / "step_harness.c").write_text(STEP_HARNESS)
    harness = src / "step_harness.so"
    subprocess.run([cc, "-shared", "-fPIC", "-O2", "-I", str(src / "sources"),
                    str(src / "step_harness.c"), "-o", str(harness), "-ldl"],
                   check=True, capture_output=True)
    lib = ctypes.CDLL(str(harness))
    lib.step_runs.restype = ctypes.c_int
    return lib, so


def _rk_flag(fmu: Path) -> list[str]:
    """``-DRK_ORDER=2`` for an FMU built with the explicit midpoint rule (its XML says so)."""
    with zipfile.ZipFile(fmu) as z:
        xml = z.read("modelDescription.xml").decode()
    return ["-DRK_ORDER=2"] if "midpoint" in xml.lower() or "rk_order=2" in xml.lower() else []


def shell_step_ns(fmu: Path, inputs: np.ndarray, input_names: list[str],
                  output_names: list[str], parameters: dict[str, float], h_s: float,
                  repeats: int = 21) -> dict[str, object]:
    """The whole FMU per communication step (module docstring): ``runs_ns_per_step`` (one
    per run), their median ``step_ns``, ``calls_per_step`` of each generated function and
    ``outputs`` (the last run's, rows = ``inputs``' rows)."""
    from fmpy import read_model_description

    md = read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    u = np.ascontiguousarray(inputs, dtype=float)
    n_steps = len(u) - 1
    out = np.zeros((n_steps + 1, len(output_names)))
    p_names = ["solver_step_s", *parameters]
    p_val = np.array([h_s, *parameters.values()], dtype=float)
    interpolate = bool(md.coSimulation.canInterpolateInputs)

    def uvec(names):
        return (ctypes.c_uint * len(names))(*[vr[n] for n in names])

    def dptr(a):
        return a.ctypes.data_as(ctypes.POINTER(ctypes.c_double))

    result: dict[str, object] = {}
    with tempfile.TemporaryDirectory(prefix="mcatune-step-") as tmp:
        for counting in (False, True):
            lib, so = _step_library(fmu, Path(tmp), counting)
            runs = 1 if counting else repeats
            ns = np.zeros(runs)
            rc = lib.step_runs(str(so).encode(), md.guid.encode(), len(p_names),
                               uvec(p_names), dptr(p_val), len(input_names), uvec(input_names),
                               dptr(u), len(output_names), uvec(output_names), dptr(out),
                               n_steps, ctypes.c_double(h_s), int(interpolate), runs, dptr(ns))
            if rc != 0:
                raise RuntimeError(f"{fmu.name}: the step harness failed ({rc})")
            if counting:
                n = (ctypes.c_long * 5)()
                ctypes.CDLL(str(so)).bench_counts(n)
                result["calls_per_step"] = {k: n[i] / n_steps for i, k in enumerate(COUNTED)}
            else:
                per = ns / n_steps
                result["runs_ns_per_step"] = [float(x) for x in per]
                result["step_ns"] = float(np.median(per))
                result["outputs"] = out.copy()
    return result


def shell_step_runner(fmu: Path, inputs: np.ndarray, input_names: list[str],
                      output_names: list[str], parameters: dict[str, float], h_s: float,
                      folder: Path):
    """A callable that runs the FMU over ``inputs`` once (as :func:`shell_step_ns` does)
    and returns its CPU ns per communication step: the harness compiled and loaded once,
    so that arms can take turns many times in one process (``folder`` keeps the files)."""
    from fmpy import read_model_description

    md = read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    lib, so = _step_library(fmu, folder, False)
    u = np.ascontiguousarray(inputs, dtype=float)
    n_steps = len(u) - 1
    out = np.zeros((n_steps + 1, len(output_names)))
    p_names = ["solver_step_s", *parameters]
    p_val = np.array([h_s, *parameters.values()], dtype=float)
    ns = np.zeros(1)

    def uvec(names):
        return (ctypes.c_uint * len(names))(*[vr[n] for n in names])

    def dptr(a):
        return a.ctypes.data_as(ctypes.POINTER(ctypes.c_double))

    args = (str(so).encode(), md.guid.encode(), len(p_names), uvec(p_names), dptr(p_val),
            len(input_names), uvec(input_names), dptr(u), len(output_names),
            uvec(output_names), dptr(out), n_steps, ctypes.c_double(h_s),
            int(bool(md.coSimulation.canInterpolateInputs)), 1, dptr(ns))

    def run() -> float:
        if lib.step_runs(*args) != 0:
            raise RuntimeError(f"{fmu.name}: the step harness failed")
        return float(ns[0]) / n_steps

    run.keep = (u, out, p_val, ns)  # the arrays the pointers point into
    return run


def shell_step_instructions(fmu: Path, inputs: np.ndarray, input_names: list[str],
                            output_names: list[str], parameters: dict[str, float],
                            h_s: float) -> float | None:
    """Instructions per communication step of the whole FMU (as :func:`shell_step_ns`
    drives it), counted by callgrind (load-independent): a run over ``inputs`` minus a run
    of one step, per step. None without valgrind."""
    import re
    import shutil

    from fmpy import read_model_description

    if not shutil.which("valgrind"):
        return None
    md = read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    params = {"solver_step_s": h_s, **parameters}
    with tempfile.TemporaryDirectory(prefix="mcatune-steps-") as tmp:
        tmp_path = Path(tmp)
        src = tmp_path / "fmu"
        with zipfile.ZipFile(fmu) as z:
            z.extractall(src)
        so = next((src / "binaries" / "linux64").glob("*.so"))
        (tmp_path / "main.c").write_text(STEP_HARNESS)
        exe = tmp_path / "steps"
        subprocess.run([find_c_compiler(), "-O2", "-DSTEP_MAIN", "-I", str(src / "sources"),
                        str(tmp_path / "main.c"), "-o", str(exe), "-ldl"], check=True,
                       capture_output=True)
        data = tmp_path / "inputs.bin"
        np.ascontiguousarray(inputs, dtype=float).tofile(data)
        args = [str(len(params)), *[x for k, v in params.items() for x in (str(vr[k]), repr(v))],
                str(len(input_names)), *[str(vr[n]) for n in input_names],
                str(len(output_names)), *[str(vr[n]) for n in output_names]]
        counts = []
        for n_steps in (len(inputs) - 1, 1):
            proc = subprocess.run(
                ["valgrind", "--tool=callgrind", "--callgrind-out-file=/dev/null", str(exe),
                 str(so), md.guid, str(data), str(n_steps), repr(h_s),
                 str(int(bool(md.coSimulation.canInterpolateInputs))), *args],
                capture_output=True, text=True)
            if proc.returncode != 0:
                raise RuntimeError(f"{fmu.name}: the step program failed: {proc.stderr[-300:]}")
            counts.append(int(re.search(r"Collected : (\d+)", proc.stderr).group(1)))
    return (counts[0] - counts[1]) / (len(inputs) - 2)


def _config(fmu: Path) -> str:
    with zipfile.ZipFile(fmu) as z:
        return z.read("sources/model_config.h").decode()
