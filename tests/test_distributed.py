"""A real dask cluster on loopback: ``dask scheduler`` and ``dask worker`` processes.

The scheduler and two workers are started with the ``dask`` CLI as subprocesses (each in a
temporary working directory of its own, each in its own process group, killed at the end
whatever happens). The workers run in a mount namespace of their own (``unshare -m``)
in which the coordinator's file folder is covered by an empty tmpfs: they cannot see the
FMUs and traces the coordinator names, so a run that works got them shipped
(:meth:`mcatune.tuning.dask_executor.DaskExecutor.shipment`). Then: a crashing task and a
task that kills every dask worker it lands on (allowed-failures); a real tuning through
``mcatune tune --scheduler`` with a worker killed (SIGKILL to its process group) while it
runs an evaluation, against a serial run of the same config; a cluster left without
workers.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from analytic_spec import AnalyticSpec

from mcatune.builder import ensure_fmu
from mcatune.conventions import G
from mcatune.errors import ConfigError
from mcatune.fmu.instance import pid_alive
from mcatune.runs.layout import EVALUATIONS_FILE
from mcatune.runs.run import Run
from mcatune.runs.tune_config import TuneConfig
from mcatune.signals.traces import save_trace, trace_from_arrays
from mcatune.tuning.dask_executor import SHIPPED_DIR, DaskExecutor, spec_paths
from mcatune.tuning.optimizers.testfunctions import sphere

BIN = Path(sys.executable).parent
START_TIMEOUT_S = 60.0


class Cluster:
    """A ``dask scheduler`` and named ``dask worker`` processes under ``root``; the workers
    cannot see ``hidden`` (an empty tmpfs over it in their mount namespace). With ``tls``
    (the ``--tls-ca-file``, ``--tls-cert``, ``--tls-key`` options) every process speaks
    TLS only."""

    def __init__(self, root: Path, hidden: Path, tls: list[str] | None = None) -> None:
        self.root, self.hidden, self.tls = root, hidden, list(tls or [])
        self.procs: dict[str, subprocess.Popen] = {}
        self.address = ""

    def _start(self, name: str, args: list[str]) -> subprocess.Popen:
        cwd = self.root / name
        cwd.mkdir()
        log = open(cwd / "log.txt", "w")
        env = {k: v for k, v in os.environ.items() if not k.startswith("DASK_")}
        tests = str(Path(__file__).resolve().parent)  # the workers unpickle analytic_spec's
        env["PYTHONPATH"] = os.pathsep.join(filter(None, [tests, env.get("PYTHONPATH")]))
        proc = subprocess.Popen(args, cwd=cwd, stdout=log, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL, env=env, start_new_session=True)
        log.close()
        self.procs[name] = proc
        return proc

    def log(self, name: str) -> str:
        return (self.root / name / "log.txt").read_text()

    def start_scheduler(self) -> str:
        protocol = ["--protocol", "tls", *self.tls] if self.tls else []
        self._start("scheduler", [str(BIN / "dask"), "scheduler", "--host", "127.0.0.1",
                                  "--port", "0", "--no-dashboard", *protocol])
        deadline = time.monotonic() + START_TIMEOUT_S
        while time.monotonic() < deadline:
            found = re.search(r"Scheduler at:\s+((?:tcp|tls)://127\.0\.0\.1:\d+)",
                              self.log("scheduler"))
            if found:
                self.address = found.group(1)
                return self.address
            assert self.procs["scheduler"].poll() is None, self.log("scheduler")
            time.sleep(0.1)
        raise AssertionError(f"the scheduler did not start:\n{self.log('scheduler')}")

    def start_worker(self, name: str) -> None:
        """``dask worker ADDRESS --nworkers 1 --nthreads 1`` in its own folder, with the
        coordinator's folder hidden (``unshare -m``, then an empty tmpfs over it)."""
        cwd = self.root / name
        worker = [str(BIN / "dask"), "worker", self.address, "--nworkers", "1",
                  "--nthreads", "1", "--name", name, "--no-dashboard",
                  "--local-directory", str(cwd / "local"), *self.tls]
        script = f'mount -t tmpfs none "{self.hidden}" && exec "$@"'
        self._start(name, ["unshare", "-m", "--propagation", "private", "sh", "-c", script,
                           "sh", *worker])

    def kill(self, name: str) -> None:
        """SIGKILL the process group of ``name`` (the CLI, its nanny and its worker)."""
        proc = self.procs.pop(name)
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        proc.wait()

    def close(self) -> None:
        for name in list(self.procs):
            self.kill(name)


