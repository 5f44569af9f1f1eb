"""The serving rig's rules in-process (`nodes/experiment_server.py`): a goal's run is built over
the process's parameters with the goal's values; a goal the nodes refuse leaves no node behind
(not even the half-made one that raised), and a run's nodes, once destroyed, leave nothing in
the graph, the trajectory node's action server included, so the next goal's nodes take the
same names; the running SSE is the runner's."""

from __future__ import annotations

import dataclasses

import pytest

rclpy = pytest.importorskip("rclpy")

from maryland_sim.base.config import ConfigError, load_controllers, load_rig, load_run
from maryland_sim.base.experiment import ExperimentGoal
from maryland_sim.base.node_config import RigOptions
from maryland_sim.loop.runner import Runner
from maryland_sim.model.kinematics import WorkspaceError
from maryland_sim.nodes.experiment_server import FEEDBACK_EVERY, ExperimentRun
from maryland_sim.nodes.rig_nodes import destroy_nodes
from maryland_sim.ros.spinning import make_executor, spin_until

STEPS = 250


def rig_names(watcher) -> set[str]:
    """The names of the nodes on the graph but the watcher's own."""
    return {name for name, _ns in watcher.get_node_names_and_namespaces()} - {"watcher"}


@pytest.fixture
def serving_context(ros_domain_id):
    """A context whose global arguments are a rig's: the shipped files, llfc on every limb."""
    from maryland_sim.base.config import CONFIG_DIR
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=ros_domain_id, args=[
        "--ros-args", "--params-file", str(CONFIG_DIR / "rig.yaml"),
        "--params-file", str(CONFIG_DIR / "run.yaml"),
        "--params-file", str(CONFIG_DIR / "controllers.yaml"), "-p", "controller_type:=llfc"])
    watcher = rclpy.create_node("watcher", context=ctx)
    yield ctx, watcher
    watcher.destroy_node()
    ctx.try_shutdown()


@pytest.mark.parametrize("goal, error", [
    (ExperimentGoal(reference="{kind: waypoints, waypoint_times: [0.0, 1.0]}"), ConfigError),
    (ExperimentGoal(reference="{kind: hold, offset: [0.0, 0.0, 0.5]}"), WorkspaceError),
], ids=["the-simulator-refuses", "the-trajectory-node-refuses"])
def test_a_goal_the_nodes_refuse_leaves_no_node_behind(serving_context, goal, error):
    ctx, watcher = serving_context
    with pytest.raises(error):
        ExperimentRun(goal, RigOptions(), ctx)
    assert rig_names(watcher) == set()


def test_a_run_built_for_a_goal_equals_the_runner_and_leaves_nothing_when_destroyed(
        serving_context):
    ctx, watcher = serving_context
    duration = STEPS / 1000.0
    goal = ExperimentGoal(duration=duration, controllers=("pid", "fopid", "llfc"),
                          gains=("{pid: {ki: 0.1}}",))
    for _ in range(2):                      # the second run takes the same names
        run = ExperimentRun(goal, RigOptions(), ctx)
        reports: list = []
        run.score.report = lambda k, sse: reports.append((k, sse))
        assert rig_names(watcher) == {"sim", "trajectory", "limb1_controller",
                                      "limb2_controller", "limb3_controller", "markers"}
        assert run.nodes[2].controller_type == "pid" and run.nodes[2].config.pid.ki == 0.1
        executor = make_executor(ctx)
        for node in run.nodes:
            executor.add_node(node)
        spin_until(executor, run.sim.run_over, context=ctx)
        assert run.sim.status.state == "completed" and run.score.steps == STEPS
        destroy_nodes(run.nodes, executor)
        executor.shutdown()
        assert rig_names(watcher) == set()
        assert not [s for s, _ in watcher.get_service_names_and_types()
                    if "follow_joint_trajectory" in s]
    cfg = load_controllers()
    cfg = dataclasses.replace(cfg, pid=dataclasses.replace(cfg.pid, ki=0.1))
    expected = Runner(load_rig(), dataclasses.replace(load_run(), duration=duration),
                      cfg).run_one(("pid", "fopid", "llfc"))
    for limb in (1, 2, 3):
        assert run.score.sse[limb - 1] == pytest.approx(expected.totals[limb].sse_rad2,
                                                        rel=1e-9), f"limb {limb}"
    assert [k for k, _ in reports] == [k - 1 for k in range(FEEDBACK_EVERY, STEPS + 1,
                                                            FEEDBACK_EVERY)]
