"""Atomic outputs: all files or none, staged on the target's filesystem, the
user's umask, and clean exits on SIGTERM and Ctrl-C."""

from __future__ import annotations

import fcntl
import os
import pty
import signal
import struct
import subprocess
import sys
import termios
import threading
import time
from pathlib import Path

import pytest

from uavmission.atomic import write_files_atomically
from uavmission.errors import OutputError

ROOT = Path(__file__).resolve().parent.parent


def writer(text: str):
    return lambda p: p.write_text(text, encoding="utf-8")


def test_a_new_directory_gets_the_users_umask(tmp_path):
    old = os.umask(0o022)
    try:
        write_files_atomically(tmp_path / "out", {"a.txt": writer("a")})
    finally:
        os.umask(old)
    assert (tmp_path / "out").stat().st_mode & 0o777 == 0o755
    assert (tmp_path / "out" / "a.txt").stat().st_mode & 0o777 == 0o644


def test_an_existing_directory_is_staged_inside_itself(tmp_path, monkeypatch):
    out = tmp_path / "out"
    out.mkdir()
    moves = []
    real = os.replace

    def spy(src, dst):
        moves.append((Path(src), Path(dst)))
        return real(src, dst)

    monkeypatch.setattr(os, "replace", spy)
    write_files_atomically(out, {"a.txt": writer("a"), "b.txt": writer("b")})
    # Every move stays inside the target (its filesystem, even as a mount point): no EXDEV.
    assert moves and all(src.parent.parent == out and dst.parent == out for src, dst in moves)
    assert sorted(p.name for p in out.iterdir()) == ["a.txt", "b.txt"]


def test_a_failed_replace_puts_the_earlier_run_back(tmp_path, monkeypatch):
    out = tmp_path / "out"
    write_files_atomically(out, {"a.txt": writer("old a"), "b.txt": writer("old b"), "c.txt": writer("old c")})
    real = os.replace
    calls = []

    def fail_third(src, dst):
        calls.append(dst)
        if len(calls) == 3:
            raise PermissionError(13, "Permission denied", str(dst))
        return real(src, dst)

    monkeypatch.setattr(os, "replace", fail_third)
    with pytest.raises(OutputError, match="cannot write outputs"):
        write_files_atomically(out, {"a.txt": writer("new a"), "b.txt": writer("new b"), "c.txt": writer("new c")})
    monkeypatch.setattr(os, "replace", real)
    # Never a mix of two runs: the old files, whole, and no staging left.
    assert {p.name: p.read_text() for p in out.iterdir()} == {"a.txt": "old a", "b.txt": "old b", "c.txt": "old c"}
    assert list(tmp_path.rglob(".*.tmp")) == []


def test_an_interrupted_write_leaves_nothing(tmp_path):
    def interrupted(p):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        write_files_atomically(tmp_path / "out", {"a.txt": writer("a"), "b.txt": interrupted})
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("sig, code", [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_a_signal_during_plan_exits_cleanly_within_a_second(tmp_path, sig, code):
    # A long plan: the 24-UAV scenario with many generations, stopped mid-way.
    scenario = ROOT / "missions" / "unseen-24uav-8wp.toml"
    out = tmp_path / "out"
    # With the image worker (a second process drawing the PNGs): it goes with the command.
    # stderr is a terminal, as where a user presses Ctrl-C: the progress bar shows there.
    try:
        master, slave = pty.openpty()
    except OSError as exc:  # a machine without /dev/ptmx
        pytest.skip(f"no pseudo-terminal here: {exc}")
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 120, 0, 0))  # 120 columns for the bar
    proc = subprocess.Popen([sys.executable, "-m", "uavmission.cli.main", "plan", str(scenario), "-o", str(out),
                             "--generations", "100000"], stdout=subprocess.DEVNULL, stderr=slave,
                            cwd=tmp_path, env=dict(os.environ, UAVMISSION_IMAGE_WORKER="1"))
    os.close(slave)
    err_chunks: list[bytes] = []

    def read_terminal():
        while True:
            try:
                chunk = os.read(master, 4096)
            except OSError:  # EIO: the command (and so the terminal's last writer) ended
                return
            if not chunk:
                return
            err_chunks.append(chunk)

    reader = threading.Thread(target=read_terminal, daemon=True)
    reader.start()
    # Until the progress bar counts generations: imports, the kernels (compiled on a fresh
    # machine) and the seeding are done, the DE runs.
    deadline = time.monotonic() + 120
    while b"/100000" not in b"".join(err_chunks) and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.1)
    assert proc.poll() is None and b"/100000" in b"".join(err_chunks), b"".join(err_chunks)[-2000:]
    time.sleep(0.5)
    t0 = time.monotonic()
    proc.send_signal(sig)
    try:
        proc.wait(timeout=10)
    finally:
        proc.kill()
    waited = time.monotonic() - t0
    reader.join(timeout=5)
    os.close(master)
    err = b"".join(err_chunks)
    assert proc.returncode == code, err.decode()
    assert b"Traceback" not in err
    assert waited < 1.5, f"took {waited:.2f} s to stop"
    assert not out.exists()
    assert list(tmp_path.rglob(".*.tmp")) == []
