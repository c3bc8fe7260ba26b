"""The FMI 2.0 shell of exported FMUs (mcatune/builder/fmi2_shell.c): its state machine,
argument checks, memory and CasADi failures, FMU state and log categories, driven through
fmpy's low-level FMU2Slave in legal and illegal orders (FMI 2.0.4, section 4.2.4)."""

from __future__ import annotations

import ctypes
import json
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
    fmi2CoSimulation,
)
from fmpy.logging import addLoggerProxy

from mcatune.builder import build_fmu, find_c_compiler
from mcatune.builder.model import shell_config_lines, solve_model
from mcatune.fmu.instance import load_model_description

LIBRARY = Path(__file__).parent / "modelica"
ERROR = 3


@pytest.fixture(scope="module")
def fmu_dir(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("shell_fmus")


@pytest.fixture(scope="module")
def second_order(fmu_dir) -> Path:
    return build_fmu("ExporterTests.SecondOrder", LIBRARY, fmu_dir)


@pytest.fixture(scope="module")
def cubic_loop(fmu_dir) -> Path:
    return build_fmu("ShellTests.CubicLoop", LIBRARY, fmu_dir)


_SLAVES: dict[int, Slave] = {}


def _dispatch_log(env, name, status, category, message) -> None:
    """fmpy's logger proxy (which formats the variadic message) keeps one Python logger
    for the process, so every Slave uses this one and it dispatches by the environment."""
    slave = _SLAVES.get(env or 0)
    if slave is not None:
        slave.messages.append((category.decode(), status, message.decode()))


_LOGGER = fmi2CallbackLoggerTYPE(_dispatch_log)


class Slave:
    """An FMU2Slave instantiated with callbacks of its own: a logger that records the
    messages (category, status, text) and a counting allocator."""

    def __init__(self, path: Path, tmp: Path, logging_on: bool = False, fail_at: int = 0):
        self.md = load_model_description(path)
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.messages: list[tuple[str, int, str]] = []
        self.live: set[int] = set()
        self.allocations = 0
        self.fail_at = fail_at
        libc = ctypes.CDLL(None)
        libc.calloc.restype = ctypes.c_void_p
        libc.calloc.argtypes = [ctypes.c_size_t, ctypes.c_size_t]
        libc.free.argtypes = [ctypes.c_void_p]

        def allocate(n, size):
            self.allocations += 1
            if self.allocations == self.fail_at:
                return None
            p = libc.calloc(max(n, 1), max(size, 1))
            self.live.add(p)
            return p

        def free(p):
            if p:
                self.live.discard(p)
                libc.free(p)

        self._keep = (fmi2CallbackAllocateMemoryTYPE(allocate), fmi2CallbackFreeMemoryTYPE(free))
        self.callbacks = fmi2CallbackFunctions()
        self.callbacks.logger = _LOGGER
        self.callbacks.allocateMemory, self.callbacks.freeMemory = self._keep
        key = len(_SLAVES) + 1
        _SLAVES[key] = self
        self.callbacks.componentEnvironment = key
        addLoggerProxy(ctypes.byref(self.callbacks))  # formats the variadic message
        folder = extract(str(path), unzipdir=str(tmp / f"x{id(self)}"))
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=folder,
                             modelIdentifier=self.md.coSimulation.modelIdentifier,
                             instanceName="shell")
        self.logging_on = logging_on

    def instantiate(self) -> Slave:
        self.fmu.instantiate(callbacks=self.callbacks, loggingOn=self.logging_on)
        return self

    def init(self, params=None, inputs=None) -> Slave:
        self.fmu.setReal([self.vr[n] for n in (params or {})], list((params or {}).values()))
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        self.fmu.setReal([self.vr[n] for n in (inputs or {})], list((inputs or {}).values()))
        self.fmu.exitInitializationMode()
        return self

    def get(self, *names: str) -> list[float]:
        return self.fmu.getReal([self.vr[n] for n in names])

    def set(self, **values: float) -> None:
        self.fmu.setReal([self.vr[n] for n in values], list(values.values()))

    def errors(self) -> list[str]:
        return [text for cat, status, text in self.messages if status == ERROR]

    def fails(self, call, *args, match: str = "") -> None:
        """``call(*args)`` returns fmi2Error and logs a message matching ``match``."""
        before = len(self.messages)
        with pytest.raises(FMICallException) as info:
            call(*args)
        assert info.value.status == ERROR
        new = [text for _, status, text in self.messages[before:] if status == ERROR]
        if match:
            assert any(match in text for text in new), (match, new)

    def close(self) -> None:
        self.fmu.freeInstance()


