"""The main job end to end, shortened: rig recorded, bag analysed, checked against the runner."""

import json

from maryland_sim.cli.main import main


def test_demo_records_analyses_and_matches_the_offline_runner(tmp_path, ros_domain_id, capsys):
    out = tmp_path / "demo"
    assert main(["demo", "--duration", "0.5", "--out", str(out),
                 "--domain", str(ros_domain_id)]) == 0
    text = capsys.readouterr().out
    assert f"ROS_DOMAIN_ID {ros_domain_id}" in text
    assert text.count("relative difference 0.0e+00") == 3
    report = json.loads((out / "report.json").read_text())
    assert report["bags"][0]["limbs"]["1"]["total"]["steps"] == 500
    for name in ("figures.csv", "tracking.png", "errors.png", "voltages.png"):
        assert (out / name).stat().st_size > 0
