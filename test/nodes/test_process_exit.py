"""A node process's exit once its work is done (`ros.process.ignore_sigint`): a SIGINT then is
ignored, and CPython's report of one that came as the handler changed is not printed. Each
check runs in a fresh interpreter, so the pytest worker keeps its own signal handling."""

import subprocess
import sys

import pytest

pytest.importorskip("rclpy")

SCRIPT = """
import os, signal
from maryland_sim.ros.process import ignore_sigint
ignore_sigint()
os.kill(os.getpid(), signal.SIGINT)          # ignored: the process goes on and exits 0
class Raises:                                # an error CPython can only report (unraisable)
    def __init__(self, exc):
        self.exc = exc
    def __del__(self):
        raise self.exc
Raises(OSError("Signal 2 ignored due to race condition"))
Raises(ValueError("another unraisable error"))
print("still here")
"""


def test_after_its_work_a_process_ignores_sigint_and_drops_only_the_race_report():
    done = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "still here"
    assert "race condition" not in done.stderr
    assert "another unraisable error" in done.stderr      # other reports still print