@pytest.fixture
def slave(second_order, tmp_path):
    s = Slave(second_order, tmp_path).instantiate()
    yield s
    s.close()


def test_illegal_call_orders_are_errors_and_lead_to_the_error_state(slave):
    """Each call outside its states is fmi2Error with a message naming the call and the
    state; afterwards only reset (or a saved FMU state) leads on."""
    fmu = slave.fmu
    slave.fails(fmu.doStep, 0.0, 0.1, match="fmi2DoStep: not allowed in state instantiated")
    slave.fails(fmu.doStep, 0.0, 0.1, match="not allowed in state error")
    fmu.reset()
    slave.fails(fmu.exitInitializationMode, match="fmi2ExitInitializationMode: not allowed")
    fmu.reset()
    assert slave.get("w", "w2", "solver_step_s") == [2.0, 4.0, 0.001]  # parameters: known
    slave.fails(fmu.getReal, [slave.vr["w"], slave.vr["y"]],
                match="is an output: not readable in state instantiated")
    fmu.reset()
    fmu.enterInitializationMode()
    slave.fails(fmu.setupExperiment, None, 0.0, match="fmi2SetupExperiment: not allowed in "
                                                      "state initializationMode")
    fmu.reset()
    slave.init()
    slave.fails(fmu.enterInitializationMode, match="not allowed in state stepComplete")
    fmu.reset()
    slave.init()
    fmu.doStep(0.0, 0.1)
    slave.fails(fmu.doStep, 0.0, 0.1, match="t = 0 but the FMU is at 0.1")
    fmu.reset()
    slave.init()
    slave.fails(fmu.doStep, 0.0, -0.1, match="step size must be > 0")
    fmu.reset()
    slave.init()
    slave.fails(fmu.fmi2CancelStep, fmu.component, match="nothing to cancel")


def test_terminate_and_reset_check_their_state(slave):
    fmu = slave.fmu
    slave.fails(fmu.terminate, match="fmi2Terminate: not allowed in state instantiated")
    fmu.reset()
    fmu.enterInitializationMode()
    slave.fails(fmu.terminate, match="not allowed in state initializationMode")
    fmu.reset()
    slave.init(inputs={"u": 1.0})
    for k in range(10):
        fmu.doStep(0.1 * k, 0.1)
    first = slave.get("y", "y_rate")
    fmu.terminate()
    assert slave.get("y", "y_rate") == first  # outputs stay readable when terminated
    slave.fails(fmu.terminate, match="not allowed in state terminated")
    slave.fails(fmu.doStep, 1.0, 0.1, match="not allowed in state error")
    fmu.reset()  # from the error state
    slave.init(inputs={"u": 1.0})
    for k in range(10):
        fmu.doStep(0.1 * k, 0.1)
    assert slave.get("y", "y_rate") == first
    fmu.terminate()
    fmu.reset()  # from terminated
    slave.init(inputs={"u": 1.0})
    assert slave.get("y") == [0.0]


