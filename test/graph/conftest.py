"""Fixtures of the whole-graph tests (helpers in processes.py)."""

import fcntl
import os
import shutil
import sys
from pathlib import Path
from typing import Callable

import pytest

from processes import Graph

#: The file that marks a shared recording's folder as complete.
DONE = "recorded"


@pytest.hookimpl(wrapper=True, tryfirst=True)
def pytest_runtest_makereport(item, call):
    """Keep each phase's report on the test item, for the `graph` fixture's teardown."""
    report = yield
    setattr(item, f"report_{report.when}", report)
    return report


#: Characters of each process's log that a failed test prints.
LOG_TAIL = 3000


@pytest.fixture
def graph(ros_env, tmp_path, request):
    """The test's processes (`processes.Graph`), all stopped after it; when the test failed,
    the end of each one's log goes to the teardown's captured stderr."""
    g = Graph(ros_env, tmp_path)
    yield g
    g.stop_all()
    call = getattr(request.node, "report_call", None)
    if call is not None and call.failed:
        for name in g.procs:
            print(f"----- {name} (exit {g.procs[name].returncode}): the end of its log\n"
                  f"{g.log(name)[-LOG_TAIL:]}", file=sys.stderr)


@pytest.fixture(scope="session")
def recorded_once(leased_ros_env, tmp_path_factory) -> Callable[[str, Callable], Path]:
    """`recorded_once(name, record)`: the folder in which `record(graph)` ran once for the whole
    pytest run, for read-only tests that check one recording. The first test to ask runs it,
    on a `Graph` of its own domain in that folder, whose processes are all stopped after; the
    tests that ask meanwhile, on any pytest-xdist worker, wait for it (a lock file) and then
    read the same folder. A recording that failed is made again by the next test that asks."""
    root = tmp_path_factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):
        root = root.parent                          # the run's folder, above the workers'

    def once(name: str, record: Callable[[Graph], None]) -> Path:
        folder = root / f"recorded-once-{name}"
        with open(root / f"recorded-once-{name}.lock", "w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            if not (folder / DONE).exists():
                shutil.rmtree(folder, ignore_errors=True)
                folder.mkdir()
                with leased_ros_env() as env:
                    g = Graph(env, folder)
                    try:
                        record(g)
                    finally:
                        g.stop_all()
                (folder / DONE).write_text(name)
        return folder

    return once
