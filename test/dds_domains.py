"""DDS domains for tests: each test gets a domain that no other test on this machine is using.

A domain is handed to a test only when
- it is free of every process on this machine: no UDP socket is bound in its port range
  (7400 + 250 d .. + 249, the RTPS well-known ports every Fast DDS participant of domain d
  binds), so no participant of an earlier test, of another suite or of a user's graph is on it;
- no other test holds it: an exclusive `flock` on one lock file per domain, held until the test
  has stopped everything it started, so pytest-xdist workers and suites of other checkouts on
  the same machine never share one;
- it has rested longest: among the free domains the one released longest ago (the lock file's
  modification time is its release time), so that a domain is reused as late as possible.

The domains are 1..101, the ones ROS 2 documents as safe on Linux for any number of
participants (the ones above overlap the kernel's ephemeral ports, and the CLI's `--domain`
takes 0..101), without 42, the default of `.venv/maryland.env` where a user's own graph may run.
MARYLAND_TEST_DOMAINS=LOW-HIGH narrows the pool.
"""

from __future__ import annotations

import fcntl
import os
import socket
import tempfile
import time
from pathlib import Path

#: The domain of `.venv/maryland.env`, where a user's own graph may be running: never a test's.
USER_DOMAIN = 42
SAFE_DOMAINS = tuple(d for d in range(1, 102) if d != USER_DOMAIN)
#: RTPS port mapping (DDSI-RTPS 9.6.1.1): PB + DG * domain, with a span of DG ports per domain.
PORT_BASE, DOMAIN_GAIN = 7400, 250
LOCK_DIR = Path(tempfile.gettempdir()) / "maryland-test-domains"


class DomainPoolError(RuntimeError):
    """No domain can be handed out (a bad MARYLAND_TEST_DOMAINS, or every domain busy)."""


def pool_from_env(spec: str) -> tuple[int, ...]:
    """The domains MARYLAND_TEST_DOMAINS=LOW-HIGH allows ('' for all the safe ones)."""
    if not spec:
        return SAFE_DOMAINS
    try:
        low, high = (int(v) for v in spec.split("-"))
    except ValueError:
        raise DomainPoolError(f"MARYLAND_TEST_DOMAINS={spec!r}: expected LOW-HIGH, two domain "
                              "ids, e.g. 60-99") from None
    domains = tuple(d for d in SAFE_DOMAINS if low <= d <= high)
    if low > high or not domains:
        raise DomainPoolError(f"MARYLAND_TEST_DOMAINS={spec}: the test domains are 1..101 without "
                              f"{USER_DOMAIN} (LOW <= HIGH), got {low}-{high}")
    return domains


def udp_table():
    """(local address, local port, socket inode, receive queue bytes) of every UDP socket on
    this machine, from the kernel's tables (IPv4 as dotted quads, IPv6 as the table's hex)."""
    for table in ("/proc/net/udp", "/proc/net/udp6"):
        try:
            lines = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            cols = line.split()
            addr_hex, port_hex = cols[1].rsplit(":", 1)
            addr = (socket.inet_ntoa(int(addr_hex, 16).to_bytes(4, "little"))
                    if len(addr_hex) == 8 else addr_hex)
            yield addr, int(port_hex, 16), cols[9], int(cols[4].split(":")[1], 16)


def udp_sockets():
    """(local port, socket inode) of every UDP socket on this machine (IPv4 and IPv6)."""
    for _addr, port, inode, _rx in udp_table():
        yield port, inode


def udp_sockets_of(pid: int) -> dict[str, tuple[str, int, int]]:
    """{inode: (local address, port, receive queue bytes)} of the UDP sockets `pid` holds."""
    inodes = set()
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        try:
            target = os.readlink(fd)
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    return {inode: (addr, port, rx) for addr, port, inode, rx in udp_table() if inode in inodes}


def bound_udp_ports() -> set[int]:
    """Every local UDP port bound on this machine."""
    return {port for port, _ in udp_sockets()}


def domain_ports(domain: int) -> range:
    """The RTPS port range of a domain."""
    start = PORT_BASE + DOMAIN_GAIN * domain
    return range(start, start + DOMAIN_GAIN)


def domain_in_use(domain: int, bound: set[int] | None = None) -> bool:
    """True while any process on this machine has a DDS participant on `domain`."""
    ports = domain_ports(domain)
    return any(p in ports for p in (bound_udp_ports() if bound is None else bound))


def holders(domain: int) -> dict[int, str]:
    """{pid: command} of every process holding a UDP socket in the domain's port range."""
    ports = domain_ports(domain)
    inodes = {f"socket:[{inode}]" for port, inode in udp_sockets() if port in ports}
    found = {}
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            if any(os.readlink(fd) in inodes for fd in (proc / "fd").iterdir()):
                cmd = (proc / "cmdline").read_bytes().replace(b"\0", b" ").decode()
                found[int(proc.name)] = cmd.strip()[:120]
        except OSError:
            continue
    return found


def descends_from(pid: int, ancestor: int) -> bool:
    """True if process `pid` is `ancestor` or one of its descendants (by /proc parent links)."""
    while pid > 1:
        if pid == ancestor:
            return True
        try:
            stat = Path(f"/proc/{pid}/stat").read_text()
        except OSError:
            return False
        pid = int(stat.rsplit(")", 1)[1].split()[1])
    return False


class DomainLease:
    """One domain held by one test: `domain`, and `release()` once the test has ended."""

    def __init__(self, domain: int, fd: int, path: Path):
        self.domain, self._fd, self._path = domain, fd, path

    def leftovers(self, timeout: float) -> dict[int, str]:
        """Wait until no participant of this process or its children is left on the domain;
        {pid: command} of those still there after `timeout` s (a participant of another
        process that took the domain without a lease is not this test's)."""
        deadline = time.monotonic() + timeout
        me = os.getpid()
        while True:
            if not domain_in_use(self.domain):
                return {}
            ours = {pid: cmd for pid, cmd in holders(self.domain).items()
                    if descends_from(pid, me)}
            if not ours or time.monotonic() > deadline:
                return ours
            time.sleep(0.05)

    def release(self) -> None:
        """Mark the release time (the pool's rest order) and unlock."""
        if self._fd < 0:
            return
        now = time.time_ns()                 # the fine clock: utime(None) is coarse
        os.utime(self._path, ns=(now, now))
        fcntl.flock(self._fd, fcntl.LOCK_UN)
        os.close(self._fd)
        self._fd = -1


def lease_domain(pool: tuple[int, ...], timeout: float = 60.0) -> DomainLease:
    """The free domain of `pool` that rested longest, locked for the caller."""
    LOCK_DIR.mkdir(parents=True, exist_ok=True)
    deadline = time.monotonic() + timeout
    while True:
        paths = [LOCK_DIR / f"{d}.lock" for d in pool]
        for path in paths:
            if not path.exists():         # touching an existing one would reset its rest
                path.touch()
        bound = bound_udp_ports()
        for path in sorted(paths, key=lambda q: q.stat().st_mtime_ns):
            domain = int(path.stem)
            if domain_in_use(domain, bound):
                continue
            fd = os.open(path, os.O_RDWR)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                os.close(fd)
                continue
            if domain_in_use(domain):       # taken between the listing and the lock
                fcntl.flock(fd, fcntl.LOCK_UN)
                os.close(fd)
                continue
            return DomainLease(domain, fd, path)
        if time.monotonic() > deadline:
            raise DomainPoolError(f"no free DDS domain among {len(pool)} for {timeout:g} s: "
                                  "every one is locked by a test or has a participant on it")
        time.sleep(0.1)
