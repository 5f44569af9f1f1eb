"""One node process: the base class of the rig's nodes (`RigNode`) and `run_node`, the `main` of
every node executable and of the composed `rig`.

`run_node` checks the --params-file inputs as the offline tools do, initialises rclpy with the
rig's signal handling (`parameters.ros_init`, a `with rclpy.init(...)`), builds the process's
nodes, warns about params-file sections that apply to none of them, spins them on one executor
until Ctrl-C, SIGTERM or one of the process's own latches, lets the process finish (a recorder
drains, the simulator waits for its readers) and closes it. Bad input ends with one line on
stderr and exit 2; a second signal or an external shutdown ends it quietly. `-h`/`--help`
before `--ros-args` prints the executable's usage (`NodeUsage`) and exits 0 before rclpy is
initialised, so no DDS participant is created. A node that finds its name taken at start-up
(`node_names`) ends the process with exit 1. Once its work is done, a process run with its own
command line ignores SIGINT for the rest of its exit: a Ctrl-C or a test's SIGINT that comes
while the interpreter finalises (after it has reset its own handlers) would otherwise kill a
process that has ended its run cleanly (exit -2).
"""

from __future__ import annotations

import signal
import sys
from dataclasses import dataclass
from typing import Any, Callable, Mapping, Protocol, Sequence, TypeVar

from rcl_interfaces.msg import ParameterDescriptor, ParameterType
from rclpy.executors import Executor, ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter

from maryland_control.schema import allowed
from maryland_sim.base.config import ConfigError
from maryland_sim.ros.node_names import NameGuard
from maryland_sim.ros.parameters import (
    DDS_WARNINGS,
    NODE_KWARGS,
    check_params_files,
    params_file_warnings,
    ros_init,
)
from maryland_sim.ros.spinning import Latch, StopSignal, guard_clock, make_executor, spin_until

T = TypeVar("T")
#: The exit status of a node given bad input (a params file, a -p value).
EXIT_BAD_INPUT = 2
#: rclpy's parameter that puts a node's clock on /clock.
USE_SIM_TIME = "use_sim_time"
#: The exit status of a node that refused to run because another node has its name.
EXIT_NAME_TAKEN = 1
#: The command-line words that ask for the usage (before --ros-args; after it, ROS's).
HELP_FLAGS = ("-h", "--help")


@dataclass(frozen=True)
class NodeUsage:
    """What `--help` says about an executable: what it is, its parameters and its topics.

    `about`: the module docstring (its first paragraph is shown); `parameters` makes the
    {name: (default, metadata)} table the node declares (called only on --help); `subscribes`
    and `publishes` are the topic names, relative to the namespace."""

    about: str
    parameters: Callable[[], Mapping[str, tuple[Any, Mapping]]]
    subscribes: Sequence[str] = ()
    publishes: Sequence[str] = ()

    def text(self, program: str) -> str:
        """The usage text of `program`."""
        lines = [f"usage: {program} [-h] [--ros-args [-p NAME:=VALUE]... "
                 f"[--params-file FILE]... [-r FROM:=TO]...]", "",
                 " ".join(self.about.strip().split("\n\n")[0].split()), "",
                 "ROS arguments: -p NAME:=VALUE sets one parameter, --params-file FILE reads a "
                 "ROS 2 parameter file (e.g. config/rig.yaml), -r __ns:=/rig1 puts the node in "
                 "a namespace.", "", "parameters:"]
        for name, (default, meta) in self.parameters().items():
            kind = "list" if isinstance(default, list) else type(default).__name__
            words = meta.get("description", "")
            shown = str(default).lower() if isinstance(default, bool) else repr(default)
            lines.append(f"  {name} = {shown}: {words} ({allowed(meta, kind)})")
        for label, names in (("subscribes", self.subscribes), ("publishes", self.publishes)):
            if names:
                lines += ["", f"{label}: {', '.join(names)}"]
        return "\n".join(lines)


def asks_for_help(argv: Sequence[str]) -> bool:
    """Whether the command line `argv` (program first) asks for the usage: -h or --help before
    --ros-args (what follows --ros-args is ROS's)."""
    words = list(argv[1:])
    if "--ros-args" in words:
        words = words[:words.index("--ros-args")]
    return any(word in HELP_FLAGS for word in words)


class NodeProcess(Protocol):
    """What `run_node` runs: a `RigNode`, or several composed (`rig`)."""

    def process_nodes(self) -> Sequence[Node]:
        """The nodes to spin, in the order the executor takes them."""

    def warn(self, text: str) -> None:
        """Log a start-up warning (a params-file section that applies to no node)."""

    def end_latches(self) -> Sequence[Latch]:
        """Latches that end the spin besides a signal (the run's end)."""

    def after_spin(self, executor: Executor, stop: StopSignal) -> int:
        """What the process does once the spin has ended (`stop`: a signal ended it); the exit
        status."""

    def close(self) -> None:
        """Release what the process holds (a bag); also after an error."""


