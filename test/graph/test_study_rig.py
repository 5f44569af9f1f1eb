"""The study's chosen gains reproduce their figures through the rig (the ROS 2 graph) on the
study's main profile (lab): the whole run's SSE (the paper's figure, which the study reports
beside its objective, the SSE after the settling window)."""

import json

import pytest

from maryland_sim.cli.main import main


def test_chosen_pid_gains_give_their_sse_through_the_rig(tmp_path, ros_domain_id, capsys):
    study_dir = tmp_path / "study"
    assert main(["study", "--quick", "--out", str(study_dir), "--no-plots"]) == 0
    assert json.loads((study_dir / "study.json").read_text())["main"] == "lab"
    study = json.loads((study_dir / "lab" / "study.json").read_text())
    capsys.readouterr()
    out = tmp_path / "demo"
    assert main(["demo", "--profile", "lab", "--controller", "pid", "--gains",
                 str(study_dir / "lab" / "gains" / "equal_effort.yaml"), "--duration",
                 str(study["duration"]), "--out", str(out), "--domain", str(ros_domain_id)]) == 0
    report = json.loads((out / "report.json").read_text())
    limb1 = report["bags"][0]["limbs"]["1"]["total"]
    chosen = study["choices"]["pid"]["equal_effort"]
    assert limb1["sse_rad2"] == pytest.approx(chosen["nominal"]["sse_rad2"], rel=1e-9)
