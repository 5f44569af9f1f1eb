"""An outside controller (maryland_control.examples.outside_pid) drives limb 1 of the real graph.

It shares only the messages and the topic contract with the rig, and its plain PID gives the
offline runner's SSE for PID on every limb: the contract is what docs/DESIGN.md says it is.
"""

from __future__ import annotations

import dataclasses
import sys

import pytest

from maryland_sim.bags.analysis import load_bag
from maryland_sim.base.config import load_controllers, load_rig, load_run
from maryland_sim.loop.runner import Runner
from processes import PARAM_FILES

DURATION = 1.0


def test_an_outside_pid_on_limb_1_gives_the_runners_sse(graph, tmp_path):
    bag = tmp_path / "bag"
    run = ["-p", f"run.duration:={DURATION}"]
    wait = ["-p", "wait_for_subscribers:=2"]
    graph.start("recorder", "recorder_node", "-p", f"output:={bag}")
    graph.start_command("outside", [sys.executable, "-m", "maryland_control.examples.outside_pid",
                                    "--ros-args", "-p", "limb:=1", "-p", "use_sim_time:=true"])
    for limb in (2, 3):
        # one node per name: each controller named for its limb
        graph.start(f"limb{limb}", "controller_node", *PARAM_FILES, *run, *wait,
                    "-r", f"__node:=limb{limb}_controller", "-p", f"limb:={limb}",
                    "-p", "controller_type:=pid")
    graph.start("trajectory", "trajectory_node", *PARAM_FILES, *run, *wait)
    graph.start("sim", "sim_node", *PARAM_FILES, *run, "-p", "wait_for_subscribers:=2",
                "-p", "sync_every:=250")
    assert graph.wait("sim", timeout=120) == 0, graph.log("sim")[-3000:]
    graph.stop("recorder")
    expected = Runner(load_rig(), dataclasses.replace(load_run(), duration=DURATION),
                      load_controllers()).run_one(("pid", "pid", "pid"))
    series, _info = load_bag(bag)
    assert set(series[1].controller) == {"outside_pid"}
    for limb in (1, 2, 3):
        assert len(series[limb]) == expected.series[limb].step.size
        assert float((series[limb].error ** 2).sum()) == pytest.approx(
            expected.totals[limb].sse_rad2, rel=1e-9), f"limb {limb}"
