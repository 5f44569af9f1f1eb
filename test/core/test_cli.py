"""The maryland CLI: bad input is a message naming the option and what is allowed, exit 2."""

import pytest

from maryland_sim.cli.main import main


@pytest.mark.parametrize("argv, message", [
    (["simulate", "--controller", "foo"], "--controller: 'foo' is not a controller; allowed: pid"),
    (["simulate", "--duration", "1.0", "--switch", "0.5:4:llfc"], "a limb 1, 2 or 3"),
    (["simulate", "--duration", "0.01", "--switch", "5.0:1:llfc"], "a time inside the run"),
    (["simulate", "--switch", "soon"], "expected TIME:LIMB:CONTROLLER"),
    (["simulate", "--duration", "inf"], "positive, finite"),
    (["compare", "--only", "foo"], "--only: 'foo' is not a controller"),
    (["simulate", "--rig", "/nonexistent/rig.yaml"], "config file not found"),
])
def test_bad_input_is_a_message_not_a_traceback(capsys, argv, message):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err


def test_simulate_prints_sse_per_limb(capsys, tmp_path):
    assert main(["simulate", "--controller", "pid", "--duration", "0.2", "--switch",
                 "0.1:2:llfc", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "pid/llfc" in out and out.count("\n") >= 4
    assert (tmp_path / "simulate.json").is_file()
