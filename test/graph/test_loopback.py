"""DDS listens on loopback only: the UDP sockets of running rig processes, read from /proc.

The shipped Fast DDS profile (config/fastdds_profile.xml) alone keeps DDS on 127.0.0.1: its
UDPv4 transport is restricted to 127.0.0.1, its discovery locators are 127.0.0.1 unicast ones
(no multicast socket) and its initial peers are the domain's ports on 127.0.0.1. The
environment file setup.sh writes leaves ROS_AUTOMATIC_DISCOVERY_RANGE unset (with LOCALHOST,
rmw_fastrtps adds a UDPv4 transport of its own, on 0.0.0.0 and every interface's address). So
every UDP socket of a node started with `.venv/maryland.env` as shipped is on 127.0.0.1; a node
given an empty profile, or LOCALHOST, says that it listens beyond it.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest

from dds_domains import udp_sockets_of
from processes import REPO, executable, wait_until

ENV_FILE = Path(sys.prefix) / "maryland.env"


def tcp_listeners(pid: int) -> int:
    """Number of listening TCP sockets of `pid`."""
    inodes = {int(os.readlink(fd)[8:-1]) for fd in Path(f"/proc/{pid}/fd").iterdir()
              if os.readlink(fd).startswith("socket:[")}
    count = 0
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        for line in Path(table).read_text().splitlines()[1:]:
            f = line.split()
            if int(f[9]) in inodes and f[3] == "0A":
                count += 1
    return count


def shipped_env(domain: int) -> dict:
    """The environment of a shell that sourced the venv's maryland.env as setup.sh wrote it,
    from a clean one (PATH and HOME only), on `domain`."""
    if not ENV_FILE.is_file():
        pytest.skip(f"{ENV_FILE} is missing (scripts/setup.sh writes it)")
    clean = {"PATH": "/usr/bin:/bin", "HOME": os.environ.get("HOME", "/root"),
             "ROS_DOMAIN_ID": str(domain), "PYTHONUNBUFFERED": "1"}
    out = subprocess.run(["bash", "-c", f". '{ENV_FILE}' && env -0"], env=clean,
                         capture_output=True, check=True).stdout
    return dict(item.split("=", 1) for item in out.decode().split("\0") if "=" in item)


def sockets_once_up(proc: subprocess.Popen, least: int = 3) -> dict:
    """The UDP sockets of `proc` once it holds at least `least` of them and a second later
    (every transport open)."""
    wait_until(lambda: len(udp_sockets_of(proc.pid)) >= least, 60.0, "the node's DDS sockets")
    time.sleep(1.0)
    return udp_sockets_of(proc.pid)


def stop(proc: subprocess.Popen) -> None:
    os.killpg(proc.pid, 2)
    try:
        proc.wait(timeout=30)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, 9)
        proc.wait(timeout=10)


def test_the_env_file_leaves_the_discovery_range_to_the_profile():
    """setup.sh's environment file sets the rig's profile and not
    ROS_AUTOMATIC_DISCOVERY_RANGE (as the venv's file, when there is one, does too)."""
    template = (REPO / "scripts" / "setup.sh").read_text()
    assert not re.search(r"export ROS_AUTOMATIC_DISCOVERY_RANGE", template)
    assert "export FASTDDS_DEFAULT_PROFILES_FILE=" in template
    if ENV_FILE.is_file():
        text = ENV_FILE.read_text()
        assert "export ROS_AUTOMATIC_DISCOVERY_RANGE" not in text
        assert "config/fastdds_profile.xml" in text


def start_controller(env: dict, tmp_path: Path) -> tuple[subprocess.Popen, Path]:
    """A limb 1 controller node in `env`, its output in tmp_path/node.log."""
    log = tmp_path / "node.log"
    with open(log, "w") as out:
        node = subprocess.Popen([executable("controller_node"), "--ros-args", "-r",
                                 "__node:=limb1_controller"], env=env, stdout=out,
                                stderr=subprocess.STDOUT, start_new_session=True)
    return node, log


def test_a_node_started_with_the_env_file_as_shipped_is_on_loopback_only(ros_domain_id,
                                                                          tmp_path):
    env = shipped_env(ros_domain_id)
    assert "ROS_AUTOMATIC_DISCOVERY_RANGE" not in env
    node, log = start_controller(env, tmp_path)
    try:
        sockets = sockets_once_up(node)
        assert sockets and all(addr == "127.0.0.1" for addr, _p, _r in sockets.values()), \
            sockets
        assert tcp_listeners(node.pid) == 0
    finally:
        stop(node)
    assert "listens on every interface" not in log.read_text()


@pytest.mark.parametrize("variable", ["set", "unset"])
def test_a_running_rig_is_on_loopback_only(ros_env, variable):
    """Also without FASTDDS_DEFAULT_PROFILES_FILE: the node points it at the shipped profile."""
    env = dict(ros_env)
    if variable == "unset":
        env.pop("FASTDDS_DEFAULT_PROFILES_FILE", None)
    rig = subprocess.Popen([executable("rig"), "--ros-args", "-p", "run.duration:=600.0",
                            "-p", "exit_when_done:=false"], env=env,
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                           start_new_session=True)
    try:
        sockets = sockets_once_up(rig)
        assert all(addr == "127.0.0.1" for addr, _p, _r in sockets.values()), sockets
        assert tcp_listeners(rig.pid) == 0
    finally:
        stop(rig)


@pytest.mark.parametrize("variable, value, words", [
    ("FASTDDS_DEFAULT_PROFILES_FILE", "", "FASTDDS_DEFAULT_PROFILES_FILE is empty: Fast DDS's "
     "own defaults apply and this node listens on every interface, not only 127.0.0.1"),
    ("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST", "ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST: "
     "rmw_fastrtps adds UDP sockets on every interface"),
])
def test_a_node_says_when_it_listens_beyond_loopback(ros_env, tmp_path, variable, value, words):
    env = {**ros_env, variable: value}
    node, log = start_controller(env, tmp_path)
    try:
        wait_until(lambda: words in log.read_text(), 60.0, "the node's warning")
    finally:
        stop(node)
