"""Launch the rig as separate processes (wherever launch_ros is: a ROS 2 install, or the venv).

    ros2 launch maryland_sim rig.launch.py controller_type:=pid record:=true
    ros2 launch maryland_sim rig.launch.py namespace:=rig1 params_file:=short_run.yaml
    ros2 launch maryland_sim rig.launch.py limb1_controller_type:=pid limbs:=1,2

Thin on purpose: every value lives in the package's config/*.yaml (ROS 2 parameter files, the
nodes' own defaults in nodes.yaml); `params_file` adds a file of your own, applied last so its
values win (e.g. `/**: {ros__parameters: {run: {duration: 2.0}}}`). Each node gets its name here
(name=), so the
sections of nodes.yaml and of a `ros2 param dump` apply to it. `controller_type` is every
limb's controller, `limb<i>_controller_type` one limb's; `limbs` lists the limbs whose
controller the launch starts, the others being left to an outside controller (e.g. `ros2 run
maryland_sim outside_pid --ros-args -p limb:=3 -p use_sim_time:=true`), which the simulator
waits for as for its own. `namespace` (or a
`PushRosNamespace` around an include of this file) puts the whole rig, its topics and its clock
in a namespace, so rigs in different namespaces share a domain; every node follows its rig's
clock (`-r /clock:=clock`, see maryland_sim/base/topics.py). With a recorder, every lockstep
publisher waits for its subscription too and the simulator lets it catch up every 250 steps
(what the composed `rig` does by default, `node_config.RECORDING_DEFAULTS`); the simulator
waits for every joint_states subscriber (trajectory, recorder, marker node), and with a
recorder the marker node subscribes only once the recorder's subscription of its pictures has
matched (`wait_for_viewers`), so the bag has them from the run's first period.

The launch ends with the run, with the simulator's verdict: 0 when the run completed. The
simulator exits at the run's end and the trajectory node and the controllers on its final
/run/status (each by itself: launch signalling a process that is exiting can lose its exit
code), and so do the recorder (its bag closed) and the marker node; launch stops whatever of
the run is still up `RUN_END_GRACE` s after the simulator ended. A node
that exits non-zero (the simulator on a failed run, a controller on bad input) ends the launch
with a non-zero exit and the line `rig.launch.py: <node> failed (exit N): <its last error
line>` (the last line it wrote that is not an INFO or DEBUG log line). A node of the run killed
by a signal (`kill -9` of a controller) does not end the launch itself: the simulator stops the
run as `failed`, naming the limb, the bag records it, and the simulator's exit ends the launch
quoting that line.
"""

import os
import time

import launch.logging
from launch.actions import (
    DeclareLaunchArgument,
    EmitEvent,
    OpaqueFunction,
    RegisterEventHandler,
    TimerAction,
)
from launch.conditions import IfCondition
from launch.event_handlers import OnProcessExit, OnProcessIO
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration, PythonExpression
from launch_ros.actions import Node

from launch import LaunchDescription

#: Seconds a node has to stop after SIGINT before launch sends SIGTERM (launch's default, 5 s,
#: is short for a recorder closing its bag on a loaded machine).
STOP_TIMEOUT = 30
#: Seconds the trajectory node and the controllers have, after the simulator ended, to end by
#: themselves (on its final /run/status) before launch stops them.
RUN_END_GRACE = 20


def config_dir() -> str:
    """share/maryland_sim/config beside this file's launch/ (installed or in the source tree)."""
    here = os.path.join(os.path.dirname(os.path.abspath(__file__)), os.pardir, "config")
    if os.path.isfile(os.path.join(here, "rig.yaml")):
        return os.path.normpath(here)
    from ament_index_python.packages import get_package_share_directory
    return os.path.join(get_package_share_directory("maryland_sim"), "config")


class NodeFailure(RuntimeError):
    """A node of the rig exited non-zero; launch reports it and exits 1."""


