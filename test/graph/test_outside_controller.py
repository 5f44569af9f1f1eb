"""An outside controller (maryland_control.examples.outside_pid) drives limb 1 of the real graph.

It shares only the messages and the topic contract with the rig, and its plain PID gives the
offline runner's SSE for PID on every limb: the contract is what docs/DESIGN.md says it is.
"""

from __future__ import annotations

import dataclasses

import pytest

from maryland_sim.bags.analysis import load_bag
from maryland_sim.base.config import load_controllers, load_rig, load_run
from maryland_sim.loop.runner import Runner
from processes import PARAM_FILES

DURATION = 1.0


def test_an_outside_pid_on_limb_1_gives_the_runners_sse(graph, tmp_path):
    """The composed rig with `limbs:=[2,3]` leaves limb 1 to the installed example
    (`ros2 run maryland_sim outside_pid`); limb 2's controller type is its own
    (`limb2_controller:controller_type`). The outside node exits 0 by itself at the run's end."""
    bag = tmp_path / "bag"
    graph.start("outside", "outside_pid", "-p", "limb:=1", "-p", "use_sim_time:=true")
    graph.start("rig", "rig", *PARAM_FILES, "-p", f"run.duration:={DURATION}",
                "-p", "limbs:=[2,3]", "-p", "controller_type:=pid",
                "-p", "limb2_controller:controller_type:=fopid", "-p", f"output:={bag}")
    assert graph.wait("rig", timeout=120) == 0, graph.log("rig")[-3000:]
    assert graph.wait("outside", timeout=30) == 0, graph.log("outside")[-3000:]
    assert "the run ended (completed" in graph.log("outside")
    expected = Runner(load_rig(), dataclasses.replace(load_run(), duration=DURATION),
                      load_controllers()).run_one(("pid", "fopid", "pid"))
    series, _info = load_bag(bag)
    assert set(series[1].controller) == {"outside_pid"}
    assert set(series[2].controller) == {"fopid"}
    for limb in (1, 2, 3):
        assert len(series[limb]) == expected.series[limb].step.size
        assert float((series[limb].error ** 2).sum()) == pytest.approx(
            expected.totals[limb].sse_rad2, rel=1e-9), f"limb {limb}"