@pytest.fixture(scope="module")
def hidden(tmp_path_factory) -> Path:
    """The coordinator's files: the FMUs and traces the tests name live here."""
    return tmp_path_factory.mktemp("coordinator-files")


@pytest.fixture(scope="module")
def cluster(tmp_path_factory, hidden):
    c = Cluster(tmp_path_factory.mktemp("cluster"), hidden)
    try:
        c.start_scheduler()
        for name in ("w1", "w2"):
            c.start_worker(name)
        yield c
    finally:
        c.close()


def _executor(cluster: Cluster, n: int = 2, **options) -> DaskExecutor:
    ex = DaskExecutor(cluster.address, **options)
    ex.client.wait_for_workers(n, timeout=START_TIMEOUT_S)
    return ex


def _local_dirs(ex: DaskExecutor) -> dict[str, str]:
    """Each live worker's local directory, by address (a worker just lost is left out)."""
    return ex.client.run(lambda dask_worker: str(Path(dask_worker.local_directory).resolve()),
                         on_error="ignore")


@pytest.mark.slow
def test_the_workers_cannot_see_the_coordinators_files(cluster, hidden):
    (hidden / "visible_here.txt").write_text("x")
    with _executor(cluster) as ex:
        seen = ex.client.run(lambda: sorted(os.listdir(str(hidden))))
        cwds = ex.client.run(os.getcwd)
    assert list(seen.values()) == [[], []]
    assert sorted(Path(c).name for c in cwds.values()) == ["w1", "w2"]


@pytest.mark.slow
def test_files_are_shipped_once_and_used_from_the_workers_own_folders(cluster, hidden):
    """The tasks read the data file from their worker's local directory (its sha256 as
    the coordinator's); after the coordinator's copy is deleted, a worker started anew
    (its process killed, its nanny starting another, with a new local directory) still
    gets the file."""
    data = hidden / "shipped.bin"
    data.write_bytes(os.urandom(100_000))
    sha = hashlib.sha256(data.read_bytes()).hexdigest()
    spec = AnalyticSpec("sphere", sleep_s=0.05, data_file=data)
    assert spec_paths(spec) == [str(data)]
    X = np.arange(8.0).reshape(-1, 1)
    with _executor(cluster) as ex:
        dirs = _local_dirs(ex)
        first = ex.map(spec, X)
        data.unlink()
        pids = ex.client.run(os.getpid)
        victim = sorted(pids)[0]
        os.kill(pids[victim], signal.SIGKILL)  # the worker process, not its nanny
        deadline = time.monotonic() + START_TIMEOUT_S
        new_dirs = _local_dirs(ex)
        while (len(new_dirs) < 2 or dirs[victim] in new_dirs.values()) \
                and time.monotonic() < deadline:
            time.sleep(0.2)
            new_dirs = _local_dirs(ex)
        assert dirs[victim] not in new_dirs.values() and len(new_dirs) == 2  # a new worker
        second = ex.map(spec, X)
    for results, folders in ((first, dirs), (second, new_dirs)):
        assert [r.value["fitness"] for r in results] == [sphere(x) for x in X]
        used = {r.value["data_path"] for r in results}
        assert {r.value["data_sha256"] for r in results} == {sha}
        assert all(Path(p).name == "shipped.bin" and Path(p).parent.name == sha
                   and Path(p).parent.parent.name == SHIPPED_DIR for p in used)
        assert {str(Path(p).parents[2]) for p in used} == set(folders.values())


