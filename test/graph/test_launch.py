"""`ros2 launch` of the rig's launch file: a short run, its exit code, a namespaced launch.

Runs where `ros2` (launch_ros) is on PATH and skips cleanly where it is not. The launch file
is this checkout's (launch/rig.launch.py, given as a path: the ament index entry points at the
checkout scripts/setup.sh ran in), once by package name, as the installed one (one launch
that two tests check), and once from a colcon workspace's install of a copy of the package.
Its nodes run this checkout's code (the venv's editable install). The run's length comes from
a params file (`params_file:=`), the way a user shortens it.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import os
import re
import shutil
import signal
import subprocess

import pytest

from maryland_sim.bags.analysis import load_bag
from maryland_sim.base.config import load_controllers, load_rig, load_run
from maryland_sim.loop.runner import Runner
from processes import REPO, wait_until
from test_namespaces import assert_namespaced_bag_equals_offline, offline_result

pytestmark = pytest.mark.skipif(shutil.which("ros2") is None,
                                reason="the ros2 command line (launch_ros) is not on PATH")

LAUNCH_FILE = REPO / "launch" / "rig.launch.py"
DURATION = 1.0


def short_run(tmp_path, duration: float = DURATION):
    path = tmp_path / "short_run.yaml"
    path.write_text(f"/**:\n  ros__parameters:\n    run:\n      duration: {duration}\n")
    return path


def start_launch(env, tmp_path, name: str, *arguments: str,
                 launch_file=LAUNCH_FILE) -> subprocess.Popen:
    """`ros2 launch <this checkout's launch file> ARGUMENTS` in a process group of its own,
    with SIGINT at its default (it must stop on Ctrl-C, see the ros2cli kit's README).
    `launch_file`: a path, or (package, file name) for the package-name form."""
    where = list(launch_file) if isinstance(launch_file, tuple) else [str(launch_file)]
    log = open(tmp_path / f"{name}.log", "w")
    proc = subprocess.Popen(["env", "--default-signal=INT", "ros2", "launch", *where,
                             *arguments], env=env, cwd=tmp_path, stdout=log,
                            stderr=subprocess.STDOUT, start_new_session=True)
    proc.log_path = tmp_path / f"{name}.log"
    return proc


def finish(proc: subprocess.Popen, timeout: float = 180.0) -> tuple[int, str]:
    """Wait for a launch to end by itself (bounded: SIGINT, then SIGKILL to its group)."""
    try:
        code = proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGINT)
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        raise AssertionError(f"the launch was still running after {timeout} s:\n"
                             + proc.log_path.read_text()[-3000:]) from None
    return code, proc.log_path.read_text()


#: The limbs' controllers of `launch_by_package_name`: limb 3 is the outside controller (a PID).
PACKAGE_LAUNCH_LIMBS = ("pid", "fopid", "outside_pid")


def launch_by_package_name(graph) -> None:
    """A recorded 2 s launch by package name (`ros2 launch maryland_sim rig.launch.py`),
    without FASTDDS_DEFAULT_PROFILES_FILE, in graph.workdir (launch.log, exit_code, bag): limb 2
    gets a controller type of its own, and limb 3 is left (`limbs:=1,2`) to the installed
    outside controller, started as a user would: `ros2 run maryland_sim outside_pid` (which
    must end with the run, exit 0)."""
    folder = graph.workdir
    graph.start_command("outside", ["ros2", "run", "maryland_sim", "outside_pid", "--ros-args",
                                    "-p", "limb:=3", "-p", "use_sim_time:=true"])
    env = dict(graph.env)
    env.pop("FASTDDS_DEFAULT_PROFILES_FILE", None)       # nothing the user must know to set
    code, _ = finish(start_launch(env, folder, "launch", "controller_type:=pid",
                                  "limb2_controller_type:=fopid", "limbs:=1,2", "record:=true",
                                  f"output:={folder / 'bag'}",
                                  f"params_file:={short_run(folder, 2.0)}",
                                  launch_file=("maryland_sim", "rig.launch.py")))
    (folder / "exit_code").write_text(str(code))
    assert graph.wait("outside", 30) == 0, graph.log("outside")[-3000:]


@pytest.fixture(scope="module")
def package_launch(recorded_once):
    """The launch of `launch_by_package_name`, made once, that the two tests below check:
    (exit code, log, bag folder, the offline run and result)."""
    folder = recorded_once("package-launch", launch_by_package_name)
    run = dataclasses.replace(load_run(), duration=2.0)
    expected = Runner(load_rig(), run, load_controllers()).run_one(("pid", "fopid", "pid"))
    return (int((folder / "exit_code").read_text()), (folder / "launch.log").read_text(),
            folder / "bag", run, expected)


def test_a_short_recorded_launch_exits_0_with_the_runners_sse(package_launch):
    """Without FASTDDS_DEFAULT_PROFILES_FILE too: every node applies the rig's profile itself
    (test/nodes/test_dds_profile.py checks it; with Fast DDS's 3 s heartbeat each
    `sync_every` wait would take seconds); the recorded run equals the offline runner."""
    code, log, bag, run, expected = package_launch
    assert code == 0, log[-3000:]
    done = re.search(rf"run complete: {run.steps} steps in ([0-9.]+) s wall", log)
    assert done, log[-3000:]
    assert "marker_node" in log and "failed" not in log
    assert_namespaced_bag_equals_offline(bag, "/", run, expected)


def test_the_package_name_form_finds_the_installed_launch_file(package_launch):
    """`ros2 launch maryland_sim rig.launch.py`: the launch file and the config through the
    ament index (in the venv: the share/maryland_sim folders scripts/setup.sh makes); the
    launch's `controller_type`, `limb2_controller_type` and `limbs` arguments give each limb its
    controller, limb 3 the outside one (`launch_by_package_name`)."""
    code, log, bag, run, expected = package_launch
    assert code == 0 and "was not found" not in log, log[-3000:]
    assert re.search(rf"run complete: {run.steps} steps", log), log[-3000:]
    assert "limb3_controller" not in log, log[-3000:]
    assert_namespaced_bag_equals_offline(bag, "/", run, expected)
    series, _info = load_bag(bag)
    assert [set(series[limb].controller) for limb in (1, 2, 3)] == [
        {name} for name in PACKAGE_LAUNCH_LIMBS]


@pytest.mark.parametrize("text, limbs", [("1,2,3", [1, 2, 3]), ("[3, 1]", [1, 3]), ("2", [2])])
def test_the_limbs_argument_names_the_limbs_the_launch_starts(text, limbs):
    assert launch_file_module().chosen_limbs(text) == limbs


@pytest.mark.parametrize("text", ["", "4", "1,1", "one", "0,2"])
def test_a_bad_limbs_argument_is_refused_naming_what_is_allowed(text):
    module = launch_file_module()
    with pytest.raises(module.NodeFailure, match=r"limbs:=.*: expected distinct limbs among 1, "
                                                 r"2 and 3"):
        module.chosen_limbs(text)


def launch_file_module():
    """launch/rig.launch.py, imported as a module."""
    spec = importlib.util.spec_from_file_location("rig_launch", LAUNCH_FILE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_a_failed_node_fails_the_launch_naming_it_and_why(ros_env, tmp_path):
    """Bounded by launch's own stop: the other nodes get STOP_TIMEOUT after SIGINT."""
    bound = 60.0 + launch_file_module().STOP_TIMEOUT
    code, log = finish(start_launch(ros_env, tmp_path, "launch", "controller_type:=lqr",
                                    f"params_file:={short_run(tmp_path)}"), timeout=bound)
    assert code != 0, log[-3000:]
    failures = [line for line in log.splitlines() if "rig.launch.py: /limb" in line]
    assert failures, log[-3000:]
    assert "_controller failed (exit " in failures[0], failures[0]
    assert "controller_type: expected one of 'pid', 'fopid', 'fofp_fopid', 'llfc', got 'lqr'" \
        in failures[0], failures[0]


def test_a_missing_params_file_fails_the_launch(ros_env, tmp_path):
    code, log = finish(start_launch(ros_env, tmp_path, "launch",
                                    f"params_file:={tmp_path / 'nowhere.yaml'}"), timeout=60.0)
    assert code != 0 and "params_file:=" in log and "no such file" in log, log[-3000:]


def test_an_include_under_push_ros_namespace_with_a_namespace_runs_beside_a_composed_rig(
        ros_env, tmp_path, graph):
    """A user's launch file that includes the rig's with `namespace:=rig1` inside a
    PushRosNamespace("lab") group: the rig runs in /lab/rig1 (the pushed namespace above the
    launch's own), beside the composed `rig` in /rig2 on one domain; both bags hold their own
    rig's topics only and give the offline runner's figures."""
    run, expected = offline_result("pid")
    outer = tmp_path / "outer.launch.py"
    outer.write_text(f"""
from launch import LaunchDescription
from launch.actions import GroupAction, IncludeLaunchDescription
from launch.launch_description_sources import PythonLaunchDescriptionSource
from launch_ros.actions import PushRosNamespace


def generate_launch_description():
    rig = IncludeLaunchDescription(
        PythonLaunchDescriptionSource({str(LAUNCH_FILE)!r}),
        launch_arguments={{"namespace": "rig1", "controller_type": "pid", "record": "true",
                           "output": {str(tmp_path / 'rig1')!r},
                           "params_file": {str(short_run(tmp_path))!r}}}.items())
    return LaunchDescription([GroupAction([PushRosNamespace("lab"), rig])])
""")
    launch = start_launch(ros_env, tmp_path, "launch", launch_file=outer)
    graph.start("rig2", "rig", "-r", "__ns:=/rig2", "-p", f"run.duration:={DURATION}",
                "-p", "controller_type:=pid", "-p", f"output:={tmp_path / 'rig2'}")
    code, log = finish(launch)
    assert code == 0, log[-3000:]
    assert graph.wait("rig2", 180) == 0, graph.log("rig2")
    for folder, ns in (("rig1", "/lab/rig1"), ("rig2", "/rig2")):
        assert_namespaced_bag_equals_offline(tmp_path / folder, ns, run, expected,
                                             rigs_on_domain=("/lab/rig1", "/rig2"))


def test_ctrl_c_of_a_recorded_launch_interrupts_the_run_and_closes_the_bag(ros_env, tmp_path):
    """SIGINT to the launch's process group, as a terminal's Ctrl-C sends it, mid-run: the
    simulator records `interrupted` at its step, the bag closes with it, the launch exits 0 and
    no node prints a traceback."""
    bag = tmp_path / "bag"
    launch = start_launch(ros_env, tmp_path, "launch", "controller_type:=pid", "record:=true",
                          f"output:={bag}", f"params_file:={short_run(tmp_path, 600.0)}")

    def recorded_bytes() -> int:
        return sum(f.stat().st_size for f in bag.glob("*.mcap")) if bag.exists() else 0

    # steps flushed to the bag (the recorder flushes every second of wall time)
    wait_until(lambda: recorded_bytes() > 100_000, 180.0, "the recorded launch stepping")
    os.killpg(launch.pid, signal.SIGINT)
    code, text = finish(launch, timeout=120.0)
    assert code == 0, text[-3000:]
    assert "Traceback" not in text and "FATAL" not in text, text[-3000:]
    _series, info = load_bag(bag)
    assert info.status is not None and info.status.state == "interrupted", info.status
    assert info.status.step > 0


#: What a colcon workspace's copy of the package holds (the rest of the checkout is not built).
WORKSPACE_PARTS = ("package.xml", "setup.py", "setup.cfg", "resource", "maryland_sim",
                   "maryland_control", "config", "launch", "README.md", "LICENSE")


def colcon_workspace(env, ws) -> dict:
    """Build this checkout's package in a colcon workspace `ws` as docs/ROS.md says (the
    interfaces come from the venv's prefix, as a distribution's would) and return the
    environment after `. install/setup.bash`."""
    src = ws / "src" / "maryland"
    src.mkdir(parents=True)
    for part in WORKSPACE_PARTS:
        source = REPO / part
        if source.is_dir():
            shutil.copytree(source, src / part,
                            ignore=shutil.ignore_patterns("__pycache__", "*.egg-info"))
        else:
            shutil.copy2(source, src / part)
    build = subprocess.run([shutil.which("colcon", path=env["PATH"]), "--log-base", "log",
                            "build", "--base-paths", "src/maryland"], cwd=ws, env=env,
                           capture_output=True, text=True, timeout=300)
    assert build.returncode == 0, build.stdout[-3000:] + build.stderr[-3000:]
    sourced = subprocess.run(["bash", "-c", ". install/setup.bash && env -0"], cwd=ws, env=env,
                             capture_output=True, timeout=60, check=True)
    return dict(item.split("=", 1) for item in sourced.stdout.decode().split("\0") if "=" in item)


def test_a_launch_from_a_colcon_workspace_runs_the_installed_package(ros_env, tmp_path):
    """`colcon build` then `ros2 launch maryland_sim rig.launch.py` from the workspace's
    install: the package resolves to the install (`ros2 pkg prefix`: its launch file, config
    and executables; its run.yaml is given another duration, which the run takes; the nodes run
    the workspace's installed copy of the modules, which loads the kernels the checkout compiled:
    numba's cache is keyed on a kernel's place in the package, not on the install's path), and
    the recorded run equals the runner's."""
    ws = tmp_path / "ws"
    env = colcon_workspace(ros_env, ws)
    installed = ws / "install" / "maryland_sim"
    run_yaml = installed / "share" / "maryland_sim" / "config" / "run.yaml"
    run_yaml.write_text(run_yaml.read_text().replace("duration: 30.0", "duration: 0.7"))
    prefix = subprocess.run(["ros2", "pkg", "prefix", "maryland_sim"], env=env,
                            capture_output=True, text=True, timeout=60, check=True)
    assert prefix.stdout.strip() == str(installed), prefix.stdout
    bag = tmp_path / "bag"
    code, log = finish(start_launch(env, tmp_path, "launch", "controller_type:=pid",
                                    "record:=true", f"output:={bag}",
                                    launch_file=("maryland_sim", "rig.launch.py")))
    assert code == 0, log[-3000:]
    assert "run complete: 700 steps" in log, log[-3000:]
    run, expected = offline_result("pid", 0.7)
    assert_namespaced_bag_equals_offline(bag, "/", run, expected)


def processes_of_group(pgid: int) -> dict[int, str]:
    """{pid: command line} of the processes in process group `pgid` (this machine's /proc)."""
    out = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = open(f"/proc/{entry}/stat").read()
            cmdline = open(f"/proc/{entry}/cmdline", "rb").read().replace(b"\0", b" ").decode()
        except OSError:
            continue
        if int(stat.rsplit(")", 1)[1].split()[2]) == pgid:
            out[int(entry)] = cmdline
    return out


def test_a_killed_controller_fails_the_recorded_launch_naming_the_limb(ros_env, tmp_path):
    """kill -9 of limb 2's controller mid-run: the simulator stops the run as `failed` naming
    limb 2, the bag records that status, and the launch exits non-zero with the simulator's
    error line quoted (not an INFO line)."""
    bag = tmp_path / "bag"
    launch = start_launch(ros_env, tmp_path, "launch", "controller_type:=pid", "record:=true",
                          "markers:=false", f"output:={bag}",
                          f"params_file:={short_run(tmp_path, 600.0)}")
    wait_until(lambda: bag.exists() and sum(f.stat().st_size for f in bag.glob("*.mcap"))
               > 100_000, 180.0, "the recorded launch stepping")
    (victim,) = [pid for pid, cmd in processes_of_group(launch.pid).items()
                 if "controller_node" in cmd and "limb2_controller" in cmd]
    os.kill(victim, signal.SIGKILL)
    code, log = finish(launch, timeout=120.0)
    assert code != 0, log[-3000:]
    summary = [line for line in log.splitlines()
               if "rig.launch.py: " in line and " failed (" in line]
    assert summary and "/sim failed (exit 1): " in summary[-1], log[-3000:]
    quoted = summary[-1].split("failed (exit 1): ", 1)[1]
    assert "[INFO]" not in quoted and "no command from limb 2" in quoted, quoted
    _series, info = load_bag(bag)
    assert info.status is not None and info.status.state == "failed", info.status
    assert info.status.limb == 2 and "limb 2" in info.status.reason, info.status