def _failure_check(last_lines: dict, ending: "RunEnding"):
    """OnProcessExit action: a node that exited non-zero fails the launch, naming itself and
    the last error line it wrote on stderr. A node of the run (trajectory, a controller) killed
    by a signal while the simulator runs is left to the simulator, which stops the run as
    `failed` naming the limb or the node gone, and whose exit then fails the launch quoting
    that line (failing at once would stop the simulator first: its bag would say
    `interrupted`)."""
    def on_exit(event, context):
        if event.returncode == 0:
            return None
        name = getattr(event.action, "node_name", None) or event.action.process_details["name"]
        log = launch.logging.get_logger("rig.launch.py")
        if event.returncode < 0 and context.is_shutdown:
            # stopped by the launch's own SIGTERM/SIGKILL after the run ended: not the run's
            # verdict (that was the simulator's exit), but worth a line
            log.warning(f"{name} did not stop within {STOP_TIMEOUT} s of SIGINT and was killed "
                        f"(signal {-event.returncode})")
            return None
        if event.returncode < 0 and ending.is_run_node(event.action) and not ending.sim_ended:
            log.error(f"{name} was killed (signal {-event.returncode}); the simulator ends the "
                      f"run")
            return None
        why = last_lines.get(event.pid, "no error line")
        raise NodeFailure(f"rig.launch.py: {name} failed "
                          f"(exit {event.returncode}): {why}")
    return on_exit


#: The start of a log line below a warning (rcutils' console format): not an error line.
CHATTER = ("[INFO]", "[DEBUG]")


def _keep_last_line(last_lines: dict):
    """OnProcessIO action: remember each process's last non-empty stderr line that is not an
    INFO or DEBUG log line (an error, a warning, a traceback's last line)."""
    def on_stderr(event):
        lines = [ln.strip() for ln in event.text.decode(errors="replace").splitlines()
                 if ln.strip() and not ln.strip().startswith(CHATTER)]
        if lines:
            last_lines[event.pid] = lines[-1]
    return on_stderr


class RunEnding:
    """The end of the launch after the simulator's: the nodes of the run (trajectory,
    controllers, and the recorder and the marker node when launched) end by themselves on its
    final /run/status (none is signalled then: a signal that reaches a process while its
    interpreter finalises kills it, exit -2); a node still up after RUN_END_GRACE s is stopped
    with the launch."""

    def __init__(self, run_nodes):
        self.run_nodes = {id(node) for node in run_nodes}
        self.running = set(self.run_nodes)
        self.fallback: TimerAction | None = None
        self.sim_ended = False

    def is_run_node(self, action) -> bool:
        return id(action) in self.run_nodes

    def on_sim_exit(self, event, context):
        self.sim_ended = True
        actions = []
        if self.running:
            self.fallback = TimerAction(period=float(RUN_END_GRACE), actions=[
                EmitEvent(event=Shutdown(reason="the run ended; stopping what is still up"))])
            actions.append(self.fallback)
        return actions

    def on_run_node_exit(self, event, context):
        self.running.discard(id(event.action))
        if not self.running and self.fallback is not None:
            self.fallback.cancel()
        return None


def chosen_limbs(text: str) -> list[int]:
    """The limbs of a `limbs:=` argument ("1,2,3", "2 3" or "[2, 3]"), checked."""
    words = text.replace("[", " ").replace("]", " ").replace(",", " ").split()
    if not words or any(w not in ("1", "2", "3") for w in words) or len(set(words)) < len(words):
        raise NodeFailure(f"rig.launch.py: limbs:={text}: expected distinct limbs among 1, 2 "
                          "and 3, e.g. limbs:=1,2")
    return sorted(int(w) for w in words)


