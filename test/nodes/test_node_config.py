"""The nodes' parameters: config/nodes.yaml is the schema's defaults, every node section loads, the
nodes reject the shared table of bad files (test/bad_inputs.py) with the offline loaders' very
messages, node names come from name= or a remap, and a recording rig's defaults never beat a
value the user gave."""

import subprocess
import sys
from pathlib import Path

import pytest
import yaml

rclpy = pytest.importorskip("rclpy")

from maryland_control.controllers import CONTROLLERS
from maryland_sim.bags.bagio import RIG_TOPIC_TYPES, STORAGES
from maryland_sim.base.config import ConfigError, load_controllers, load_rig, load_run
from maryland_sim.base.node_config import CONTROLLER_TYPES, RIG_TOPICS, STORAGE_CHOICES, nodes_yaml
from maryland_sim.nodes import (
    controller_node,
    sim_node,
)
from maryland_sim.nodes.controller_node import ControllerNode
from maryland_sim.nodes.recorder_node import RecorderNode
from maryland_sim.nodes.rig import build_nodes, rig_options
from maryland_sim.nodes.sim_node import SimNode
from maryland_sim.nodes.trajectory_node import TrajectoryNode
from maryland_sim.ros.parameters import params_file_warnings

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from bad_inputs import CASES, MAX_MESSAGE, params

NODES_YAML = Path(__file__).resolve().parents[2] / "config" / "nodes.yaml"
CONFIG = NODES_YAML.parent
LOADERS = {"rig": load_rig, "run": load_run, "controllers": load_controllers}
#: section -> (node main, program name, node class for the in-process check)
NODE_OF = {"rig": (sim_node.main, "sim_node", lambda **kw: SimNode(**kw)),
           "run": (sim_node.main, "sim_node", lambda **kw: SimNode(**kw)),
           "controllers": (controller_node.main, "controller_node",
                           lambda **kw: ControllerNode(1, **kw))}


def offline_message(path, section) -> str:
    with pytest.raises(ConfigError) as info:
        LOADERS[section](path)
    return str(info.value)


def ros_context(domain_id, *args):
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain_id, args=["test", "--ros-args", *args])
    return ctx


def test_nodes_yaml_is_written_from_the_schema():
    assert NODES_YAML.read_text() == nodes_yaml()


def test_choices_spelt_in_base_are_their_owners():
    assert CONTROLLER_TYPES == tuple(CONTROLLERS)
    assert STORAGE_CHOICES == STORAGES and list(RIG_TOPICS) == list(RIG_TOPIC_TYPES)


@pytest.mark.parametrize("make, name", [
    (lambda **kw: SimNode(**kw), "sim"),
    (lambda **kw: TrajectoryNode(**kw), "trajectory"),
    (lambda **kw: ControllerNode(2, **kw), "limb2_controller"),
    (lambda **kw: RecorderNode(**kw), "recorder"),
])
def test_each_section_is_declared_and_equals_the_default(context, make, name, tmp_path,
                                                          monkeypatch):
    monkeypatch.chdir(tmp_path)            # the recorder makes its default bag folder here
    section = yaml.safe_load(NODES_YAML.read_text())[f"/**/{name}"]["ros__parameters"]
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
            got = node.get_parameter(key).value
            got = list(got) if isinstance(got, (list, tuple)) else got
            assert got == value == (list(expected[key]) if isinstance(expected[key], (list, tuple))
                                    else expected[key]), key
    finally:
        close = getattr(node, "close", None)
        if close:
            close()
        node.destroy_node()


# ------------------------------------------------------------------ the shared bad-input table
@pytest.mark.parametrize("case_id, text, section, words, rcl_parses", CASES,
                         ids=[c[0] for c in CASES])
def test_node_main_rejects_the_file_as_the_offline_loader_does(tmp_path, capsys, monkeypatch,
                                                               ros_domain_id, case_id, text,
                                                               section, words, rcl_parses):
    monkeypatch.setenv("ROS_DOMAIN_ID", str(ros_domain_id))
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    offline = offline_message(path, section)
    main, prog, _ = NODE_OF[section]
    code = main([prog, "--ros-args", "--params-file", str(path)])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert err == f"{prog}: bad configuration: {offline}"
    assert "\n" not in err and len(err) < MAX_MESSAGE
    for w in words:
        assert w in err


@pytest.mark.parametrize("case_id, text, section, words, rcl_parses",
                         [c for c in CASES if c[4]], ids=[c[0] for c in CASES if c[4]])
