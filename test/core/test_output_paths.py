"""Every output path of every `maryland` subcommand is checked before any work: a path that
cannot serve is one line on stderr naming it and what is wrong, exit 2, no traceback. Also:
`animate --rig` with another rig than the recorded one, and `view --serve` on a taken port."""

import dataclasses
import os
import socket
from pathlib import Path

import numpy as np
import pytest

from bag_helpers import write_series_bag
from maryland_sim.base.config import CONFIG_DIR, load_rig, load_run
from maryland_sim.cli.main import main
from maryland_sim.loop.runner import Runner, platform_positions

#: subcommand -> argv before --out (a missing bag where one is needed: the output is checked
#: first), and whether --out names a folder or a file.
FOLDER_COMMANDS = {
    "simulate": ["simulate", "--duration", "0.01"],
    "compare": ["compare", "--duration", "0.01", "--no-plots"],
    "demo": ["demo", "--duration", "0.01"],
    "tune": ["tune", "--controller", "pid", "--population", "4", "--generations", "1",
             "--duration", "0.01", "--quiet"],
    "study": ["study", "--quick", "--no-plots"],
    "analyze": ["analyze", "no-such-bag"],
}
FILE_COMMANDS = {
    "animate": ["animate", "no-such-bag"],
    "view": ["view", "no-such-bag"],
}
ROOT = os.geteuid() == 0


def _one_line_exit_2(capsys, argv, path, *needles) -> str:
    code = main([*argv, "--out", str(path)])
    captured = capsys.readouterr()
    err = captured.err
    assert code == 2, err
    assert "Traceback" not in err and len(err.splitlines()) == 1, err
    assert err.startswith(f"maryland {argv[0]}: --out {path}: "), err
    for needle in needles:
        assert needle in err, err
    return err


def _cases(kind: str):
    """(id, make(tmp) -> (path, needles)) of the bad output paths for a folder or a file."""
    def a_file(tmp):
        (tmp / "taken").write_text("x")
        return tmp / "taken", ["a file, not a folder"]

    def a_folder(tmp):
        (tmp / "taken.gif").mkdir()
        return tmp / "taken.gif", ["a folder, not a file"]

    def under_a_file(tmp):
        (tmp / "plain").write_text("x")
        return tmp / "plain" / "sub" / ("out" if kind == "folder" else "run.gif"), [
            f"{tmp / 'plain'} is a file, not a folder"]

    def under_proc(tmp):
        if kind == "folder":
            return Path("/proc/maryland-out"), ["cannot create the folder ("]
        return Path("/proc/run.gif"), ["cannot write in /proc ("]

    def dev_full(tmp):
        return Path("/dev/full"), [f"a device, not a {kind}"]

    def read_only(tmp):
        if ROOT:
            pytest.skip("root writes in a read-only folder anyway (see the /proc case)")
        d = tmp / "read-only"
        d.mkdir()
        d.chmod(0o555)
        if kind == "folder":
            return d, ["cannot write in the folder (Permission denied)"]
        return d / "run.gif", [f"cannot write in {d} (Permission denied)"]

    first = a_file if kind == "folder" else a_folder
    return [(first.__name__, first), ("under_a_file", under_a_file),
            ("unwritable_under_proc", under_proc), ("dev_full", dev_full),
            ("read_only", read_only)]


TABLE = ([pytest.param(argv, make, id=f"{cmd}-{cid}") for cmd, argv in FOLDER_COMMANDS.items()
          for cid, make in _cases("folder")]
         + [pytest.param(argv, make, id=f"{cmd}-{cid}") for cmd, argv in FILE_COMMANDS.items()
            for cid, make in _cases("file")])


@pytest.mark.parametrize("argv, make", TABLE)
def test_every_bad_output_path_is_one_line_exit_2(capsys, tmp_path, argv, make):
    path, needles = make(tmp_path)
    _one_line_exit_2(capsys, argv, path, *needles)
    assert not Path("/proc/maryland-out").exists()


def test_the_demo_refuses_a_file_where_it_records_its_bag(capsys, tmp_path):
    (tmp_path / "bag").write_text("mine")
    assert main(["demo", "--duration", "0.01", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.splitlines() == [f"maryland demo: --out {tmp_path}: {tmp_path / 'bag'} is not a "
                                "folder; the demo records its bag there (move it away)"]
    assert (tmp_path / "bag").read_text() == "mine"


# ------------------------------------------------------------------------- animate --rig
@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """A bag of an offline run of the default rig, with the platform position it recorded."""
    tmp = tmp_path_factory.mktemp("recorded")
    rig = load_rig()
    run = dataclasses.replace(load_run(), duration=0.3)
    result = Runner(rig, run).run_one(("pid", "pid", "pid"))
    theta = np.stack([result.series[i].position for i in (1, 2, 3)], axis=1)
    platform = {"position": platform_positions(rig.vector(), theta)}
    with_platform = write_series_bag(tmp / "with-platform", result.series, run.period,
                                     platform=platform)
    without = write_series_bag(tmp / "without-platform", result.series, run.period)
    return tmp, with_platform, without


def test_animate_draws_the_recorded_rig(recorded, capsys):
    tmp, bag, _ = recorded
    assert main(["animate", str(bag), "--out", str(tmp / "ok.gif"), "--speed", "1.0"]) == 0
    assert (tmp / "ok.gif").stat().st_size > 0 and capsys.readouterr().err == ""


def test_animate_refuses_another_rig_than_the_recorded_one(recorded, capsys):
    tmp, bag, _ = recorded
    other = tmp / "other-rig.yaml"
    other.write_text("/**:\n  ros__parameters:\n    rig:\n      geometry:\n        l1: 0.21\n")
    assert main(["animate", str(bag), "--rig", str(other), "--out", str(tmp / "no.gif")]) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert err.startswith(f"maryland animate: --rig {other}: not the rig this bag was recorded "
                          "with: at "), err
    assert not (tmp / "no.gif").exists()


def test_animate_says_when_the_bag_cannot_tell_the_rig(recorded, capsys):
    tmp, _, bag = recorded
    assert main(["animate", str(bag), "--out", str(tmp / "unchecked.gif"), "--speed",
                 "1.0"]) == 0
    err = capsys.readouterr().err.splitlines()
    assert err == [f"maryland animate: warning: {bag} holds no platform/position to check "
                   f"{CONFIG_DIR / 'rig.yaml'} against; drawn with that rig's geometry as given"]


# --------------------------------------------------------------------- view --serve --port
@pytest.mark.parametrize("host", ["127.0.0.1", "0.0.0.0"])
def test_view_serve_on_a_taken_port_says_so(capsys, tmp_path, host):
    with socket.socket() as holder:
        holder.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        holder.bind((host, 0))
        holder.listen()
        port = holder.getsockname()[1]
        code = main(["view", "no-such-bag", "--out", str(tmp_path / "run.rrd"), "--serve",
                     "--port", str(port)])
    assert code == 2
    assert capsys.readouterr().err.splitlines() == [
        f"maryland view: --port {port}: 127.0.0.1:{port} is taken by another program (Address "
        "already in use); give a free port, or 0 for any free one"]


def test_a_port_left_by_a_closed_server_counts_as_free():
    from maryland_sim.bags.rerun_view import check_port_free

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
    check_port_free(port)
    check_port_free(0)
