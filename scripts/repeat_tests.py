"""Run test tiers several times in a row beside busy cores and count the runs that pass: the
suite's evidence that it has no flakes.

    . .venv/maryland.env
    python scripts/repeat_tests.py                       # test/nodes and test/graph, 10 runs,
                                                         # one busy core beside them
    python scripts/repeat_tests.py --runs 3 --busy 0 test/nodes

Each run is the suite's own parallel command (setup.cfg's pytest options, as `make test`); a busy
core is a
process spinning in a loop for the whole series. Prints one line a run (its pytest summary) and
`N/M runs passed`; exits 0 only if every run passed. The logs of failed runs are kept.
"""

from __future__ import annotations

import argparse
import multiprocessing
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PYTEST = [sys.executable, "-m", "pytest", "-q"]      # the options are setup.cfg's, as make test's


def spin() -> None:
    """Keep one core busy until killed."""
    while True:
        pass


def summary_line(output: str) -> str:
    """pytest's closing line (`N passed, ... in S s`)."""
    for line in reversed(output.strip().splitlines()):
        if " in " in line and ("passed" in line or "failed" in line or "error" in line):
            return line.strip("= ").strip()
    return output.strip().splitlines()[-1] if output.strip() else "(no output)"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("paths", nargs="*", default=["test/nodes", "test/graph"],
                    help="test paths (default: test/nodes test/graph)")
    ap.add_argument("--runs", type=int, default=10, help="runs in a row (default 10)")
    ap.add_argument("--busy", type=int, default=1, help="busy cores beside the tests (default 1)")
    args = ap.parse_args(argv)
    if args.runs < 1 or args.busy < 0:
        ap.error("--runs must be at least 1 and --busy at least 0")
    logs = Path(tempfile.mkdtemp(prefix="repeat_tests_"))
    busy = [multiprocessing.Process(target=spin, daemon=True) for _ in range(args.busy)]
    for p in busy:
        p.start()
    passed = 0
    try:
        print(f"[repeat] {args.runs} runs of {' '.join(args.paths)} beside {args.busy} busy "
              f"core(s) on {os.cpu_count()} cores", flush=True)
        for run in range(1, args.runs + 1):
            start = time.monotonic()
            proc = subprocess.run([*PYTEST, *args.paths], cwd=REPO, capture_output=True,
                                  text=True)
            wall = time.monotonic() - start
            ok = proc.returncode == 0
            passed += ok
            line = summary_line(proc.stdout + proc.stderr)
            if not ok:
                log = logs / f"run{run}.log"
                log.write_text(proc.stdout + proc.stderr)
                line += f"  (log: {log})"
            print(f"[repeat] run {run}/{args.runs}: {'passed' if ok else 'FAILED'}, "
                  f"{wall:.0f} s wall: {line}", flush=True)
    finally:
        for p in busy:
            p.kill()
    print(f"{passed}/{args.runs} runs passed")
    return 0 if passed == args.runs else 1


if __name__ == "__main__":
    sys.exit(main())
