"""Helpers of the whole-graph tests: the real executables as separate processes over DDS on this
machine.

Each process runs in its own process group, on the test's own ROS_DOMAIN_ID, on loopback by the
rig's Fast DDS profile; it is stopped with SIGINT to its group and SIGKILLed
after a bound. Every wait is bounded.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
CONFIG = REPO / "config"
PARAM_FILES = ["--params-file", str(CONFIG / "rig.yaml"), "--params-file", str(CONFIG / "run.yaml"),
               "--params-file", str(CONFIG / "controllers.yaml")]
#: Wall seconds a process that overran its bound is given to write its stacks to its log.
STACK_DUMP_WAIT = 5.0


def decoded_messages(bag: Path, topics) -> dict[str, list]:
    """{topic: [decoded message, ...] in log order} of `topics` in the .mcap of `bag`, decoded by
    the mcap package from the definitions the bag embeds (an independent reader)."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    (path,) = Path(bag).glob("*.mcap")
    out: dict[str, list] = {t: [] for t in topics}
    with open(path, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for _, channel, _, msg in reader.iter_decoded_messages(topics=list(topics)):
            out[channel.topic].append(msg)
    return out


def executable(name: str) -> str:
    """Path of a console script of the package (as `ros2 run maryland_sim <name>` runs it)."""
    path = shutil.which(name)
    if path is None:
        raise RuntimeError(f"console script {name!r} is not on PATH; run scripts/setup.sh")
    return path


class Graph:
    """The processes one test started; `stop_all` ends them cleanly. Each runs with `env`, or
    with `env_of[name]` where a test gives one process an environment of its own."""

    def __init__(self, env: dict, workdir: Path):
        self.env, self.workdir = env, workdir
        self.env_of: dict[str, dict] = {}
        self.procs: dict[str, subprocess.Popen] = {}

    def start(self, name: str, exe: str, *ros_args: str) -> subprocess.Popen:
        """Start a console script of the package with ROS arguments."""
        return self.start_command(name, [executable(exe), "--ros-args", *ros_args])

    def start_command(self, name: str, argv: list) -> subprocess.Popen:
        """Start any command (e.g. `python -m ...`) as one of the graph's processes."""
        log = open(self.workdir / f"{name}.log", "w")
        proc = subprocess.Popen(argv, env=self.env_of.get(name, self.env), cwd=self.workdir,
                                stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
        proc.log_path = self.workdir / f"{name}.log"
        self.procs[name] = proc
        return proc

    def log(self, name: str) -> str:
        return self.procs[name].log_path.read_text()

    def wait(self, name: str, timeout: float) -> int:
        """The exit status of `name`, which must end within `timeout` s; else it is sent
        SIGABRT (its Python threads' stacks go to its log: PYTHONFAULTHANDLER is set) and the
        test fails with the end of its log."""
        proc = self.procs[name]
        try:
            return proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            os.kill(proc.pid, signal.SIGABRT)
            try:
                proc.wait(timeout=STACK_DUMP_WAIT)
            except subprocess.TimeoutExpired:
                pass
            raise AssertionError(f"{name} still running after {timeout} s; the end of its log "
                                 "(its stacks, SIGABRT):\n" + self.log(name)[-6000:]) from None

    def stop(self, name: str, sig=signal.SIGINT, bound: float = 10.0) -> int:
        proc = self.procs[name]
        if proc.poll() is None:
            try:
                os.killpg(proc.pid, sig)
            except ProcessLookupError:
                pass
            try:
                proc.wait(timeout=bound)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(timeout=bound)
        return proc.returncode

    def kill(self, name: str) -> None:
        self.stop(name, signal.SIGKILL)

    def stop_all(self) -> None:
        for name in list(self.procs):
            self.stop(name)


def start_separate(graph: Graph, controller: str | tuple, duration: float, bag: Path | None,
                   extra_sim: tuple = (), storage: str = "mcap", extra: tuple = ()) -> None:
    """sim, trajectory, three controllers (and a recorder) as separate processes; `extra`
    ROS arguments go to all but the recorder (e.g. "-p", "pid.ki:=50.0")."""
    names = (controller,) * 3 if isinstance(controller, str) else tuple(controller)
    wait = ["-p", f"wait_for_subscribers:={2 if bag else 1}"]
    run = ["-p", f"run.duration:={float(duration)}", *extra]
    if bag is not None:
        graph.start("recorder", "recorder_node", "-p", f"output:={bag}", "-p",
                    f"storage:={storage}")
    for limb, name in zip((1, 2, 3), names):
        graph.start(f"limb{limb}", "controller_node", *PARAM_FILES, *run, *wait,
                    "-r", f"__node:=limb{limb}_controller", "-p", f"limb:={limb}",
                    "-p", f"controller_type:={name}")
    graph.start("trajectory", "trajectory_node", *PARAM_FILES, *run, *wait)
    sync = ["-p", "sync_every:=250"] if bag else []
    graph.start("sim", "sim_node", *PARAM_FILES, *run, *wait, *sync, *extra_sim)


def start_composed(graph: Graph, controller: str, duration: float, bag: Path | None,
                   limbs: tuple = (1, 2, 3), extra: tuple = ()) -> None:
    """The composed `rig` (one process, named "rig" in `graph`) running `controller` on the
    composed `limbs` (the others wait for an outside controller), recording into `bag` when
    given; `extra` ROS arguments go to every node of the rig (`sim:NAME:=V` to one of them).
    For the tests whose point is not the process boundary: one process starts in a fraction of
    the CPU time six do."""
    args = ["-p", f"run.duration:={float(duration)}", "-p", f"controller_type:={controller}",
            "-p", f"limbs:=[{', '.join(str(limb) for limb in limbs)}]", *extra]
    if bag is not None:
        args += ["-p", f"output:={bag}"]
    graph.start("rig", "rig", *PARAM_FILES, *args)


def wait_until(predicate, timeout: float, what: str, period: float = 0.02):
    """Poll `predicate` until true or fail after `timeout` seconds naming `what`."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        value = predicate()
        if value:
            return value
        time.sleep(period)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")
