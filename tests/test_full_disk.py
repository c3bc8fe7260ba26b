"""Every file written whole (mcatune.files.write_whole), on a real full disk: a file size
limit (RLIMIT_FSIZE in a child process, SIGXFSZ ignored, so a write past it fails with
EFBIG) and, where ``mount`` works here, a small tmpfs filled to the last byte (ENOSPC).

Each case asserts: the previous file is intact, no temporary file is left, the one-line
error names the file (and the option that chose its folder), the exit is non-zero."""

from __future__ import annotations

import errno
import os
import pickle
import subprocess
import sys
import uuid
from pathlib import Path

import pytest

from mcatune.files import WriteError, is_temporary, temporary_name, write_whole
from mcatune.tuning.durable import write_json
from tests.test_cli import tiny_config, tiny_trace

ROOT = Path(__file__).resolve().parents[1]

LIMITED = """
import resource, signal, sys
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
limit = int(sys.argv[1])
resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
from mcatune.cli import main
sys.exit(main(sys.argv[2:]))
"""


def run_limited(limit_bytes: int, *argv: str, cwd: Path) -> subprocess.CompletedProcess:
    """``mcatune argv`` in a child whose files cannot grow past ``limit_bytes``."""
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "PYTHONDONTWRITEBYTECODE": "1",
           "PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable, "-c", LIMITED, str(limit_bytes), *argv],
                          capture_output=True, text=True, cwd=cwd, env=env, timeout=300)


def leftovers(folder: Path) -> list[str]:
    """Hidden files (write_whole's temporaries among them) left in ``folder``."""
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))


def one_error_line(proc: subprocess.CompletedProcess) -> str:
    lines = proc.stderr.strip().splitlines()
    assert "Traceback" not in proc.stderr, proc.stderr
    errors = [line for line in lines if line.startswith("mcatune: error:")]
    assert len(errors) == 1, proc.stderr
    return errors[0]


# --------------------------------------------------------------------------- the helper


def test_write_whole_writes_text_bytes_and_a_writer_and_leaves_no_temporary(tmp_path):
    write_whole(tmp_path / "a.txt", "é\n")
    write_whole(tmp_path / "b.bin", b"\x00\x01")
    write_whole(tmp_path / "c.csv", lambda p: p.write_text("x\n1\n"))
    assert (tmp_path / "a.txt").read_bytes() == "é\n".encode()
    assert (tmp_path / "b.bin").read_bytes() == b"\x00\x01"
    assert (tmp_path / "c.csv").read_text() == "x\n1\n"
    assert leftovers(tmp_path) == []


def test_a_writer_that_fails_leaves_the_old_file_and_no_temporary(tmp_path):
    target = tmp_path / "page.html"
    target.write_text("old")

    def half(p: Path) -> None:
        p.write_text("<html>half")
        raise ValueError("renderer broke")

    with pytest.raises(ValueError):
        write_whole(target, half)
    assert target.read_text() == "old" and leftovers(tmp_path) == []


def test_a_missing_folder_names_the_file_and_the_option(tmp_path):
    target = tmp_path / "nowhere" / "x.json"
    with pytest.raises(WriteError) as err:
        write_json(target, {"a": 1}, "--out")
    text = str(err.value)
    assert str(target) in text and "--out" in text and "does not exist" in text
    assert err.value.errno == errno.ENOENT and isinstance(err.value, OSError)
    assert pickle.loads(pickle.dumps(err.value)).args == err.value.args
    assert str(pickle.loads(pickle.dumps(err.value))) == text


def test_the_temporary_name_of_a_255_character_name_fits_and_keeps_the_suffix(tmp_path):
    name = "r" * 250 + ".html"
    for keep in (False, True):
        tmp = temporary_name(tmp_path / name, keep_suffix=keep)
        assert len(tmp.name.encode()) <= 255 and is_temporary(tmp.name)
        assert tmp.suffix == (".html" if keep else ".tmp")
    write_whole(tmp_path / name, "ok")
    write_whole(tmp_path / "fig.png", lambda p: p.write_text(p.suffix), keep_suffix=True)
    assert (tmp_path / name).read_text() == "ok" and leftovers(tmp_path) == []
    assert (tmp_path / "fig.png").read_text() == ".png"
    assert not is_temporary("state.json") and not is_temporary(".lock")
    assert is_temporary(".state.json.123.tmp") and is_temporary(".x.fmu.9.part")


# ------------------------------------------------------------------- a file size limit


