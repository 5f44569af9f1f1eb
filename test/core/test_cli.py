"""The maryland CLI: bad input is a message naming the option and what is allowed, exit 2."""

import dataclasses
import json

import pytest

from maryland_sim.base.config import load_controllers, load_rig, load_run
from maryland_sim.cli.main import main
from maryland_sim.loop.runner import Runner, Switch


@pytest.mark.parametrize("argv, message", [
    (["simulate", "--controller", "foo"],
     "maryland simulate: --controller: 'foo' is not a controller; allowed: pid, fopid, "
     "fofp_fopid, llfc"),
    (["simulate", "--duration", "1.0", "--switch", "0.5:4:llfc"],
     "maryland simulate: --switch '0.5:4:llfc': expected a limb 1, 2 or 3 and a time inside the "
     "run, (0, 1) s"),
    (["simulate", "--duration", "0.01", "--switch", "5.0:1:llfc"],
     "maryland simulate: --switch '5.0:1:llfc': expected a limb 1, 2 or 3 and a time inside the "
     "run, (0, 0.01) s"),
    (["simulate", "--switch", "soon"],
     "maryland simulate: --switch 'soon': expected TIME:LIMB:CONTROLLER, e.g. 5.0:1:llfc"),
    (["simulate", "--duration", "inf"],
     "maryland simulate: --duration: expected a positive, finite number of seconds, got inf"),
    (["compare", "--only", "foo"],
     "maryland compare: --only: 'foo' is not a controller; allowed: pid, fopid, fofp_fopid, llfc"),
    (["simulate", "--rig", "/nonexistent/rig.yaml"],
     "maryland simulate: config file not found: /nonexistent/rig.yaml"),
    # a goal for a serving rig, checked before anything is sent (no rig needed)
    (["experiment", "--reference", "{kind: circle}"],
     "maryland experiment: reference: run.reference.kind: expected one of 'paper', 'hold', "
     "'sinusoid', 'waypoints', got 'circle'"),
    (["experiment", "--controller", "pid", "lqr"],
     "maryland experiment: controllers: expected none, one for every limb or three (limb 1, 2, "
     "3), got 2"),
    (["experiment", "--gains", "{pid: {kp: 1}}"],
     "maryland experiment: gains (every limb): pid.kp: expected a float in [0.0, 1000000.0] "
     "(V/deg), got 1 (write 1.0, not 1)"),
])
def test_bad_input_is_one_line_naming_it(capsys, argv, message):
    assert main(argv) == 2
    captured = capsys.readouterr()
    assert captured.err.splitlines() == [message] and captured.out == ""


def test_simulate_prints_and_writes_the_runners_figures(capsys, tmp_path):
    assert main(["simulate", "--controller", "pid", "--duration", "0.2", "--switch",
                 "0.1:2:llfc", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    run = dataclasses.replace(load_run(), duration=0.2)
    expected = Runner(load_rig(), run, load_controllers()).run_one(
        ("pid", "pid", "pid"), switches=[Switch(100, 2, "llfc")])
    table = {line.split()[0]: line.split()[1:] for line in out.splitlines()
             if line[:1] in "123" and len(line.split()) == 8}
    assert set(table) == {"1", "2", "3"}
    for limb in (1, 2, 3):
        f = expected.totals[limb]
        assert table[str(limb)] == [
            "pid/llfc" if limb == 2 else "pid", f"{f.sse_rad2:.5e}", f"{f.sse_deg2:.5e}",
            f"{f.iae:.3e}", f"{f.rms:.3e}", f"{f.max_abs:.3e}", f"{f.effort:.4e}"]
    written = json.loads((tmp_path / "simulate.json").read_text())
    assert written["stable"] is True and written["failure"] is None
    for limb in (1, 2, 3):
        assert written["limbs"][str(limb)] == expected.totals[limb].as_dict()
