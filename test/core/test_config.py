"""Loading the rig and run configuration: good files load, bad ones fail naming the file and key.

The bad files are the shared table `test/bad_inputs.py`, which test/nodes/test_node_config.py
runs through the nodes: both sides must give the same message.
"""

import sys
from pathlib import Path

import pytest

from maryland_sim.base.config import (
    CONFIG_DIR,
    ConfigError,
    Rig,
    Run,
    build,
    flatten,
    load_controllers,
    load_rig,
    load_run,
    read_parameters,
    unflatten,
)
from maryland_sim.base.schema import node_pattern_matches, parse_value, read_parameter_file

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from bad_inputs import CASES, MAX_MESSAGE, W, params

LOADERS = {"rig": load_rig, "run": load_run, "controllers": load_controllers}


def write(tmp_path, text, name="cfg.yaml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def offline_message(path, section) -> str:
    """The one-line message the offline loader of `section` gives for the file."""
    with pytest.raises(ConfigError) as info:
        LOADERS[section](path)
    return str(info.value)


def test_shipped_files_load_with_model_defaults():
    rig = load_rig()
    assert rig == Rig()
    assert rig.geometry.l2 == 0.35 and rig.motor.N == 20.0 and rig.home == (0.0, 0.0, 0.30)
    run = load_run()
    assert run.steps == 30000 and run.reference.kind == "paper"


@pytest.mark.parametrize("case_id, text, section, words, rcl_parses", CASES,
                         ids=[c[0] for c in CASES])
def test_bad_file_is_rejected_in_one_line_naming_the_file(tmp_path, case_id, text, section,
                                                          words, rcl_parses):
    path = write(tmp_path, text)
    message = offline_message(path, section)
    assert message.startswith(f"{path}: "), message
    assert "\n" not in message and len(message) < MAX_MESSAGE, message
    for w in words:
        assert w in message, f"{w!r} not in {message!r}"


@pytest.mark.parametrize("case_id, text, section, words, rcl_parses",
                         [c for c in CASES if "cannot" not in c[0] and "short" not in c[0]
                          and "upside" not in c[0] and "Nyquist" not in c[0]],
                         ids=lambda c: c if isinstance(c, str) else "")
def test_every_loader_rejects_a_bad_file_alike(tmp_path, case_id, text, section, words,
                                               rcl_parses):
    """A file-level fault (layout, name, value) is the file's, whichever section is read: the
    three loaders and the nodes all refuse it with one message."""
    path = write(tmp_path, text)
    messages = {name: offline_message(path, name) for name in LOADERS}
    assert len(set(messages.values())) == 1, messages


def test_missing_file():
    with pytest.raises(ConfigError, match="config file not found: /nonexistent/rig.yaml"):
        load_rig("/nonexistent/rig.yaml")


def test_two_wildcard_sections_merge_as_rcl_merges_them(tmp_path):
    """rcl merges both '/**' sections (and a key given twice takes the later value); PyYAML alone
    would keep only the last section."""
    text = (W + "    rig: {gravity: 9.8, masses: {m_p: 0.6}}\n"
            + W + "    rig: {masses: {m_a: 0.3, m_p: 0.7}}\n")
    rig = load_rig(write(tmp_path, text))
    assert (rig.gravity, rig.masses.m_a, rig.masses.m_p) == (9.8, 0.3, 0.7)


def test_numbers_are_typed_as_rcl_types_them(tmp_path):
    """1e3 and 1.0e9 are doubles (YAML 1.1 reads them as strings), a huge integer is a double."""
    path = write(tmp_path, params("a: 1e3\nb: 1.0e9\nc: 99999999999999999999\nd: -.inf\ne: 3"))
    (_, flat), = read_parameter_file(path)
    assert flat == {"a": 1000.0, "b": 1.0e9, "c": 1e20, "d": float("-inf"), "e": 3}
    assert parse_value("1.0e9") == 1.0e9 and parse_value("-.inf") == float("-inf")
    assert parse_value("fopid") == "fopid" and parse_value("3") == 3


def test_node_sections_of_every_node_merge_offline(tmp_path):
    text = (W + "    rig: {gravity: 9.8}\n"
            "sim:\n  ros__parameters:\n    rig: {masses: {m_p: 0.7}}\n")
    rig = load_rig(write(tmp_path, text))
    assert rig.gravity == 9.8 and rig.masses.m_p == 0.7 and rig.masses.m_a == 0.2
    assert (CONFIG_DIR / "rig.yaml").is_file()


def test_every_parameter_of_the_rig_may_share_a_file(tmp_path):
    """What the nodes take from one file (gains, node parameters) the offline loaders pass."""
    text = params("rig: {gravity: 9.8}\nrun: {duration: 2.0}\npid: {kp: 0.2}\nlockstep: true\n"
                  "controller_type: pid\nrecord: false")
    path = write(tmp_path, text)
    assert load_rig(path).gravity == 9.8 and load_run(path).duration == 2.0
    assert load_controllers(path).pid.kp == 0.2
    assert read_parameters(path)["controller_type"] == "pid"


@pytest.mark.parametrize("pattern, name, matches", [
    ("/**", "/sim", True), ("/**", "/ns/limb1_controller", True), ("sim", "/sim", True),
    ("/sim", "/sim", True), ("/limb1_controller", "/limb_controller", False),
    ("/ns/*", "/ns/sim", True), ("/ns/*", "/sim", False), ("/**/sim", "/a/b/sim", True),
    ("/**/sim", "/sim", True), ("trajectory", "/sim", False),
])
def test_node_patterns_match_as_rcl_matches_them(pattern, name, matches):
    assert node_pattern_matches(pattern, name) is matches


def test_flatten_unflatten_round_trip():
    flat = flatten(Run(), "run")
    assert flat["run.disturbance.frequency"][0] == 0.5
    assert "description" in flat["run.period"][1]
    nested = unflatten({k: v for k, (v, _) in flat.items()}, "run")
    assert build(Run, nested, "run") == Run()
