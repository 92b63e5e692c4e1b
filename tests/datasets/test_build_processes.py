"""A build's processes die with it: no pool worker outlives a killed driver.

The driver is a real ``landsafe dataset build`` subprocess in its own session
(the fake renderer made slow with ``LANDSAFE_FAKE_DELAY_S``), killed with
SIGKILL. The truth is the kernel's process table (``/proc``: every process of
the driver's session) and the folders on disk (``SHA256SUMS`` is the last file
a commit renames into place): after the kill, the session empties within
seconds and no sample is committed.
"""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from _datasets_helpers import FAKE, TESTS, write_recipe

pytestmark = pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc")


def _stat(pid: str) -> list[str] | None:
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    return text[text.rindex(")") + 2:].split()  # state, ppid, pgrp, session, ...


def session_pids(sid: int) -> list[int]:
    """Live (not zombie) processes of session ``sid``."""
    out = []
    for pid in os.listdir("/proc"):
        f = _stat(pid) if pid.isdigit() else None
        if f is not None and int(f[3]) == sid and f[0] != "Z":
            out.append(int(pid))
    return out


def cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
    except OSError:
        return ""


def committed(out: Path) -> int:
    return len(list(out.glob("samples/*/*/SHA256SUMS")))


def wait_until(cond, timeout: float, step: float = 0.01):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = cond()
        if value:
            return value
        time.sleep(step)
    return cond()


def start_build(tmp_path, delay: float) -> tuple[subprocess.Popen, Path]:
    recipe = write_recipe(tmp_path)
    out = tmp_path / "ds"
    env = {**os.environ, "PYTHONPATH": TESTS + os.pathsep + os.environ.get("PYTHONPATH", ""),
           "LANDSAFE_FAKE_DELAY_S": str(delay)}
    cmd = [sys.executable, "-m", "landsafe.datasets.cli", "dataset", "build", str(recipe),
           "--out", str(out), "--workers", "2", "--renderer", FAKE, "--quiet",
           "--shard-size", "2"]
    proc = subprocess.Popen(cmd, env=env, start_new_session=True, stdin=subprocess.DEVNULL,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return proc, out


def kill_and_watch(proc: subprocess.Popen, out: Path) -> tuple[int, int, list[int]]:
    """SIGKILL the driver; (samples committed when it was dead, committed 20 s later at most
    once its session emptied, what of the session is left)."""
    sid = proc.pid  # start_new_session: the driver leads its session
    try:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
        at_kill = committed(out)
        left = wait_until(lambda: not session_pids(sid), 20.0, 0.1)
        left = session_pids(sid)
        if not left:
            time.sleep(1.0)  # anything still flushing would have landed by now
        return at_kill, committed(out), left
    finally:
        for pid in session_pids(sid):  # never leave a test's processes behind
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass


def test_workers_die_with_a_driver_killed_before_they_initialised(tmp_path):
    proc, out = start_build(tmp_path, delay=0.3)
    workers = wait_until(lambda: [p for p in session_pids(proc.pid)
                                  if p != proc.pid and "spawn_main" in cmdline(p)], 60.0)
    assert workers, "the build never started a worker process"
    at_kill, after, left = kill_and_watch(proc, out)  # the workers are still importing
    assert not left, [cmdline(p) for p in left]
    assert after == at_kill == 0


def test_workers_die_with_a_driver_killed_mid_render_and_commit_nothing_after(tmp_path):
    proc, out = start_build(tmp_path, delay=1.0)
    assert wait_until(lambda: committed(out) >= 2, 90.0), "no sample was committed"
    time.sleep(0.3)  # both workers are inside their next 1 s render
    at_kill, after, left = kill_and_watch(proc, out)
    assert not left, [cmdline(p) for p in left]
    assert 2 <= at_kill < 12
    assert after == at_kill  # nothing committed once the driver was dead