class RigNode(Node):
    """A node of the rig: created with the rig's node options (`NODE_KWARGS`), on sim time by
    default (`SIM_TIME`: a use_sim_time given by the user still wins; read-only once the node
    exists, so a `ros2 param set` of it is rejected), with its numba kernels
    compiled before any endpoint exists (`warm_up`, which each node calls once, after reading
    its parameters and before creating its publishers and subscriptions: a cold numba cache
    takes seconds, and a node still compiling must be one that is not there yet, never one
    that is silent). It refuses to run when another node has its name (`node_names.NameGuard`).
As a `NodeProcess` it is a process of one node."""

    #: Whether the node's clock follows /clock unless use_sim_time is given.
    SIM_TIME = True

    def __init__(self, node_name: str, *, parameter_overrides: Sequence[Parameter] = (),
                 **kwargs):
        overrides = list(parameter_overrides)
        if self.SIM_TIME:
            # first, so that a use_sim_time among the given overrides wins
            overrides.insert(0, Parameter(USE_SIM_TIME, value=True))
        super().__init__(node_name, parameter_overrides=overrides, **NODE_KWARGS, **kwargs)
        # the node's clock is chosen once: a stamp of wall time mid-run would be silent in a bag
        self.set_descriptor(USE_SIM_TIME, ParameterDescriptor(
            type=ParameterType.PARAMETER_BOOL, read_only=True,
            description="whether the node's clock follows /clock (read-only: fixed at start-up)"))
        self.dropped_clocks = 0          # negative /clock times dropped (`guard_clock`)
        # one node per name: refused at start-up, warned about later (`node_names`)
        self.name_guard = NameGuard(self, self.in_run)

    def in_run(self) -> bool:
        """Whether the node has taken part in a run (a step seen or sent); until then a node of
        its name elsewhere makes it refuse to run (`NameGuard`)."""
        return False

    def warm_up(self) -> None:
        """Compile the node's kernels (nothing by default)."""

    def guard_clock(self) -> None:
        """Drop a negative /clock time with a warning instead of ending the node (counted in
        `dropped_clocks`); call it once the node is on its final use_sim_time, before it spins."""
        guard_clock(self, self._dropped_clock)

    def _dropped_clock(self) -> None:
        self.dropped_clocks += 1

    # ------------------------------------------------------------------------ NodeProcess
    def process_nodes(self) -> Sequence[Node]:
        return [self]

    def warn(self, text: str) -> None:
        self.get_logger().warning(text)

    def end_latches(self) -> Sequence[Latch]:
        return ()

    def after_spin(self, executor: Executor, stop: StopSignal) -> int:
        return 0

    def close(self) -> None:
        """Nothing to release by default."""


def build_node(cls: type[T], *args, **kwargs) -> T:
    """`cls(*args, **kwargs)`, a node class of the rig's; a node that raises in its constructor
    (bad input, after its rclpy node exists) is destroyed before the error goes on, so that no
    half-made node stays in the graph under its name (a process that goes on building nodes:
    the serving rig)."""
    node: Any = object.__new__(cls)
    try:
        cls.__init__(node, *args, **kwargs)
    except BaseException:
        try:
            node.destroy_node()
        except AttributeError:
            pass                 # raised before its rclpy node existed: nothing to destroy
        raise
    return node


def run_node(program: str, build: Callable[[], NodeProcess], args: list[str] | None = None, *,
             bad_input: tuple[type[Exception], ...] = (ConfigError,),
             bad_input_label: str = "bad configuration",
             usage: NodeUsage | None = None) -> int:
    """Run the process `build()` makes, for the executable `program` with the command line
    `args` (default sys.argv); returns its exit status. `bad_input`: the exceptions that mean
    bad input, said as `program: bad_input_label: message`, exit 2. `usage`: what --help prints
    (exit 0, nothing started)."""
    status = _run_process(program, build, sys.argv if args is None else args, bad_input,
                          bad_input_label, usage)
    if args is None:
        ignore_sigint()              # the process's own command line: nothing is left to stop
    return status


def ignore_sigint() -> None:
    """Ignore SIGINT from now on (see the module). A SIGINT that comes as the handler changes is
    dropped, as the change means: one taken by the rig's handler on the way (a late second
    signal: KeyboardInterrupt) is followed by the change again, and one that CPython finds
    tripped after the change ("Signal 2 ignored due to race condition", reported through
    sys.unraisablehook) is not printed as a traceback."""
    previous = sys.unraisablehook

    def drop_race_report(unraisable) -> None:
        if not (isinstance(unraisable.exc_value, OSError)
                and "ignored due to race condition" in str(unraisable.exc_value)):
            previous(unraisable)

    sys.unraisablehook = drop_race_report
    for _ in range(3):
        try:
            signal.signal(signal.SIGINT, signal.SIG_IGN)
            return
        except KeyboardInterrupt:
            continue


def _run_process(program: str, build: Callable[[], NodeProcess], argv: Sequence[str],
                 bad_input: tuple[type[Exception], ...], bad_input_label: str,
                 usage: NodeUsage | None) -> int:
    if asks_for_help(argv):
        print(usage.text(program) if usage is not None else
              f"usage: {program} [-h] [--ros-args [-p NAME:=VALUE]... [--params-file FILE]...]")
        return 0
    try:
        files = check_params_files(argv)
        with ros_init(argv):
            stop = StopSignal().install()
            process = build()
            try:
                nodes = process.process_nodes()
                for warning in [*params_file_warnings(files, nodes), *DDS_WARNINGS]:
                    process.warn(warning)
                executor = make_executor(nodes[0].context)
                for node in nodes:
                    executor.add_node(node)
                refusals = [n.name_guard.refused for n in nodes if isinstance(n, RigNode)]
                spin_until(executor, stop, *process.end_latches(), *refusals,
                           context=nodes[0].context)
                if any(refusals):
                    return EXIT_NAME_TAKEN    # said by the node (one line naming the name)
                return process.after_spin(executor, stop)
            finally:
                process.close()
    except bad_input as exc:
        print(f"{program}: {bad_input_label}: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except (KeyboardInterrupt, ExternalShutdownException):
        return 0