def test_set_real_checks_every_reference_before_writing_any(slave):
    fmu = slave.fmu
    slave.init()
    before = slave.get("w", "zeta", "u")
    slave.fails(fmu.setReal, [slave.vr["w"], slave.vr["zeta"], slave.vr["y"]], [5.0, 0.2, 1.0],
                match="is an output")
    assert slave.get("w", "zeta", "u") == before  # nothing written, read in the error state
    fmu.reset()
    slave.init()
    slave.fails(fmu.setReal, [slave.vr["u"], slave.vr["w2"]], [3.0, 1.0],
                match="is a calculated parameter")
    assert slave.get("u") == before[2:]
    fmu.reset()
    slave.init()
    slave.fails(fmu.setReal, [slave.vr["w"], 10_000], [5.0, 1.0],
                match="unknown value reference 10000")
    assert slave.get("w") == before[:1]
    fmu.reset()
    slave.init()
    slave.fails(fmu.fmi2SetRealInputDerivatives, fmu.component,
                (ctypes.c_uint * 2)(slave.vr["u"], slave.vr["w"]), 2, (ctypes.c_int * 2)(1, 1),
                (ctypes.c_double * 2)(1.0, 1.0), match="only first derivatives of inputs")


def test_a_fixed_parameter_is_refused_after_initialisation(slave):
    """solver_step_s is fixed: settable while instantiated or initialising, an error (with
    nothing of the call written) once the FMU steps."""
    fmu = slave.fmu
    slave.set(solver_step_s=0.002)
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    slave.set(solver_step_s=0.004)
    fmu.exitInitializationMode()
    assert slave.get("solver_step_s") == [0.004]
    slave.set(w=3.0)  # tunable: allowed while stepping
    slave.fails(fmu.setReal, [slave.vr["w"], slave.vr["solver_step_s"]], [4.0, 0.01],
                match="solver_step_s (value reference 0) is a fixed parameter")
    assert slave.get("w", "solver_step_s") == [3.0, 0.004]


def _recompile(fmu: Path, out: Path, edit) -> Path:
    """The FMU rebuilt from its own sources/ after ``edit(sources_dir)``, compiled as the
    exporter compiles (a fault injected into the generated code, or a configuration the
    exporter does not write yet)."""
    work = out.parent / f"{out.stem}-src"
    with zipfile.ZipFile(fmu) as zf:
        zf.extractall(work)
    src = work / "sources"
    edit(src)
    ident = load_model_description(fmu).coSimulation.modelIdentifier
    subprocess.run([find_c_compiler(), "-shared", "-fPIC", "-O2", "-fno-math-errno",
                    "-fvisibility=hidden", "-std=c99", "-I", str(src), str(src / "fmi2_shell.c"),
                    str(src / "model_funcs.c"), "-o",
                    str(work / "binaries" / "linux64" / f"{ident}.so"), "-lm"],
                   check=True, capture_output=True)
    with zipfile.ZipFile(out, "w") as zf:
        for path in sorted(work.rglob("*")):
            if path.is_file():
                zf.write(path, path.relative_to(work).as_posix())
    shutil.rmtree(work)
    return out


def _with_fixed_flags(lines: list[str]):
    def edit(src: Path) -> None:
        config = src / "model_config.h"
        text = config.read_text()
        if "HAVE_P_FIXED" not in text:  # the build does not write them (yet)
            config.write_text(text.replace("#endif", "\n".join(lines) + "\n#endif"))
    return edit


@pytest.mark.slow
def test_a_numerical_parameter_is_fixed_after_initialisation(fmu_dir, tmp_path):
    """A "Numerical:" parameter is declared fixed and, with model.shell_config_lines in
    model_config.h, refused by fmi2SetReal once the FMU steps; a tunable one is not."""
    built = build_fmu("ShellTests.Numerical", LIBRARY, fmu_dir)
    by_name = {v.name: v for v in load_model_description(built).modelVariables}
    assert (by_name["tau"].variability, by_name["k"].variability) == ("fixed", "tunable")
    lines = shell_config_lines(solve_model(LIBRARY, "ShellTests.Numerical"))
    flags = {v.name: v for v in solve_model(LIBRARY, "ShellTests.Numerical").params}
    assert list(flags) == ["k", "tau"] and lines[1].endswith("{0, 1};")
    path = _recompile(built, tmp_path / "Numerical.fmu", _with_fixed_flags(lines))
    s = Slave(path, tmp_path).instantiate()
    try:
        s.set(tau=0.2)
        s.init(inputs={"u": 1.0})
        s.set(k=2.0)
        s.fails(s.fmu.setReal, [s.vr["k"], s.vr["tau"]], [3.0, 0.5],
                match="value reference 2 is a fixed parameter")
        assert s.get("k", "tau") == [2.0, 0.2]
    finally:
        s.close()


