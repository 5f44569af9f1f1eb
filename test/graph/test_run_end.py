"""A graph of separate processes ends by itself with its run, and only with its own run.

The simulator latches the run's final /run/status; the trajectory node and the controllers exit
0 on it (`maryland_sim.ros.run_end`), so no process of the graph needs a signal from the test.
A node that starts after a run has ended (the simulator still up, its final status latched)
keeps running: that status is not its run's.
"""

from __future__ import annotations

from maryland_sim.bags.analysis import load_bag
from processes import PARAM_FILES, start_separate, wait_until

DURATION = 0.5
#: Wall seconds every other process may take to exit once the simulator has.
EXIT_BOUND = 30.0
GRAPH = ("limb1", "limb2", "limb3", "trajectory")


def test_a_separate_process_graph_ends_by_itself(graph, tmp_path):
    """The recorder and the marker node too: the recorder closes the bag at the simulator's
    final status, whole."""
    bag = tmp_path / "bag"
    graph.start("markers", "marker_node")
    start_separate(graph, "pid", DURATION, bag)
    assert graph.wait("sim", 180) == 0, graph.log("sim")
    for name in (*GRAPH, "recorder", "markers"):
        assert graph.wait(name, EXIT_BOUND) == 0, graph.log(name)[-3000:]
        assert "the run ended: completed at step 500" in graph.log(name), graph.log(name)[-2000:]
    series, info = load_bag(bag)
    assert info.status.state == "completed" and info.status.step == 500, info.status
    assert all(len(series[limb]) == 500 and info.limbs[limb].missing == 0 for limb in (1, 2, 3))


def test_a_final_status_of_an_earlier_run_ends_no_node(graph, tmp_path):
    """The simulator stays up after its run (exit_when_done false), its status latched: the
    run's own nodes end; a controller, a trajectory node, a recorder and a marker node started
    after it keep running."""
    start_separate(graph, "pid", DURATION, None, extra_sim=("-p", "exit_when_done:=false"))
    for name in GRAPH:
        assert graph.wait(name, 180) == 0, graph.log(name)[-3000:]
    assert graph.procs["sim"].poll() is None, graph.log("sim")
    graph.start("late_limb1", "controller_node", *PARAM_FILES, "-r",
                "__node:=limb1_controller", "-p", "limb:=1")
    graph.start("late_trajectory", "trajectory_node", *PARAM_FILES)
    graph.start("late_recorder", "recorder_node", "-p", f"output:={tmp_path / 'late_bag'}")
    graph.start("late_markers", "marker_node")
    # each late node takes the latched status and says it is not its run's end
    ignored = "/run/status completed at step 500 is not this run's end (this node has seen no " \
              "step of its run yet): ignored"
    recording_on = ("/run/status completed at step 500 came before any step was recorded: an "
                    "earlier run's end; recording on")
    not_its_run = ("/run/status completed at step 500 came before this run's 'running': an "
                   "earlier run's end, ignored")
    wait_until(lambda: ignored in graph.log("late_limb1") and ignored in
               graph.log("late_trajectory") and recording_on in graph.log("late_recorder")
               and not_its_run in graph.log("late_markers"), 60,
               "the late nodes taking the latched status")
    for name in ("late_limb1", "late_trajectory", "late_recorder", "late_markers"):
        assert graph.procs[name].poll() is None, graph.log(name)[-2000:]
        assert "the run ended" not in graph.log(name), graph.log(name)[-2000:]
        assert graph.stop(name) == 0, graph.log(name)[-2000:]
    assert graph.stop("sim") == 0, graph.log("sim")[-2000:]
