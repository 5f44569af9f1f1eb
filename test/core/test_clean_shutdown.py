"""`maryland tune` and `maryland study` with local worker processes end whole on SIGTERM and
SIGINT: the parent exits promptly with one clear line, and none of its worker processes (nor
multiprocessing's resource tracker) is alive 5 s later. Processes are found in /proc."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
AFTER = 5.0          # s after the signal by which every child must be gone
PROMPT = 10.0        # s within which the parent must have exited

COMMANDS = {
    "tune": ["tune", "--workers", "2", "--controller", "pid", "--population", "8",
             "--generations", "5000", "--duration", "2.0", "--no-plots"],
    "study": ["study", "--quick", "--workers", "2", "--no-plots"],
}


def _stat(pid: int) -> tuple[str, int] | None:
    """(state, parent pid) of a process, None if it is gone."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = text[text.rindex(")") + 2:].split()
    return fields[0], int(fields[1])


def _cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
    except OSError:
        return ""


def descendants(pid: int) -> list[int]:
    """Every process below `pid` now (children, their children, ...)."""
    by_parent: dict[int, list[int]] = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            st = _stat(int(entry))
            if st is not None:
                by_parent.setdefault(st[1], []).append(int(entry))
    out, todo = [], [pid]
    while todo:
        for child in by_parent.get(todo.pop(), []):
            out.append(child)
            todo.append(child)
    return out


def alive(pid: int) -> bool:
    st = _stat(pid)
    return st is not None and st[0] not in ("Z", "X")


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
@pytest.mark.parametrize("command", list(COMMANDS))
def test_workers_and_tracker_end_with_their_parent(tmp_path, command, sig):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    log = tmp_path / "stderr.txt"      # a file, not a pipe: a worker left alive cannot hold it
    with open(log, "w") as stderr:
        proc = subprocess.Popen([sys.executable, "-m", "maryland_sim.cli.main",
                                 *COMMANDS[command], "--out", str(tmp_path / "out")], cwd=ROOT,
                                env=env, stdout=subprocess.DEVNULL, stderr=stderr)
    children: list[int] = []
    try:
        deadline = time.monotonic() + 120
        workers: list[int] = []
        while len(workers) < 2:
            assert proc.poll() is None, log.read_text()
            assert time.monotonic() < deadline, "the worker processes never started"
            workers = [p for p in descendants(proc.pid) if "spawn_main" in _cmdline(p)]
            time.sleep(0.05)
        children = descendants(proc.pid)
        assert any("resource_tracker" in _cmdline(p) for p in children)
        sent = time.monotonic()
        proc.send_signal(sig)
        code = proc.wait(timeout=PROMPT)
        err = log.read_text()
        # a process that is gone stays gone: stop looking once none is left, or AFTER s on
        while any(alive(p) for p in children) and time.monotonic() < sent + AFTER:
            time.sleep(0.05)
        left = [f"{p}: {_cmdline(p)[:80]}" for p in children if alive(p)]
    finally:
        for p in [proc.pid, *children]:      # whatever is left, so that it cannot linger
            if alive(p):
                os.kill(p, signal.SIGKILL)
        proc.wait()
    assert left == []
    if sig == signal.SIGTERM:
        assert code == 128 + signal.SIGTERM
        assert err.splitlines()[-1:] == [f"maryland {command}: terminated by SIGTERM"], err
    else:
        assert code == 130
        assert err.splitlines()[-1:] == [f"maryland {command}: interrupted"], err
    assert "Traceback" not in err, err