def test_a_file_size_limit_keeps_the_old_file_and_names_it(tmp_path):
    target = tmp_path / "state.json"
    target.write_text('{"old": true}\n')
    code = ("import resource, signal, sys\n"
            "signal.signal(signal.SIGXFSZ, signal.SIG_IGN)\n"
            "resource.setrlimit(resource.RLIMIT_FSIZE, (4096, 4096))\n"
            "from mcatune.files import WriteError\n"
            "from mcatune.tuning.durable import write_json\n"
            "try:\n"
            f"    write_json({str(target)!r}, {{'x': 'y' * 100000}}, '[run] output_dir')\n"
            "except WriteError as exc:\n"
            "    print(exc.errno, exc); sys.exit(3)\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env={**os.environ, "PYTHONPATH": str(ROOT)}, timeout=60)
    assert proc.returncode == 3, proc.stderr
    assert proc.stdout.startswith(f"{errno.EFBIG} cannot write {target} (folder chosen by "
                                  "[run] output_dir): File too large")
    assert target.read_text() == '{"old": true}\n' and leftovers(tmp_path) == []


def test_trace_out_past_the_limit_is_one_line_and_keeps_the_previous_export(tmp_path):
    trace = tiny_trace(tmp_path / "t.csv", duration_s=40.0)
    out = tmp_path / "out.csv"
    out.write_text("previous export\n")
    proc = run_limited(20_000, "trace", str(trace), "--out", str(out), "--force",
                       cwd=tmp_path)
    assert proc.returncode == 2
    line = one_error_line(proc)
    assert f"cannot write {out}" in line and "--out" in line and "File too large" in line
    assert out.read_text() == "previous export\n" and leftovers(tmp_path) == []


# ------------------------------------------------------------------ a real full disk


@pytest.fixture
def full_disk(tmp_path):
    """A 4 MiB tmpfs (skipped where ``mount`` is not allowed); yields (folder, fill):
    ``fill()`` takes every free byte, returning the filler to delete for space."""
    mnt = tmp_path / f"tmpfs-{uuid.uuid4().hex[:6]}"
    mnt.mkdir()
    proc = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=4m", "tmpfs", str(mnt)],
                          capture_output=True, text=True)
    if proc.returncode != 0:
        # Mounting needs CAP_SYS_ADMIN (root here, often not in CI containers); without it
        # there is no real full disk to make. The same writes are still checked against a
        # real kernel refusal by the RLIMIT_FSIZE tests above, which need no privilege.
        pytest.skip(f"cannot mount a tmpfs here: {proc.stderr.strip()}")

    def fill() -> Path:
        filler = mnt / "filler"
        fd = os.open(filler, os.O_WRONLY | os.O_CREAT)
        try:
            for size in (65536, 4096, 1):
                while True:
                    try:
                        os.write(fd, b"\0" * size)
                    except OSError as exc:
                        assert exc.errno == errno.ENOSPC
                        break
        finally:
            os.close(fd)
        return filler

    try:
        yield mnt, fill
    finally:
        subprocess.run(["umount", "-l", str(mnt)], capture_output=True)


def test_a_full_disk_keeps_the_old_file_names_it_and_works_once_space_is_back(full_disk):
    mnt, fill = full_disk
    target = mnt / "best.json"
    write_json(target, {"fitness": 1.5})
    before = target.read_bytes()
    filler = fill()
    with pytest.raises(WriteError) as err:
        write_json(target, {"fitness": 1.25, "pad": "x" * 200_000}, "[run] output_dir")
    assert err.value.errno == errno.ENOSPC
    assert str(err.value) == (f"cannot write {target} (folder chosen by [run] output_dir): "
                              "No space left on device")
    assert target.read_bytes() == before and leftovers(mnt) == []
    filler.unlink()
    write_json(target, {"fitness": 1.25})
    assert b"1.25" in target.read_bytes() and leftovers(mnt) == []


@pytest.mark.slow
def test_report_on_a_full_disk_leaves_the_previous_report_whole(tmp_path, full_disk):
    """`mcatune report --out` onto a full tmpfs: one line naming report.html and --out,
    exit 2, the report written before it untouched (it ends with </html>)."""
    from mcatune.cli import main

    mnt, fill = full_disk
    cfg = tiny_config(tmp_path, tiny_trace(tmp_path / "t.csv"), n=4)
    assert main(["tune", str(cfg), "--no-progress", "--no-report"]) == 0
    run_dir = tmp_path / "runs" / "tiny"
    out = mnt / "report"
    assert main(["report", str(run_dir), "--out", str(out)]) == 0
    html = (out / "report.html").read_bytes()
    pdf = (out / "report.pdf").read_bytes()
    assert html.rstrip().endswith(b"</html>")
    fill()
    proc = run_limited(1 << 40, "report", str(run_dir), "--out", str(out), cwd=tmp_path)
    assert proc.returncode == 2
    line = one_error_line(proc)
    assert f"cannot write {out / 'report.html'} (folder chosen by --out)" in line
    assert "No space left" in line
    assert (out / "report.html").read_bytes() == html
    assert (out / "report.pdf").read_bytes() == pdf
    assert leftovers(out) == []


@pytest.mark.slow
def test_report_past_a_file_size_limit_keeps_the_previous_report(tmp_path):
    """The same without a mount: no file may grow past 300 KiB (an FMU's files are under
    100 KiB, the report's HTML over 500)."""
    from mcatune.cli import main

    cfg = tiny_config(tmp_path, tiny_trace(tmp_path / "t.csv"), n=4)
    assert main(["tune", str(cfg), "--no-progress", "--no-report"]) == 0
    run_dir = tmp_path / "runs" / "tiny"
    out = tmp_path / "rep"
    out.mkdir()
    (out / "report.html").write_text("<html>the previous report</html>\n")
    proc = run_limited(300 * 1024, "report", str(run_dir), "--out", str(out), cwd=tmp_path)
    assert proc.returncode == 2
    line = one_error_line(proc)
    assert f"cannot write {out / 'report.html'} (folder chosen by --out)" in line
    assert "File too large" in line
    assert (out / "report.html").read_text() == "<html>the previous report</html>\n"
    assert not (out / "report.pdf").exists() and leftovers(out) == []