def test_a_node_itself_rejects_what_rcl_passes(tmp_path, ros_domain_id, case_id, text, section,
                                               words, rcl_parses):
    """Built in a context whose arguments hold the file (no main to check it first), the node
    rejects it itself with the offline message, the file's name included."""
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    offline = offline_message(path, section)
    ctx = ros_context(ros_domain_id, "--params-file", str(path))
    try:
        with pytest.raises(ConfigError) as info:
            NODE_OF[section][2](context=ctx)
        assert str(info.value) == offline
    finally:
        ctx.try_shutdown()


@pytest.mark.parametrize("module, text, words", [
    ("maryland_sim.nodes.trajectory_node", "/**:\n\tros__parameters:\n", "not valid YAML"),
    ("maryland_sim.nodes.controller_node", "/**:\n  ros__parameters: 5\n",
     "expected a mapping of parameters, got 5"),
    ("maryland_sim.nodes.rig", params("rig: {masses: {m_pp: 5.0}}"),
     "rig.masses.m_pp: unknown key"),
    ("maryland_sim.nodes.recorder_node", "- a\n", "expected node sections at the top level"),
])
def test_a_node_process_says_one_line_and_exits_2(tmp_path, ros_env, module, text, words):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    proc = subprocess.run([sys.executable, "-m", module, "--ros-args", "--params-file", str(path)],
                          env=ros_env, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and str(path) in lines[0] and words in lines[0], proc.stderr


def test_a_bad_ros_argument_is_one_line_too(capsys, monkeypatch, ros_domain_id):
    """What rcl itself rejects (here a -p list of two types) is one line, not an RCLError."""
    monkeypatch.setenv("ROS_DOMAIN_ID", str(ros_domain_id))
    code = sim_node.main(["sim_node", "--ros-args", "-p", "run.reference.offset:=[1.0, 2]"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and err.startswith("sim_node: bad configuration: the ROS arguments were "
                                        "rejected") and "\n" not in err, err


def test_a_p_value_is_checked_like_a_file(context):
    ctx_args = ["--ros-args", "-p", "rig.masses.m_pp:=5.0"]
    with pytest.raises(ConfigError, match=r"^rig\.masses\.m_pp: unknown key"):
        SimNode(context=context, cli_args=ctx_args)


def test_two_wildcard_sections_give_the_nodes_the_offline_rig(tmp_path, ros_domain_id):
    text = ("/**:\n  ros__parameters:\n    rig: {gravity: 9.8, masses: {m_p: 0.6}}\n"
            "/**:\n  ros__parameters:\n    rig: {masses: {m_a: 0.3, m_p: 0.7}}\n")
    path = tmp_path / "two.yaml"
    path.write_text(text)
    ctx = ros_context(ros_domain_id, "--params-file", str(path))
    try:
        sim = SimNode(context=ctx)
        assert sim.rig == load_rig(path)
        assert (sim.rig.gravity, sim.rig.masses.m_a, sim.rig.masses.m_p) == (9.8, 0.3, 0.7)
    finally:
        ctx.try_shutdown()


# ------------------------------------------------------------------ names and the dump round trip
def test_controller_name_comes_from_name_or_remap(context):
    plain = ControllerNode(context=context)
    assert (plain.get_name(), plain.limb) == ("limb_controller", 1)
    plain.destroy_node()
    remapped = ControllerNode(context=context, cli_args=["--ros-args", "-r",
                                                         "__node:=limb3_controller"])
    assert (remapped.get_name(), remapped.limb) == ("limb3_controller", 3)
    remapped.destroy_node()
    given = ControllerNode(context=context, cli_args=["--ros-args", "-r", "__node:=left",
                                                      "-p", "limb:=2"])
    assert (given.get_name(), given.limb) == ("left", 2)
    given.destroy_node()


def test_a_dump_of_limb1_controller_brings_it_back(context, tmp_path, ros_domain_id):
    """`ros2 param dump /limb1_controller` then `controller_node --params-file dump.yaml`: under
    its own name the node takes the dump; under another, the file's section is reported."""
    from rclpy.parameter import Parameter
    tuned = ControllerNode(1, context=context, parameter_overrides=[
        Parameter("llfc.ku", value=3.25), Parameter("controller_type", value="pid")])
    values = {n: tuned.get_parameter(n).value for n in tuned.list_parameters([], 0).names}
    tuned.destroy_node()
    nested: dict = {}
    for name, value in values.items():          # what ros2 param dump writes
        *parents, leaf = name.split(".")
        d = nested
        for p in parents:
            d = d.setdefault(p, {})
        d[leaf] = list(value) if isinstance(value, (list, tuple)) else value
    dump = tmp_path / "dump.yaml"
    dump.write_text(yaml.safe_dump({"/limb1_controller": {"ros__parameters": nested}}))
    ctx = ros_context(ros_domain_id, "--params-file", str(dump))
    try:
        unnamed = ControllerNode(context=ctx)
        assert unnamed.config.llfc.ku != 3.25           # rcl gives it nothing of the dump ...
        (warning,) = params_file_warnings([dump], [unnamed])   # ... and that is said
        assert "/limb1_controller match no node here (/limb_controller)" in warning
        assert "-r __node:=limb1_controller" in warning
        unnamed.destroy_node()
        named = ControllerNode(context=ctx, cli_args=["--ros-args", "-r",
                                                      "__node:=limb1_controller"])
        assert named.config.llfc.ku == 3.25 and named.controller_type == "pid"
        assert named.limb == 1 and params_file_warnings([dump], [named]) == []
        named.destroy_node()
    finally:
        ctx.try_shutdown()


# ------------------------------------------------------------------ recording is a parameter
def test_recorder_output_in_a_params_file_records(tmp_path, ros_domain_id, monkeypatch):
    """`recorder: output:` in a file makes the rig record (no argv guessing); the recording
    defaults apply, and a value the user gave (-p wait_for_subscribers:=3) beats them."""
    monkeypatch.chdir(tmp_path)
    nodes_file = tmp_path / "nodes.yaml"
    nodes_file.write_text(f"recorder:\n  ros__parameters:\n    output: {tmp_path / 'bag'}\n")
    ctx = ros_context(ros_domain_id, "--params-file", str(nodes_file),
                      "-p", "trajectory:wait_for_subscribers:=3")
    nodes = []
    try:
        nodes = build_nodes(context=ctx)
        names = [n.get_name() for n in nodes]
        assert names[-2:] == ["recorder", "markers"] and (tmp_path / "bag").is_dir()
        sim, traj = nodes[0], nodes[1]
        # recording defaults; the simulator waits for trajectory, recorder and markers
        assert sim.options.wait_for_subscribers == 3 and sim.options.sync_every == 250
        assert nodes[2].wait_for_subscribers == 2
        assert traj.wait_for_subscribers == 3                               # the user's value
    finally:
        for n in nodes:
            getattr(n, "close", lambda: None)()
            n.destroy_node()
        ctx.try_shutdown()


def test_without_output_or_record_the_rig_does_not_record(tmp_path, ros_domain_id, monkeypatch):
    monkeypatch.chdir(tmp_path)
    ctx = ros_context(ros_domain_id, "-p", "sync_every:=10")
    try:
        nodes = build_nodes(context=ctx)
        assert [n.get_name() for n in nodes] == ["sim", "trajectory", "limb1_controller",
                                                 "limb2_controller", "limb3_controller",
                                                 "markers"]
        # the simulator waits for the trajectory and the marker node, the others for one
        assert nodes[0].options.wait_for_subscribers == 2 and nodes[0].options.sync_every == 10
        assert nodes[1].wait_for_subscribers == 1
        assert not (tmp_path / "results").exists()
        for n in nodes:
            n.destroy_node()
    finally:
        ctx.try_shutdown()


def test_a_rig_value_for_one_node_only_is_warned(tmp_path, context):
    path = tmp_path / "split.yaml"
    path.write_text("/**:\n  ros__parameters:\n    rig: {masses: {m_p: 0.5}}\n"
                    "sim:\n  ros__parameters:\n    rig: {masses: {m_p: 0.7}}\n")
    sim = SimNode(context=context)
    (warning,) = params_file_warnings([path], [sim])
    assert "sim sets rig.masses.m_p = 0.7 for itself while '/**' gives every node 0.5" in warning
    sim.destroy_node()


@pytest.mark.parametrize("value, words", [
    ("[4]", "limbs: 4 is outside the allowed range; expected a list of at least 1 distinct "
            "integers in [1, 3]"),
    ("[2,2]", "limbs: expected a list of at least 1 distinct integers in [1, 3], got [2, 2] "
              "(a repeat)"),
    ("[2.0]", "limbs: expected a list of at least 1 distinct integers in [1, 3], got [2.0]"),
])
def test_the_rigs_limbs_are_checked_naming_the_key(ros_domain_id, value, words):
    ctx = ros_context(ros_domain_id, "-p", f"limbs:={value}")
    try:
        with pytest.raises(ConfigError) as info:
            rig_options(context=ctx)
        assert str(info.value) == words
    finally:
        ctx.try_shutdown()


def test_the_rig_composes_only_the_chosen_limbs_controllers(ros_domain_id):
    ctx = ros_context(ros_domain_id, "-p", "limbs:=[1,3]")
    try:
        node, options = rig_options(context=ctx)
        assert options.limbs == (1, 3)
        nodes = build_nodes(record=False, context=ctx, limbs=options.limbs)
        names = [n.get_name() for n in nodes]
        assert "limb1_controller" in names and "limb3_controller" in names
        assert "limb2_controller" not in names
        for n in [*nodes, node]:
            n.destroy_node()
    finally:
        ctx.try_shutdown()