@pytest.mark.slow
def test_a_crashing_task_is_a_failed_evaluation_and_no_dask_worker_is_lost(cluster):
    X = np.array([[0.5], [3.0], [0.1], [0.2]])  # sphere: 0.25, 9 (crashes), 0.01, 0.04
    with _executor(cluster) as ex:
        before = ex.client.run(os.getpid)
        results = ex.map(AnalyticSpec("sphere", crash_above=5.0), X)
        after = ex.client.run(os.getpid)
    assert [r.failure for r in results] == [None, "crash", None, None]
    assert results[1].error == "worker crashed with SIGSEGV"  # as the local executors say
    assert [results[i].value["fitness"] for i in (0, 2, 3)] == [sphere(X[i]) for i in (0, 2, 3)]
    assert after == before  # the crash was the isolated process's, not the dask worker's


def test_an_isolated_process_killed_once_is_retried_and_its_set_not_failed(cluster, tmp_path):
    """The evaluation process of one set is SIGKILLed (from outside, as far as the set is
    concerned) the first time it runs: the set is run again, on the other dask worker,
    and recorded with its value, not as a failure (issue 24, item 7); the dask workers
    themselves live on."""
    marker = tmp_path / "killed-once"  # the workers see tmp_path (only `hidden` is covered)
    X = np.array([[0.5], [3.0], [0.1], [0.2]])
    spec = AnalyticSpec("sphere", kill_once_above=5.0, kill_once_marker=str(marker))
    with _executor(cluster) as ex:
        before = ex.client.run(os.getpid)
        results = ex.map(spec, X)
        after = ex.client.run(os.getpid)
    assert marker.exists()  # it was killed once
    assert [r.failure for r in results] == [None] * 4
    assert [r.value["fitness"] for r in results] == [sphere(x) for x in X]
    assert after == before


@pytest.mark.slow
def test_a_task_that_kills_every_worker_it_runs_on_fails_after_allowed_failures(cluster):
    """The task SIGKILLs its dask worker (a stand-in for a fault that takes a worker down):
    dask runs it again elsewhere until allowed-failures (1) is used up, then it is a
    failed evaluation; the nannies restart the workers, the other tasks succeed, and
    the scheduler charged exactly that task's two runs (no other task was on the killed
    workers: one task per worker thread at a time)."""
    X = np.array([[0.5], [3.0], [0.1], [0.2], [0.3], [0.4]])
    with _executor(cluster) as ex:
        assert ex.client.run_on_scheduler(lambda dask_scheduler:
                                          dask_scheduler.allowed_failures) == 1
        suspicious = _suspicious(ex)
        results = ex.map(AnalyticSpec("sphere", kill_parent_above=5.0), X)
        assert _suspicious(ex) - suspicious >= 2
        ex.client.wait_for_workers(2, timeout=START_TIMEOUT_S)  # restarted by the nannies
        again = ex.map(AnalyticSpec("sphere"), X)
    assert [r.failure for r in results] == [None, "crash", None, None, None, None]
    assert results[1].error == "2 dask workers died while running it (allowed-failures = 1)"
    assert [r.value["fitness"] for i, r in enumerate(results) if i != 1] == \
        [sphere(x) for i, x in enumerate(X) if i != 1]
    assert [r.value["fitness"] for r in again] == [sphere(x) for x in X]


def _suspicious(ex: DaskExecutor) -> int:
    """How many times the scheduler saw a worker die under one of our tasks, in total."""
    return ex.client.run_on_scheduler(lambda dask_scheduler: sum(
        p.suspicious for name, p in dask_scheduler.task_prefixes.items() if "dask_task" in name))


# --- a real tuning through the CLI ---------------------------------------------------------

FREE = ["ta_scale_x", "ta_scale_y"]