def test_outputs_in_initialisation_mode_are_those_of_the_initial_state(fmu_dir, tmp_path):
    """x(0) = 2a by an initial equation; y = atan2(x, 1) + asin(0.1 x / (1 + |x|)) read in
    initialisation mode follows a, also when a is changed there, and equals the value after
    fmi2ExitInitializationMode bit for bit."""
    path = build_fmu("ExporterTests.InitialEquation", LIBRARY, fmu_dir)
    s = Slave(path, tmp_path).instantiate()

    def expected(a):
        x0 = 2 * a
        return np.arctan2(x0, 1) + np.arcsin(0.1 * x0 / (1 + abs(x0)))

    try:
        s.set(a=0.8)
        s.fmu.setupExperiment(startTime=0.0)
        s.fmu.enterInitializationMode()
        assert s.get("y")[0] == pytest.approx(expected(0.8), rel=1e-14)
        s.set(a=-1.3)
        in_init = s.get("y")[0]
        assert in_init == pytest.approx(expected(-1.3), rel=1e-14)
        s.fmu.exitInitializationMode()
        assert s.get("y")[0] == in_init
    finally:
        s.close()


@pytest.mark.slow
def test_outputs_of_a_loop_in_initialisation_mode_solve_the_loop(cubic_loop, tmp_path):
    s = Slave(cubic_loop, tmp_path).instantiate()
    try:
        s.set(a=2.0)
        s.fmu.setupExperiment(startTime=0.0)
        s.fmu.enterInitializationMode()
        y = s.get("y")[0]
        assert y**3 + 2.0 * y == pytest.approx(0.5, abs=1e-9)  # x(0) = 0.5; Newton's tolerance
        s.fmu.exitInitializationMode()
        assert s.get("y")[0] == y
    finally:
        s.close()


def _run(s: Slave, t0: float, n: int, h: float = 0.01) -> np.ndarray:
    out = []
    for k in range(n):
        s.set(u=1.0 + np.sin(3.0 * (t0 + k * h)))
        s.fmu.doStep(t0 + k * h, h)
        out.append(s.get("y")[0])
    return np.array(out)


def test_fmu_state_restores_data_warm_start_and_state_machine(cubic_loop, tmp_path):
    """A state saved mid-run (with the Newton warm-start history) replays the rest of the
    run bit for bit, directly and through serialisation; a state saved before
    initialisation brings the state machine back there."""
    md = load_model_description(cubic_loop)
    assert md.coSimulation.canGetAndSetFMUstate and md.coSimulation.canSerializeFMUstate
    s = Slave(cubic_loop, tmp_path).instantiate()
    try:
        fmu = s.fmu
        before_init = fmu.getFMUstate()
        s.init({"a": 1.5})
        first = _run(s, 0.0, 50)
        mid = fmu.getFMUstate()
        rest = _run(s, 0.5, 50)
        fmu.setFMUstate(mid)
        np.testing.assert_array_equal(_run(s, 0.5, 50), rest)
        copy = fmu.deSerializeFMUstate(fmu.serializeFMUstate(mid))
        fmu.setFMUstate(copy)
        np.testing.assert_array_equal(_run(s, 0.5, 50), rest)
        fmu.setFMUstate(before_init)
        s.fails(fmu.doStep, 0.0, 0.01, match="not allowed in state instantiated")
        fmu.setFMUstate(before_init)  # also from the error state
        s.init({"a": 1.5})
        np.testing.assert_array_equal(_run(s, 0.0, 50), first)
        for state in (before_init, mid, copy):
            fmu.freeFMUstate(state)
    finally:
        s.close()
    assert s.live == set()  # every FMU state and the instance freed


