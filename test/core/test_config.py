"""Loading the rig and run configuration: good files load, bad ones fail naming the key."""

import pytest

from maryland_sim.base.config import (CONFIG_DIR, ConfigError, Rig, Run, flatten, load_rig, load_run,
                                 unflatten, build)


def write(tmp_path, text, name="cfg.yaml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_shipped_files_load_with_model_defaults():
    rig = load_rig()
    assert rig == Rig()
    assert rig.geometry.l2 == 0.35 and rig.motor.N == 20.0 and rig.home == (0.0, 0.0, 0.30)
    run = load_run()
    assert run.steps == 30000 and run.reference.kind == "paper"


def test_plain_mapping_without_ros_wrapper(tmp_path):
    rig = load_rig(write(tmp_path, "rig:\n  geometry:\n    l1: 0.25\n"))
    assert rig.geometry.l1 == 0.25 and rig.geometry.l2 == 0.35


@pytest.mark.parametrize("text, key, allowed", [
    ("rig:\n  geometry:\n    l3: 0.1\n", "rig.geometry.l3", "allowed keys"),
    ("rig:\n  masses:\n    m_p: 1\n", "rig.masses.m_p", "write 1.0"),
    ("rig:\n  masses:\n    m_p: -0.5\n", "rig.masses.m_p", "outside the allowed range"),
    ("rig:\n  motor:\n    R: fast\n", "rig.motor.R", "expected a float"),
    ("rig:\n  home: [0.0, 0.0]\n", "rig.home", "3 floats"),
    ("rig:\n  geometry:\n    l2: 0.05\n  home: [0.0, 0.1, 0.3]\n", "rig.geometry.l2", "too short"),
    ("rig:\n  geometry:\n    l2: 0.02\n", "rig.geometry", "cannot reach"),
    ("rig:\n  geometry:\n    l1: 0.01\n", "rig.geometry", "cannot reach"),
    ("rigg: {}\n", "rigg", "expected 'rig'"),
])
def test_bad_rig_names_key(tmp_path, text, key, allowed):
    with pytest.raises(ConfigError) as info:
        load_rig(write(tmp_path, text))
    assert key in str(info.value) and allowed in str(info.value)


@pytest.mark.parametrize("text, key", [
    ("run:\n  reference:\n    kind: spiral\n", "run.reference.kind"),
    ("run:\n  substeps: 2.0\n", "run.substeps"),
    ("run:\n  disturbance:\n    limb: 4\n", "run.disturbance.limb"),
    ("run:\n  reference:\n    kind: waypoints\n    waypoint_times: [0.0, 2.0]\n", "waypoint_x"),
    ("run:\n  duration: 0.0001\n", "run.duration"),
])
def test_bad_run_names_key(tmp_path, text, key):
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        load_run(write(tmp_path, text))


def test_missing_file_and_bad_yaml(tmp_path):
    with pytest.raises(ConfigError, match="not found"):
        load_rig(tmp_path / "nope.yaml")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_rig(write(tmp_path, "rig: [\n"))


def test_flatten_unflatten_round_trip():
    flat = flatten(Run(), "run")
    assert flat["run.disturbance.frequency"][0] == 0.5
    assert "description" in flat["run.period"][1]
    nested = unflatten({k: v for k, (v, _) in flat.items()}, "run")
    assert build(Run, {**nested, "reference": {k: tuple(v) if isinstance(v, list) else v
                                               for k, v in nested["reference"].items()}},
                 "run") == Run()


def test_ros_parameter_file_sections_merge(tmp_path):
    text = ("/**:\n  ros__parameters:\n    rig:\n      gravity: 9.8\n"
            "sim:\n  ros__parameters:\n    rig:\n      masses:\n        m_p: 0.7\n")
    rig = load_rig(write(tmp_path, text))
    assert rig.gravity == 9.8 and rig.masses.m_p == 0.7 and rig.masses.m_a == 0.2
    assert (CONFIG_DIR / "rig.yaml").is_file()
