"""DDS listens on loopback only: the sockets a running rig holds, read from /proc.

The shipped Fast DDS profile (config/fastdds_profile.xml) restricts the UDPv4 transport to
127.0.0.1, so every socket a participant receives on is bound there. With
ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, rmw_fastrtps adds a UDPv4 transport of its own whose
output sockets bind the wildcard address and each interface's address on ephemeral ports; they
only send (to the 127.0.0.1 peers). This test holds the rig to exactly that: a wildcard socket
must leave a datagram sent to it over loopback unread, and the only other non-loopback sockets
are one ephemeral send socket per non-loopback interface address.
"""

from __future__ import annotations

import os
import socket
import subprocess
import time
from pathlib import Path

import pytest

from processes import executable, wait_until


def udp_sockets(pid: int) -> dict[int, tuple[str, int, int]]:
    """{inode: (local address, port, receive queue bytes)} of the UDP sockets `pid` holds."""
    inodes = set()
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        try:
            target = os.readlink(fd)
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(int(target[8:-1]))
    out = {}
    for line in Path("/proc/net/udp").read_text().splitlines()[1:]:
        f = line.split()
        inode = int(f[9])
        if inode in inodes:
            addr_hex, port_hex = f[1].split(":")
            addr = socket.inet_ntoa(int(addr_hex, 16).to_bytes(4, "little"))
            rx_queue = int(f[4].split(":")[1], 16)
            out[inode] = (addr, int(port_hex, 16), rx_queue)
    return out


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


def interface_addresses() -> list[str]:
    """This machine's non-loopback IPv4 interface addresses (SIOCGIFADDR per interface)."""
    import fcntl
    import struct

    out = []
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        for _index, name in socket.if_nameindex():
            try:
                packed = fcntl.ioctl(s.fileno(), 0x8915,   # SIOCGIFADDR
                                     struct.pack("256s", name.encode()[:15]))
            except OSError:                                  # no IPv4 address
                continue
            addr = socket.inet_ntoa(packed[20:24])
            if not addr.startswith("127."):
                out.append(addr)
    return out


@pytest.mark.parametrize("variable", ["set", "unset"])
def test_a_running_rig_receives_on_loopback_only(ros_env, tmp_path, variable):
    """Also without FASTDDS_DEFAULT_PROFILES_FILE: the node points it at the shipped profile."""
    env = dict(ros_env)
    if variable == "unset":
        env.pop("FASTDDS_DEFAULT_PROFILES_FILE", None)
    rig = subprocess.Popen([executable("rig"), "--ros-args", "-p", "run.duration:=600.0",
                            "-p", "exit_when_done:=false"], env=env,
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                           start_new_session=True)
    try:
        sockets = wait_until(lambda: len(udp_sockets(rig.pid)) >= 4 and udp_sockets(rig.pid),
                             timeout=60.0, what="the rig's DDS sockets")
        time.sleep(1.0)                        # every transport open
        sockets = udp_sockets(rig.pid)
        loopback = {i: s for i, s in sockets.items() if s[0].startswith("127.")}
        wildcard = {i: s for i, s in sockets.items() if s[0] == "0.0.0.0"}
        others = {i: s for i, s in sockets.items() if i not in loopback and i not in wildcard}
        assert loopback, sockets
        # a wildcard socket nobody reads: a datagram sent to it stays in its receive queue
        probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        for inode, (_addr, port, _rx) in wildcard.items():
            probe.sendto(b"maryland loopback probe", ("127.0.0.1", port))
        time.sleep(0.5)
        now = udp_sockets(rig.pid)
        read = [s for i, s in wildcard.items() if i in now and now[i][2] == 0]
        assert not read, f"sockets on all interfaces that read what they receive: {read}"
        low = int(Path("/proc/sys/net/ipv4/ip_local_port_range").read_text().split()[0])
        assert all(port >= low for _a, port, _r in others.values()), others
        assert sorted(a for a, _p, _r in others.values()) == sorted(interface_addresses()), \
            f"non-loopback sockets beyond one send socket per interface: {others}"
        assert tcp_listeners(rig.pid) == 0
    finally:
        os.killpg(rig.pid, 2)
        rig.wait(timeout=30)