def test_serialized_fmu_states_are_checked(cubic_loop, second_order, tmp_path):
    """A serialised state of the wrong size, garbage of the right size or a state of
    another model is refused with a message."""
    s = Slave(cubic_loop, tmp_path).instantiate()
    other = Slave(second_order, tmp_path).instantiate()
    try:
        s.init()
        data = s.fmu.serializeFMUstate(s.fmu.getFMUstate())
        s.fails(s.fmu.deSerializeFMUstate, data + b"\0", match=f"expected {len(data)}")
        s.fmu.reset()
        s.fails(s.fmu.deSerializeFMUstate, data[:-1], match=f"expected {len(data)}")
        s.fmu.reset()
        s.fails(s.fmu.deSerializeFMUstate, bytes(len(data)), match="not a state of this FMU")
        s.fmu.reset()
        guid = s.md.guid.encode()
        assert guid in data
        s.fails(s.fmu.deSerializeFMUstate, data.replace(guid, guid[::-1]),
                match="not a state of this FMU")  # a state of another build of the model
        other.init()
        other.fails(other.fmu.deSerializeFMUstate, data, match="expected")  # another model
    finally:
        s.close()
        other.close()


def test_log_categories_are_declared_and_honoured(second_order, tmp_path):
    md = load_model_description(second_order)
    assert [c.name for c in md.logCategories] == ["logStatusError", "logFmiCall"]
    s = Slave(second_order, tmp_path).instantiate()
    try:
        fmu = s.fmu
        s.init()
        fmu.doStep(0.0, 0.1)
        assert [m for m in s.messages if m[0] == "logFmiCall"] == []  # loggingOn false
        fmu.setDebugLogging(True, ["logFmiCall"])
        fmu.doStep(0.1, 0.1)
        assert ("logFmiCall", 0, "fmi2DoStep") in s.messages
        fmu.setDebugLogging(False, ["logStatusError"])
        count = len(s.messages)
        with pytest.raises(FMICallException):
            fmu.doStep(0.0, 0.1)  # wrong time: an error, not logged
        assert [m for m in s.messages[count:] if m[0] == "logStatusError"] == []
        fmu.reset()
        fmu.setDebugLogging(False, [])  # all off
        count = len(s.messages)
        s.init()
        assert s.messages[count:] == []
        s.fails(fmu.setDebugLogging, True, ["logNope"])
        fmu.reset()
        fmu.setDebugLogging(True, ["logStatusError"])
        s.fails(fmu.setDebugLogging, True, ["logNope"], match='unknown log category "logNope"')
    finally:
        s.close()
    logged = Slave(second_order, tmp_path, logging_on=True).instantiate()
    try:
        logged.init()
        assert ("logFmiCall", 0, "fmi2EnterInitializationMode") in logged.messages
    finally:
        logged.close()


def test_instantiate_survives_every_failed_allocation(second_order, tmp_path):
    """allocateMemory returning NULL at any of fmi2Instantiate's allocations: NULL with a
    message, and everything allocated before is freed."""
    probe = Slave(second_order, tmp_path).instantiate()
    n_alloc = probe.allocations
    probe.close()
    assert probe.live == set() and n_alloc >= 6
    for k in range(1, n_alloc + 1):
        s = Slave(second_order, tmp_path, fail_at=k)
        component = s.fmu.fmi2Instantiate(b"shell", fmi2CoSimulation, s.md.guid.encode(), b"",
                                          ctypes.byref(s.callbacks), 0, 0)
        assert component is None
        assert any("out of memory" in text for text in s.errors()), k
        assert s.live == set(), k
        s.fmu.freeLibrary()


def _fault(function: str, condition: str, code: int):
    """An edit of model_funcs.c: the generated ``function`` returns ``code`` when
    ``condition`` (C, over its ``arg``) holds."""
    def edit(src: Path) -> None:
        funcs = src / "model_funcs.c"
        text = funcs.read_text()
        head = (f"CASADI_SYMBOL_EXPORT int {function}(const casadi_real** arg, casadi_real** res, "
                "casadi_int* iw, casadi_real* w, int mem){\n")
        assert head in text
        funcs.write_text(text.replace(head, f"{head}  if ({condition}) return {code};\n"))
    return edit


