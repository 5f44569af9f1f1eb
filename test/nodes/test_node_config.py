"""config/nodes.yaml: every node section loads with --params-file and holds the node's defaults."""

from pathlib import Path

import pytest
import yaml

from maryland_control.controller_node import ControllerNode
from maryland_sim.nodes.recorder_node import RecorderNode
from maryland_sim.nodes.sim_node import SimNode
from maryland_sim.nodes.trajectory_node import TrajectoryNode

NODES_YAML = Path(__file__).resolve().parents[2] / "config" / "nodes.yaml"
CONFIG = NODES_YAML.parent


@pytest.mark.parametrize("make, name", [
    (lambda **kw: SimNode(**kw), "sim"),
    (lambda **kw: TrajectoryNode(**kw), "trajectory"),
    (lambda **kw: ControllerNode(2, **kw), "limb2_controller"),
    (lambda **kw: RecorderNode(**kw), "recorder"),
])
def test_each_section_is_declared_and_equals_the_default(context, make, name, tmp_path,
                                                          monkeypatch):
    monkeypatch.chdir(tmp_path)            # the recorder makes its default bag folder here
    section = yaml.safe_load(NODES_YAML.read_text())[name]["ros__parameters"]
    files = ["rig.yaml", "run.yaml", "controllers.yaml"]
    args = ["--ros-args"] + [a for f in files for a in ("--params-file", str(CONFIG / f))]
    first = {"output": str(tmp_path / "first")} if name == "recorder" else {}
    defaults = make(context=context, **first)
    expected = {k: defaults.get_parameter(k).value for k in section}
    expected.update({k: "" for k in first})   # the declared default of the output folder
    getattr(defaults, "close", lambda: None)()
    defaults.destroy_node()
    node = make(context=context, cli_args=args + ["--params-file", str(NODES_YAML)])
    try:
        assert node.get_name() == name
        for key, value in section.items():
            assert node.get_parameter(key).value == value == expected[key], key
    finally:
        close = getattr(node, "close", None)
        if close:
            close()
        node.destroy_node()
