"""A RunExperiment goal as the run's parameter overrides (`base.experiment`): which node gets
what, and the one-line errors, naming the goal's field and the key, of a goal a serving rig
rejects."""

from __future__ import annotations

import pytest

from maryland_sim.base.config import ConfigError, read_parameters
from maryland_sim.base.config import profile_path as shipped_profile
from maryland_sim.base.experiment import ExperimentGoal, run_overrides


def test_each_node_gets_the_goals_values_and_a_limb_its_own():
    o = run_overrides(ExperimentGoal(
        duration=2.0, controllers=("pid", "fopid", "llfc"),
        gains=("{pid: {kp: 0.2}}", "", "{llfc: {ku: 3.0}, options: {bumpless_tau: 0.1}}"),
        reference="{kind: hold, offset: [0.01, 0.0, 0.0]}",
        disturbance="{amplitude: 0.5, limb: 2}", profile="lab", record=True,
        output="bags/run1"))
    shared = {**read_parameters(shipped_profile("lab")), "run.duration": 2.0,
              "run.reference.kind": "hold", "run.reference.offset": [0.01, 0.0, 0.0],
              "run.disturbance.amplitude": 0.5, "run.disturbance.limb": 2}
    assert o.shared == shared and o.record
    assert o.node_values("sim") == shared == o.node_values("trajectory")
    assert o.node_values("limb1_controller") == {**shared, "controller_type": "pid",
                                                 "pid.kp": 0.2}
    assert o.node_values("limb2_controller") == {**shared, "controller_type": "fopid"}
    assert o.node_values("limb3_controller") == {**shared, "controller_type": "llfc",
                                                 "llfc.ku": 3.0, "options.bumpless_tau": 0.1}
    assert o.node_values("recorder") == {**shared, "output": "bags/run1"}


def test_an_empty_goal_changes_nothing_and_one_value_is_every_limbs():
    assert run_overrides(ExperimentGoal()).node_values("limb2_controller") == {}
    o = run_overrides(ExperimentGoal(controllers=("pid",), gains=("{pid: {kd: 0.01}}",)))
    for limb in (1, 2, 3):
        assert o.node_values(f"limb{limb}_controller") == {"controller_type": "pid",
                                                           "pid.kd": 0.01}
    assert o.node_values("sim") == {} and not o.record


@pytest.mark.parametrize("goal, words", [
    (ExperimentGoal(reference="{kind: circle}"),
     "reference: run.reference.kind: expected one of 'paper', 'hold', 'sinusoid', "
     "'waypoints', got 'circle'"),
    (ExperimentGoal(reference="{kindd: hold}"), "reference: run.reference.kindd: unknown key"),
    (ExperimentGoal(reference="[1.0, 2.0]"), "reference: expected a YAML mapping"),
    (ExperimentGoal(reference="{kind: [hold"), "reference: not valid YAML"),
    (ExperimentGoal(disturbance="{amplitude: 1}"), "disturbance: run.disturbance.amplitude: "
                                                   "expected a float"),
    (ExperimentGoal(disturbance="{limb: 4}"), "disturbance: run.disturbance.limb: 4 is outside "
                                              "the allowed range; expected an int in [1, 3]"),
    (ExperimentGoal(duration=-1.0), "duration: expected a length >= 0.0 s"),
    (ExperimentGoal(duration=float("nan")), "duration: expected a length >= 0.0 s"),
    (ExperimentGoal(duration=2e6), "duration: run.duration: 2000000.0 is outside the allowed "
                                   "range; expected a float in [0.0, 1000000.0] (s)"),
    (ExperimentGoal(controllers=("pid", "llfc")),
     "controllers: expected none, one for every limb or three (limb 1, 2, 3), got 2"),
    (ExperimentGoal(controllers=("pid", "lqr", "llfc")),
     "controllers (limb 2): controller_type: expected one of 'pid', 'fopid', 'fofp_fopid', "
     "'llfc', got 'lqr'"),
    (ExperimentGoal(gains=("{pid: {kp: -1.0}}",)), "gains (every limb): pid.kp: -1.0 is outside "
                                                  "the allowed range; expected a float in"),
    (ExperimentGoal(gains=("{run: {duration: 1.0}}", "", "")),
     "gains (limb 1): run.duration: not a controller's parameter; expected one of the sections "
     "pid, fopid, fofp_fopid, llfc, options"),
    (ExperimentGoal(gains=("{options: {fractional: {omega_low: 10.0, omega_high: 1.0}}}",)),
     "gains (every limb): options.fractional"),
    (ExperimentGoal(profile="labb"), "profile labb: no such profile; expected one of ideal, "
                                     "lab or a parameter file's path"),
    (ExperimentGoal(output="bags/x"), "output: given while record is false"),
])
def test_a_bad_goal_is_one_line_naming_the_field_and_the_key(goal, words):
    with pytest.raises(ConfigError) as exc:
        run_overrides(goal)
    text = str(exc.value)
    assert text.startswith(words), text
    assert "\n" not in text