@pytest.mark.parametrize(("function", "condition", "code"), [
    ("mdl_ode", "arg[3][0] > 0.55", 7),  # t > 0.55 s: the step from 0.5
    ("mdl_out", "arg[1][0] > 10.0", 5),  # u > 10
    ("mdl_derive", "arg[0][0] < 0.0", 3),  # w < 0
    ("mdl_init", "arg[0][0] < -50.0", 4),  # u < -50
])
def test_a_failing_generated_function_is_an_error_with_a_message(second_order, tmp_path,
                                                                  function, condition, code):
    path = _recompile(second_order, tmp_path / f"{function}.fmu",
                      _fault(function, condition, code))
    s = Slave(path, tmp_path).instantiate()
    message = f"the generated function {function} returned {code}"
    try:
        fmu = s.fmu
        if function == "mdl_init":
            fmu.setupExperiment(startTime=0.0)
            fmu.enterInitializationMode()
            s.set(u=-60.0)
            s.fails(fmu.exitInitializationMode, match=message)
            return
        s.init()
        if function == "mdl_ode":
            for k in range(5):
                fmu.doStep(0.1 * k, 0.1)
            s.fails(fmu.doStep, 0.5, 0.1, match=f"{message} at t = 0.5")
        elif function == "mdl_out":
            s.set(u=20.0)
            s.fails(fmu.getReal, [s.vr["y"]], match=message)
        else:
            s.set(w=-1.0)
            s.fails(fmu.getReal, [s.vr["w2"]], match=message)
        s.fails(fmu.doStep, 0.0, 0.1, match="not allowed in state error")
        fmu.reset()  # the instance recovers
        s.init()
        fmu.doStep(0.0, 0.1)
    finally:
        s.close()


@pytest.mark.slow
def test_rk_order_default_does_not_depend_on_loop_tol(second_order, tmp_path):
    """A build that sets LOOP_TOL still integrates with RK4 unless RK_ORDER says otherwise
    (the default used to sit inside #ifndef LOOP_TOL)."""
    def define(flags: str):
        def edit(src: Path) -> None:
            shell = src / "fmi2_shell.c"
            shell.write_text(flags + "\n" + shell.read_text())
        return edit

    outs = {}
    for tag, flags in (("default", ""), ("tol", "#define LOOP_TOL 1e-12"),
                       ("rk2", "#define LOOP_TOL 1e-12\n#define RK_ORDER 2")):
        path = _recompile(second_order, tmp_path / f"{tag}.fmu", define(flags))
        s = Slave(path, tmp_path).instantiate()
        try:
            s.init({"solver_step_s": 0.01})
            outs[tag] = np.array([(s.set(u=np.sin(0.1 * k)), s.fmu.doStep(0.1 * k, 0.1),
                                   s.get("y")[0])[2] for k in range(50)])
        finally:
            s.close()
    np.testing.assert_array_equal(outs["tol"], outs["default"])
    assert 0 < np.abs(outs["rk2"] - outs["default"]).max() < 1e-3