@pytest.fixture(scope="module")
def tuning_files(hidden) -> Path:
    """The FMUs and a 40-s trace in the coordinator's (hidden) folder, and a config there
    naming them by relative path: CMA-ES, 2 free parameters, 36 evaluations, 1 ms
    sub-steps (~40 ms an evaluation, so a batch lasts long enough to lose a worker in)."""
    shutil.copy(ensure_fmu("MCATune.ClassicalWashout"), hidden / "ClassicalWashout.fmu")
    shutil.copy(ensure_fmu("MCAPlatforms.Hexapod6DOF"), hidden / "Hexapod6DOF.fmu")
    t = np.arange(4001) * 0.01
    ramp = np.clip(t, 0, 1)
    motion = np.zeros((len(t), 6))
    motion[:, 0] = 1.5 * ramp * np.sin(0.9 * t)
    motion[:, 1] = 2.0 * ramp * np.sin(1.5 * t)
    motion[:, 2] = G
    motion[:, 5] = 0.2 * ramp * np.sin(0.5 * t)
    save_trace(trace_from_arrays(t, motion, "manoeuvre"), hidden / "manoeuvre.csv")
    config = hidden / "tune.toml"
    config.write_text(f"""
[run]
name = "unused"
output_dir = "runs"
seed = 5
[trace]
path = "manoeuvre.csv"
[washout]
fmu = "ClassicalWashout.fmu"
solver_step_s = 0.001
[platform]
fmu = "Hexapod6DOF.fmu"
solver_step_s = 0.001
[search]
free = {json.dumps(FREE)}
[fitness]
metrics = ["NPC", "NAAD", "AAS"]
dofs = ["f_x", "f_y", "w_z"]
[optimizer]
names = ["cmaes"]
max_evaluations = 36
[workspace]
mode = "penalty"
[execution]
kind = "process"
n_workers = 2
""")
    return config


