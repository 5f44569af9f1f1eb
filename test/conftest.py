"""Shared test set-up.

Every DDS participant a test starts stays on this machine (the rig's Fast DDS profile: 127.0.0.1
only; ROS_AUTOMATIC_DISCOVERY_RANGE unset, whose LOCALHOST would add sockets on every interface)
and gets a ROS_DOMAIN_ID of its own from `ros_domain_id` (`dds_domains.py`: a domain no other
test and no participant on this machine is on), so tests never hear each other or anything off
the machine, in one pytest process, across pytest-xdist workers and across suites.
"""

import contextlib
import os
import sys
from pathlib import Path
from typing import Callable, ContextManager, Iterator

import pytest

from dds_domains import DomainPoolError, lease_domain, pool_from_env

REPO = Path(__file__).resolve().parent.parent
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

os.environ.pop("ROS_AUTOMATIC_DISCOVERY_RANGE", None)
os.environ.setdefault("FASTDDS_DEFAULT_PROFILES_FILE", str(REPO / "config" / "fastdds_profile.xml"))
os.environ.setdefault("MPLBACKEND", "Agg")

try:
    _pool = pool_from_env(os.environ.get("MARYLAND_TEST_DOMAINS", ""))
except DomainPoolError as exc:
    raise pytest.UsageError(str(exc)) from None

#: How long the participants a test started may take to leave its domain once it has ended.
DOMAIN_EMPTY_TIMEOUT = 10.0


@contextlib.contextmanager
def leased_domain() -> Iterator[int]:
    """A ROS_DOMAIN_ID that no other test on this machine uses and that no participant is on
    (`dds_domains`), held while the `with` block runs; at its end every participant started on
    it must have left it."""
    lease = lease_domain(_pool)
    try:
        yield lease.domain
        left = lease.leftovers(DOMAIN_EMPTY_TIMEOUT)
        if left:
            pytest.fail(f"ROS_DOMAIN_ID {lease.domain}: a participant the test started is still "
                        f"on the domain {DOMAIN_EMPTY_TIMEOUT:g} s after it ended: "
                        + "; ".join(f"pid {pid} {cmd}" for pid, cmd in left.items()))
    finally:
        lease.release()


def env_on_domain(domain: int) -> dict:
    """Environment for a process a test starts: loopback-only DDS on `domain`."""
    env = dict(os.environ)
    env.pop("ROS_AUTOMATIC_DISCOVERY_RANGE", None)
    env["ROS_DOMAIN_ID"] = str(domain)
    env["PYTHONUNBUFFERED"] = "1"
    env["PYTHONFAULTHANDLER"] = "1"        # a hung process's stacks on SIGABRT (Graph.wait)
    return env


@pytest.fixture
def ros_domain_id():
    """A domain of the test's own (`leased_domain`) for the test's whole run."""
    with leased_domain() as domain:
        yield domain


@pytest.fixture
def ros_env(ros_domain_id) -> dict:
    """Environment for a process a test starts: loopback-only DDS on the test's own domain."""
    return env_on_domain(ros_domain_id)


@pytest.fixture(scope="session")
def leased_ros_env() -> Callable[[], ContextManager[dict]]:
    """For fixtures that start processes shared by several read-only tests (one recording that
    several tests check): `with leased_ros_env() as env:` gives the environment of a domain of
    their own (`leased_domain`, `env_on_domain`)."""

    @contextlib.contextmanager
    def leased() -> Iterator[dict]:
        with leased_domain() as domain:
            yield env_on_domain(domain)

    return leased