NULL_SCRIPT = r"""
import ctypes, json, sys
from fmpy import extract
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave
from fmpy.model_description import read_model_description
path = sys.argv[1]
md = read_model_description(path)
fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(path),
                modelIdentifier=md.coSimulation.modelIdentifier)
fmu.instantiate()
c = fmu.component
vr = (ctypes.c_uint * 1)(1)
val = (ctypes.c_double * 1)(1.0)
order = (ctypes.c_int * 1)(1)
state = ctypes.c_void_p()
size = ctypes.c_size_t()
calls = {
    "SetupExperiment": lambda k: fmu.fmi2SetupExperiment(k, 0, 0.0, 0.0, 0, 0.0),
    "EnterInitializationMode": lambda k: fmu.fmi2EnterInitializationMode(k),
    "ExitInitializationMode": lambda k: fmu.fmi2ExitInitializationMode(k),
    "Terminate": lambda k: fmu.fmi2Terminate(k),
    "Reset": lambda k: fmu.fmi2Reset(k),
    "SetDebugLogging": lambda k: fmu.fmi2SetDebugLogging(k, 1, 0, None),
    "GetReal": lambda k: fmu.fmi2GetReal(k, vr, 1, val),
    "SetReal": lambda k: fmu.fmi2SetReal(k, vr, 1, val),
    "GetInteger": lambda k: fmu.fmi2GetInteger(k, vr, 1, (ctypes.c_int * 1)()),
    "SetRealInputDerivatives": lambda k: fmu.fmi2SetRealInputDerivatives(k, vr, 1, order, val),
    "GetRealOutputDerivatives": lambda k: fmu.fmi2GetRealOutputDerivatives(k, vr, 1, order,
                                                                           val),
    "DoStep": lambda k: fmu.fmi2DoStep(k, 0.0, 0.1, 1),
    "CancelStep": lambda k: fmu.fmi2CancelStep(k),
    "GetFMUstate": lambda k: fmu.fmi2GetFMUstate(k, ctypes.byref(state)),
    "SetFMUstate": lambda k: fmu.fmi2SetFMUstate(k, state),
    "FreeFMUstate": lambda k: fmu.fmi2FreeFMUstate(k, ctypes.byref(state)),
    "SerializedFMUstateSize": lambda k: fmu.fmi2SerializedFMUstateSize(k, state,
                                                                       ctypes.byref(size)),
    "GetRealStatus": lambda k: fmu.fmi2GetRealStatus(k, 2, ctypes.byref(ctypes.c_double())),
}
status = {}
for name, call in calls.items():
    try:
        call(None)
        status[name] = 0
    except FMICallException as exc:
        status[name] = exc.status
fmu.fmi2FreeInstance(None)
# NULL arguments on a live instance
args = {}
fmu.setupExperiment(startTime=0.0)
fmu.enterInitializationMode()
fmu.exitInitializationMode()
for name, call in {
    "GetReal(vr=NULL)": lambda: fmu.fmi2GetReal(c, None, 1, val),
    "GetReal(value=NULL)": lambda: fmu.fmi2GetReal(fmu.component, vr, 1, None),
    "SetReal(value=NULL)": lambda: fmu.fmi2SetReal(fmu.component, vr, 1, None),
    "GetFMUstate(NULL)": lambda: fmu.fmi2GetFMUstate(fmu.component, None),
    "SetFMUstate(NULL)": lambda: fmu.fmi2SetFMUstate(fmu.component, None),
    "SerializedFMUstateSize(NULL)": lambda: fmu.fmi2SerializedFMUstateSize(fmu.component,
                                                                           None, None),
    "SetDebugLogging(categories=NULL)": lambda: fmu.fmi2SetDebugLogging(fmu.component, 1, 2,
                                                                        None),
}.items():
    fmu.reset()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    try:
        call()
        args[name] = 0
    except FMICallException as exc:
        args[name] = exc.status
fmu.freeInstance()
print(json.dumps({"null_component": status, "null_arguments": args}))
"""