def _tune(config: Path, name: str, *options: str) -> subprocess.Popen:
    args = [str(BIN / "mcatune"), "tune", str(config), "--name", name, "--no-report",
            "--no-progress", *options]
    return subprocess.Popen(args, cwd=config.parent, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def _finish(proc: subprocess.Popen) -> None:
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err


@pytest.fixture(scope="module")
def serial_run(tuning_files) -> pd.DataFrame:
    _finish(_tune(tuning_files, "serial", "--executor", "serial"))
    run = Run.open(tuning_files.parent / "runs" / "serial")
    return pd.read_csv(run.record_dir("cmaes") / EVALUATIONS_FILE)


def _by_vector(ev: pd.DataFrame) -> dict[tuple[float, ...], float]:
    cols = [f"param:{p}" for p in FREE]
    return {tuple(row[cols]): float(row["fitness"]) for _, row in ev.iterrows()}


def _check_against_serial(ev: pd.DataFrame, serial: pd.DataFrame, run_dir: Path) -> None:
    """Every evaluation recorded once (the budget, ids 0..n-1, no vector twice), each
    fitness and the best as the serial run's."""
    assert len(ev) == len(serial) == 36
    assert sorted(ev["eval"]) == list(range(36))
    assert ev["error"].isna().all()
    mine, theirs = _by_vector(ev), _by_vector(serial)
    assert len(mine) == 36 and set(mine) == set(theirs)
    assert max(abs(mine[k] - theirs[k]) for k in mine) <= 1e-9
    best = Run.open(run_dir).summary.best_fitness
    best_serial = Run.open(run_dir.parent / "serial").summary.best_fitness
    assert abs(best - best_serial) <= 1e-9


@pytest.mark.slow
def test_a_cli_tuning_on_the_cluster_survives_a_killed_worker_and_matches_a_serial_run(
        cluster, tuning_files, serial_run):
    """``mcatune tune --scheduler``, one worker's process group SIGKILLed while the
    scheduler shows it running an evaluation: dask runs that evaluation on the other
    worker; the run finishes with every evaluation recorded once and the serial run's
    fitnesses. The workers cannot see the config's FMUs and trace: the survivor evaluated
    shipped copies (in its own local directory, by sha256). The killed worker's isolated
    evaluation process notices and exits."""
    with _executor(cluster) as watcher:
        suspicious = _suspicious(watcher)
        proc = _tune(tuning_files, "cluster", "--scheduler", cluster.address)
        names = {a: w["name"] for a, w in watcher.client.scheduler_info()["workers"].items()}
        busy = None
        deadline = time.monotonic() + 120.0
        while busy is None and proc.poll() is None and time.monotonic() < deadline:
            running = [a for a, keys in watcher.client.processing().items() if keys]
            busy = names.get(running[0]) if running else None
            if busy is None:
                time.sleep(0.01)
        assert busy is not None, "no evaluation was seen running"
        children = _isolated_children(cluster.procs[busy].pid)
        cluster.kill(busy)
        _finish(proc)
        charged = _suspicious(watcher) - suspicious
        shipped = watcher.client.run(lambda dask_worker: sorted(
            str(p.relative_to(Path(dask_worker.local_directory, SHIPPED_DIR)))
            for p in Path(dask_worker.local_directory, SHIPPED_DIR).rglob("*")
            if p.is_file()))
    assert charged >= 1  # the scheduler saw the worker die under a running evaluation
    run_dir = tuning_files.parent / "runs" / "cluster"
    _check_against_serial(pd.read_csv(Run.open(run_dir).record_dir("cmaes") / EVALUATIONS_FILE),
                          serial_run, run_dir)
    expected = {f"{hashlib.sha256((tuning_files.parent / n).read_bytes()).hexdigest()}/{n}"
                for n in ("ClassicalWashout.fmu", "Hexapod6DOF.fmu", "manoeuvre.csv")}
    assert len(shipped) == 1 and expected <= set(next(iter(shipped.values())))
    deadline = time.monotonic() + 5.0
    while any(pid_alive(p) for p in children) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert children and not any(pid_alive(p) for p in children)


def _isolated_children(root_pid: int) -> list[int]:
    """The processes below ``root_pid`` (its dask worker's isolated evaluation processes
    are in sessions of their own, so the group kill does not reach them)."""
    out, frontier = [], [root_pid]
    while frontier:
        pid = frontier.pop()
        kids = []
        for thread in Path(f"/proc/{pid}/task").glob("*"):  # children are per thread
            try:
                kids += (thread / "children").read_text().split()
            except OSError:
                continue
        out += [int(k) for k in kids]
        frontier += [int(k) for k in kids]
    return [p for p in out if _session(p) == p]


def _session(pid: int) -> int | None:
    try:
        return os.getsid(pid)
    except OSError:
        return None


@pytest.mark.slow
def test_a_cluster_left_without_workers_ends_the_batch_with_a_run_error(cluster):
    """The last worker's process group killed: the batch waits, then stops with a
    RunError once the cluster has had no workers for the limit (1 s here)."""
    from mcatune.errors import RunError

    with _executor(cluster, n=1, no_workers_timeout_s=1.0) as ex:
        for name in [n for n in cluster.procs if n != "scheduler"]:
            cluster.kill(name)
        deadline = time.monotonic() + START_TIMEOUT_S
        while ex.client.nthreads() and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not ex.client.nthreads()
        with pytest.raises(RunError, match=r"the dask cluster has had no workers for \d+ s"):
            ex.map(AnalyticSpec("sphere"), np.zeros((3, 1)))


# --- security: a TLS cluster, and no plain TCP off this machine ----------------------------


def _openssl(*args: str | Path) -> None:
    subprocess.run(["openssl", *map(str, args)], check=True, capture_output=True, timeout=60)


def _make_ca(folder: Path, name: str) -> tuple[Path, Path]:
    """A self-signed CA certificate and its key (EC P-256, valid a day), by openssl."""
    cert, key = folder / f"{name}.pem", folder / f"{name}.key"
    _openssl("req", "-x509", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1",
             "-nodes", "-keyout", key, "-out", cert, "-days", "1", "-subj", f"/CN={name}")
    return cert, key


def _make_cert(folder: Path, name: str, ca: tuple[Path, Path]) -> tuple[Path, Path]:
    """A certificate for ``name`` signed by ``ca``, and its unencrypted key."""
    cert, key, request = (folder / f"{name}.pem", folder / f"{name}.key",
                          folder / f"{name}.csr")
    _openssl("req", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes",
             "-keyout", key, "-out", request, "-subj", f"/CN={name}")
    _openssl("x509", "-req", "-in", request, "-CA", ca[0], "-CAkey", ca[1],
             "-CAcreateserial", "-out", cert, "-days", "1")
    return cert, key


@pytest.fixture(scope="module")
def certificates(tmp_path_factory) -> dict[str, Path]:
    """The cluster's CA; a certificate for the cluster's nodes (scheduler and workers) and
    one for the coordinator, both signed by it; a stranger's CA and certificate; an
    encrypted key. Made here with the ``openssl`` command (no ``cryptography`` needed)."""
    folder = tmp_path_factory.mktemp("tls")
    ca = _make_ca(folder, "cluster-ca")
    node = _make_cert(folder, "node", ca)
    coordinator = _make_cert(folder, "coordinator", ca)
    stranger = _make_cert(folder, "stranger", _make_ca(folder, "stranger-ca"))
    encrypted = folder / "encrypted.key"
    _openssl("pkey", "-in", coordinator[1], "-aes256", "-passout", "pass:secret",
             "-out", encrypted)
    return {"ca": ca[0], "node_cert": node[0], "node_key": node[1],
            "cert": coordinator[0], "key": coordinator[1], "stranger_ca": folder /
            "stranger-ca.pem", "stranger_cert": stranger[0], "stranger_key": stranger[1],
            "encrypted_key": encrypted}


@pytest.fixture(scope="module")
def tls_cluster(tmp_path_factory, hidden, certificates):
    """A scheduler and two workers on loopback that speak TLS only, with the node
    certificate (the workers, as the others, cannot see the coordinator's files)."""
    tls = ["--tls-ca-file", str(certificates["ca"]), "--tls-cert",
           str(certificates["node_cert"]), "--tls-key", str(certificates["node_key"])]
    c = Cluster(tmp_path_factory.mktemp("tls-cluster"), hidden, tls)
    try:
        assert c.start_scheduler().startswith("tls://127.0.0.1:")
        for name in ("w1", "w2"):
            c.start_worker(name)
        yield c
    finally:
        c.close()


def _tls_executor(cluster: Cluster, certificates: dict[str, Path], n: int = 2,
                  **options) -> DaskExecutor:
    ex = DaskExecutor(cluster.address, tls_ca_file=certificates["ca"],
                      tls_cert_file=certificates["cert"], tls_key_file=certificates["key"],
                      **options)
    ex.client.wait_for_workers(n, timeout=START_TIMEOUT_S)
    return ex


@pytest.mark.slow
def test_a_cli_tuning_on_a_tls_cluster_matches_a_serial_run(tls_cluster, certificates,
                                                            tuning_files, serial_run):
    """``mcatune tune`` with ``[execution] scheduler = "tls://..."`` and the coordinator's
    certificate, the CA and the key named in ``[execution]`` by paths relative to the
    config: the 36 evaluations of the serial run, vector for vector, on the TLS cluster
    (the scheduler ran them and holds the shipped files; the workers cannot see them)."""
    folder = tuning_files.parent / "tls"
    folder.mkdir()
    for name, key in (("ca.pem", "ca"), ("me.pem", "cert"), ("me.key", "key")):
        shutil.copy(certificates[key], folder / name)
    text = tuning_files.read_text()
    config = tuning_files.with_name("tune_tls.toml")
    config.write_text(text[:text.index("[execution]")] + f"""[execution]
kind = "dask"
scheduler = "{tls_cluster.address}"
tls_ca_file = "tls/ca.pem"
tls_cert_file = "tls/me.pem"
tls_key_file = "tls/me.key"
""")
    _finish(_tune(config, "tls"))
    run_dir = tuning_files.parent / "runs" / "tls"
    run = Run.open(run_dir)
    _check_against_serial(pd.read_csv(run.record_dir("cmaes") / EVALUATIONS_FILE),
                          serial_run, run_dir)
    recorded = tomllib.loads(run.config_path.read_text())["execution"]
    assert recorded["scheduler"] == tls_cluster.address
    assert recorded["tls_ca_file"] == str((folder / "ca.pem").resolve())  # absolute
    assert recorded["allow_remote_plain"] is False
    with _tls_executor(tls_cluster, certificates) as watcher:
        ran, plugins = watcher.client.run_on_scheduler(lambda dask_scheduler: (
            sum(len(p.all_durations) > 0 for n, p in dask_scheduler.task_prefixes.items()
                if "dask_task" in n),
            sorted(n for n in dask_scheduler.worker_plugins if n.startswith("mcatune-file-"))))
    assert ran == 1 and len(plugins) >= 3  # our tasks ran there; FMUs and trace shipped


@pytest.mark.slow
def test_a_tls_scheduler_refuses_plain_tcp_and_strangers_certificates(tls_cluster,
                                                                       certificates):
    """The TLS scheduler serves the coordinator's certificate (signed by the cluster's CA)
    and no one else: a plain tcp:// client to its port, a certificate signed by another
    CA, and a client that trusts another CA are each one line, within seconds."""
    with _tls_executor(tls_cluster, certificates) as ex:
        assert ex.n_workers == 2
        assert [r.value["fitness"] for r in ex.map(AnalyticSpec("sphere"), [[1.0], [2.0]])] \
            == [1.0, 4.0]
    plain = tls_cluster.address.replace("tls://", "tcp://")
    attempts = [
        (plain, {}),
        (tls_cluster.address, {"tls_ca_file": certificates["ca"],
                               "tls_cert_file": certificates["stranger_cert"],
                               "tls_key_file": certificates["stranger_key"]}),
        (tls_cluster.address, {"tls_ca_file": certificates["stranger_ca"],
                               "tls_cert_file": certificates["stranger_cert"],
                               "tls_key_file": certificates["stranger_key"]}),
    ]
    for address, tls in attempts:
        started = time.monotonic()
        with pytest.raises(ConfigError, match=f"cannot reach the dask scheduler at {address}"):
            DaskExecutor(address, connect_timeout_s=10.0, **tls)
        assert time.monotonic() - started < 10.0


def _tls_config(folder: Path, scheduler: str, **keys: str) -> Path:
    folder.mkdir(exist_ok=True)
    lines = "".join(f'{k} = "{v}"\n' for k, v in keys.items())
    path = folder / "tls.toml"
    path.write_text(f'[run]\nname = "t"\n[trace]\npath = "lap.csv"\n[execution]\n'
                    f'scheduler = "{scheduler}"\n{lines}')
    return path


def test_the_tls_files_are_checked_when_the_config_is_loaded(tmp_path, certificates):
    """Relative to the config's folder, each must exist, the certificate and key must
    belong together and load unencrypted (no password prompt), a tls:// scheduler needs
    the CA and a certificate, and TLS files without a tls:// scheduler are a mistake:
    each one line naming the file and the key."""
    for name, key in (("ca.pem", "ca"), ("me.pem", "cert"), ("me.key", "key"),
                      ("stranger.key", "stranger_key"), ("locked.key", "encrypted_key")):
        shutil.copy(certificates[key], tmp_path / name)
    (tmp_path / "both.pem").write_text((tmp_path / "me.pem").read_text()
                                       + (tmp_path / "me.key").read_text())
    tls = "tls://127.0.0.1:8786"
    good = _tls_config(tmp_path, tls, tls_ca_file="ca.pem", tls_cert_file="me.pem",
                       tls_key_file="me.key")
    config = TuneConfig.from_toml(good)
    assert config.tls_ca_file == tmp_path / "ca.pem" and config.tls_key_file == \
        tmp_path / "me.key"
    assert config.allow_remote_plain is False
    one_file = _tls_config(tmp_path, tls, tls_ca_file="ca.pem", tls_cert_file="both.pem")
    assert TuneConfig.from_toml(one_file).tls_key_file is None  # the key in the cert's file
    where = re.escape(str(good))
    bad = [
        ({"tls_ca_file": "ca.pem", "tls_cert_file": "me.pem", "tls_key_file": "gone.key"},
         tls, r"\[execution\] tls_key_file: no such file: .*gone\.key$"),
        ({"tls_ca_file": "ca.pem", "tls_cert_file": "me.pem", "tls_key_file": "stranger.key"},
         tls, r"\[execution\] tls_key_file: cannot load the certificate .*me\.pem with its "
              r"private key .*stranger\.key.*KEY_VALUES_MISMATCH"),
        ({"tls_ca_file": "ca.pem", "tls_cert_file": "me.pem", "tls_key_file": "locked.key"},
         tls, r"\[execution\] tls_key_file: cannot load .*the unencrypted PEM key"),
        ({"tls_ca_file": "me.key", "tls_cert_file": "me.pem", "tls_key_file": "me.key"},
         tls, r"\[execution\] tls_ca_file: .*me\.key is not a PEM CA certificate"),
        ({"tls_ca_file": "ca.pem"}, tls,
         r"\[execution\] tls_cert_file: a tls:// scheduler needs tls_ca_file .* and "
         r"tls_cert_file"),
        ({}, tls, r"\[execution\] tls_ca_file: a tls:// scheduler needs"),
        ({"tls_ca_file": "ca.pem", "tls_cert_file": "me.pem"}, "tcp://127.0.0.1:8786",
         r"\[execution\] tls_ca_file: TLS files go with a tls:// scheduler address; this "
         r"run has a tcp:// scheduler"),
    ]
    for keys, scheduler, message in bad:
        path = _tls_config(tmp_path, scheduler, **keys)
        with pytest.raises(ConfigError, match=f"^{where}: {message}") as caught:
            TuneConfig.from_toml(path)
        assert "\n" not in str(caught.value)


_AUDIT = """
import sys
sys.addaudithook(lambda event, args: event == "socket.connect" and print(
    "CONNECT", args[1], file=sys.stderr, flush=True))
"""
"""A preamble for a Python subprocess: every socket connection it attempts is printed
(an audit hook: an observer, nothing is changed)."""

REMOTE = "tcp://192.0.2.10:8786"
"""A plain scheduler off this machine (TEST-NET-1: documentation only, routed nowhere)."""


def test_a_plain_remote_scheduler_is_refused_before_any_connection_or_folder(tuning_files):
    """``mcatune tune`` with a plain tcp:// scheduler that is not on loopback, in the
    config or on the command line: one line naming the key, exit 2, no connection
    attempted (not one ``socket.connect``), no run folder."""
    text = tuning_files.read_text()
    config = tuning_files.with_name("tune_remote.toml")
    config.write_text(text[:text.index("[execution]")]
                      + f'[execution]\nkind = "dask"\nscheduler = "{REMOTE}"\n')
    output = tuning_files.parent / "runs"  # the config's output_dir
    for args in ([str(config)], [str(tuning_files), "--scheduler", REMOTE]):
        script = _AUDIT + ("from mcatune.cli import main\nsys.exit(main(sys.argv[1:]))\n")
        proc = subprocess.run([sys.executable, "-c", script, "tune", *args, "--name", "remote",
                               "--no-report", "--no-progress"], cwd=tuning_files.parent,
                              capture_output=True, text=True, timeout=120)
        assert proc.returncode == 2, proc.stderr
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
        assert f"[execution] scheduler: refusing the dask scheduler at {REMOTE}: tcp:// is " \
            "neither encrypted nor authenticated" in lines[0]
        assert not any("remote" in p.name for p in output.glob("*"))  # not even a temporary


def test_a_plain_remote_scheduler_allowed_by_the_config_is_connected_to(tuning_files):
    """With ``allow_remote_plain = true`` the same config loads, and the executor it names
    tries that scheduler: run in a network namespace of its own (``unshare -n``: no
    interface up, nothing leaves the machine), the attempt is seen and ends in one line."""
    text = tuning_files.read_text()
    config = tuning_files.with_name("tune_remote_allowed.toml")
    config.write_text(text[:text.index("[execution]")] + f'[execution]\nkind = "dask"\n'
                      f'scheduler = "{REMOTE}"\nallow_remote_plain = true\n')
    script = _AUDIT + f"""
from mcatune.errors import ConfigError
from mcatune.runs.tune_config import TuneConfig
from mcatune.tuning.executor_config import executor_from_config
config = TuneConfig.from_toml({str(config)!r})
print("loaded", config.scheduler, config.allow_remote_plain, flush=True)
try:
    executor_from_config(config.executor, scheduler=config.scheduler,
                         allow_remote_plain=config.allow_remote_plain, connect_timeout_s=1.0)
except ConfigError as exc:
    print("refused:", exc, flush=True)
"""
    proc = subprocess.run(["unshare", "-n", sys.executable, "-c", script],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.splitlines()[0] == f"loaded {REMOTE} True"
    assert "CONNECT ('192.0.2.10', 8786)" in proc.stderr
    assert proc.stdout.splitlines()[1].startswith(
        f"refused: cannot reach the dask scheduler at {REMOTE}:")