def _rig(context):
    config = config_dir()
    params = [os.path.join(config, f)
              for f in ("rig.yaml", "run.yaml", "controllers.yaml", "nodes.yaml")]
    profile = LaunchConfiguration("profile").perform(context)
    if profile:
        # a profile's values over the rig file (config/profiles/NAME.yaml, or a file)
        named = os.path.join(config, "profiles", f"{profile}.yaml")
        chosen = named if os.path.isfile(named) else profile
        if not os.path.isfile(chosen):
            raise NodeFailure(f"rig.launch.py: profile:={profile}: no such profile (one of "
                              f"config/profiles/*.yaml by name, or a file)")
        params.insert(1, os.path.abspath(chosen))
    rig_files = params[:2] if profile else params[:1]
    extra = LaunchConfiguration("params_file").perform(context)
    if extra and not os.path.isfile(extra):
        raise NodeFailure(f"rig.launch.py: params_file:={extra}: no such file")
    # the user's file comes last, so its values win over the launch's own
    mine = [os.path.abspath(extra)] if extra else []
    record = LaunchConfiguration("record")
    markers = LaunchConfiguration("markers")
    namespace = LaunchConfiguration("namespace")
    # the recording defaults, given only as launch arguments are: 1 / 0 without a recorder
    wait = PythonExpression(["2 if '", record, "' == 'true' else 1"])
    sim_wait = PythonExpression(["1 + ('", record, "' == 'true') + ('", markers,
                                 "' == 'true')"])
    # with a recorder the marker node takes joint states once its subscription has matched
    viewers = PythonExpression(["1 if '", record, "' == 'true' else 0"])
    sync = PythonExpression(["250 if '", record, "' == 'true' else 0"])
    graph = {"lockstep": LaunchConfiguration("lockstep"), "wait_for_subscribers": wait}
    common = {"namespace": namespace, "remappings": [("/clock", "clock")], "output": "screen",
              "sigterm_timeout": str(STOP_TIMEOUT)}
    sim = Node(package="maryland_sim", executable="sim_node", name="sim",
               parameters=params + [graph, {"wait_for_subscribers": sim_wait,
                                            "sync_every": sync}] + mine, **common)
    nodes = [
        sim,
        Node(package="maryland_sim", executable="trajectory_node", name="trajectory",
             parameters=params + [graph] + mine, **common),
    ] + [
        Node(package="maryland_sim", executable="controller_node", name=f"limb{i}_controller",
             parameters=params + [graph, {"limb": i,
                                          "controller_type": LaunchConfiguration(
                                              f"limb{i}_controller_type")}] + mine, **common)
        for i in chosen_limbs(LaunchConfiguration("limbs").perform(context))
    ]
    watchers = [
        Node(package="maryland_sim", executable="recorder_node", name="recorder",
             parameters=[os.path.join(config, "nodes.yaml"),
                         {"output": LaunchConfiguration("output"),
                          "storage": LaunchConfiguration("storage")}] + mine,
             condition=IfCondition(record), **common),
        Node(package="maryland_sim", executable="marker_node", name="markers",
             parameters=rig_files + [params[-1], {"wait_for_viewers": viewers}] + mine,
             condition=IfCondition(markers), **common),
    ]
    nodes += watchers
    # every launched node but the simulator ends by itself with the run
    run_nodes = [n for n in nodes[1:] if n.condition is None or n.condition.evaluate(context)]
    last_lines: dict = {}
    ending = RunEnding(run_nodes=run_nodes)
    return nodes + [
        RegisterEventHandler(OnProcessIO(on_stderr=_keep_last_line(last_lines))),
        # any node that fails ends the launch, non-zero, saying which and why
        RegisterEventHandler(OnProcessExit(on_exit=_failure_check(last_lines, ending))),
        # the run ends with the simulator; the launch once every node has stopped
        RegisterEventHandler(OnProcessExit(target_action=sim, on_exit=ending.on_sim_exit)),
    ] + [RegisterEventHandler(OnProcessExit(target_action=node, on_exit=ending.on_run_node_exit))
         for node in run_nodes]


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument("controller_type", default_value="llfc",
                              description="pid | fopid | fofp_fopid | llfc, on every limb"),
        *[DeclareLaunchArgument(f"limb{i}_controller_type",
                                default_value=LaunchConfiguration("controller_type"),
                                description=f"limb {i}'s controller (default: controller_type)")
          for i in (1, 2, 3)],
        DeclareLaunchArgument("limbs", default_value="1,2,3",
                              description="the limbs whose controller the launch starts; the "
                                          "others are left to an outside controller"),
        DeclareLaunchArgument("lockstep", default_value="true"),
        DeclareLaunchArgument("record", default_value="false"),
        DeclareLaunchArgument("markers", default_value="true",
                              description="run the marker node (rig/markers for RViz, Foxglove)"),
        DeclareLaunchArgument("namespace", default_value="",
                              description="namespace of the whole rig, e.g. rig1"),
        DeclareLaunchArgument("profile", default_value="",
                              description="ideal | lab (config/profiles/), or a file: the rig's "
                                          "sensing, actuation and friction over config/rig.yaml"),
        DeclareLaunchArgument("params_file", default_value="",
                              description="a ROS 2 parameter file applied over config/*.yaml"),
        DeclareLaunchArgument("output",
                              default_value=time.strftime("results/bags/rig_%Y%m%d_%H%M%S")),
        DeclareLaunchArgument("storage", default_value="mcap", description="mcap | sqlite3"),
        OpaqueFunction(function=_rig),
    ])