def test_null_component_and_null_arguments_are_errors_and_the_process_survives(second_order):
    proc = subprocess.run([sys.executable, "-c", NULL_SCRIPT, str(second_order)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    assert len(result["null_component"]) == 18
    assert set(result["null_component"].values()) == {ERROR}, result["null_component"]
    assert len(result["null_arguments"]) == 7
    assert set(result["null_arguments"].values()) == {ERROR}, result["null_arguments"]


ORDER_MODEL = """within OrderTests;
model {name}
  input Real u;
  output Real y;
  parameter Real k = 3;
  Real x(start = 1, fixed = true);
equation
  der(x) = -k*x + u;
  y = x;
{annotation}end {name};
"""


@pytest.mark.slow
def test_a_model_declares_its_integration_order(tmp_path):
    """annotation(__MCATune(rkOrder = 2)) in the model's own file selects the explicit
    midpoint rule for its default build: one step of der(x) = -k x from x = 1 gives the
    methods' stability polynomials (1 + z + z^2/2 against RK4's to z^4/24, z = -k h); an
    explicit BuildOptions.rk_order overrides it; another order is refused, naming the
    file."""
    from mcatune.builder import BuildOptions
    from mcatune.builder.build import declared_rk_order
    from mcatune.errors import ExportError
    from mcatune.fmu.instance import FmuInstance
    from mcatune.fmu.master import run_single

    lib = tmp_path / "lib"
    (lib / "OrderTests").mkdir(parents=True)
    (lib / "OrderTests" / "package.mo").write_text("package OrderTests\nend OrderTests;\n")
    for name, annotation in (("Declared", "  annotation(__MCATune(rkOrder = 2));\n"),
                             ("Plain", ""), ("Bad", "  annotation(__MCATune(rkOrder = 3));\n")):
        (lib / "OrderTests" / f"{name}.mo").write_text(
            ORDER_MODEL.format(name=name, annotation=annotation))
    assert declared_rk_order("OrderTests.Declared", lib) == 2
    assert declared_rk_order("OrderTests.Plain", lib) is None
    with pytest.raises(ExportError, match=r"Bad\.mo.*must be 2 or 4"):
        declared_rk_order("OrderTests.Bad", lib)
    z = -3.0 * 0.1
    rk2, rk4 = 1 + z + z**2 / 2, 1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24
    for model, options, expected, method in (
            ("OrderTests.Declared", None, rk2, "Explicit midpoint (RK2)"),
            ("OrderTests.Plain", None, rk4, "RK4"),
            ("OrderTests.Declared", BuildOptions(rk_order=4), rk4, "RK4")):
        out = tmp_path / f"{model}-{options}"
        path = build_fmu(model, lib, out, **({"options": options} if options else {}))
        md = load_model_description(path)
        step = next(v for v in md.modelVariables if v.name == "solver_step_s")
        assert step.description.startswith(method + " sub-step")
        with FmuInstance(path) as inst:
            inst.reset_and_initialize({"solver_step_s": 0.1}, {"u": 0.0})
            y = run_single(inst, np.array([0.0, 0.1]), np.zeros((2, 1)), ["u"], ["y"])
        assert y[1, 0] == pytest.approx(expected, rel=1e-14)


def test_a_declared_order_is_inherited_through_extends_and_an_unreadable_one_refused(tmp_path):
    """A class without its own annotation integrates as the class it extends (an exported
    tuned set, ``extends MCATune.ClassicalWashout(...)``, as its parent); one that has none
    up its chain gets None (the builder's RK4); an __MCATune annotation in another form is
    refused, naming the file, instead of silently becoming RK4."""
    from mcatune.builder.build import declared_rk_order
    from mcatune.errors import ExportError

    (tmp_path / "Pkg").mkdir()
    (tmp_path / "Pkg" / "Base.mo").write_text(
        "within Pkg;\nmodel Base\n  parameter Real k = 1;\n"
        "  annotation(__MCATune(rkOrder = 2));\nend Base;\n")
    (tmp_path / "Pkg" / "Plain.mo").write_text("within Pkg;\nmodel Plain\nend Plain;\n")
    (tmp_path / "Tuned.mo").write_text(
        "model Tuned \"a tuned set\"\n  // Exported\n  extends Pkg.Base(\n    k = 2.0\n  );\n"
        "end Tuned;\n")
    (tmp_path / "Other.mo").write_text("model Other\n  extends Pkg.Plain;\nend Other;\n")
    (tmp_path / "Odd.mo").write_text("model Odd\n  annotation(__MCATune(order = 2));\nend Odd;\n")
    assert declared_rk_order("Pkg.Base", tmp_path) == 2
    assert declared_rk_order("Tuned", tmp_path) == 2
    assert declared_rk_order("Other", tmp_path) is None
    with pytest.raises(ExportError, match="Odd.mo"):
        declared_rk_order("Odd", tmp_path)
    assert declared_rk_order("MCATune.ClassicalWashout") == 2  # the project's own declaration
