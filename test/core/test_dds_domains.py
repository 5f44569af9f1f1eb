"""The test suite's domain allocator: a domain with a participant on it, or held by another
test, is never handed out; a released domain goes to the back of the queue."""

import os
import socket

import pytest

import dds_domains
from dds_domains import (
    DomainPoolError,
    domain_in_use,
    domain_ports,
    holders,
    lease_domain,
    pool_from_env,
)


@pytest.fixture
def lock_dir(tmp_path, monkeypatch):
    monkeypatch.setattr(dds_domains, "LOCK_DIR", tmp_path / "locks")
    return tmp_path / "locks"


def test_the_pool_is_the_safe_domains_without_the_users_and_a_bad_range_names_the_rule():
    assert pool_from_env("") == tuple(d for d in range(1, 102) if d != 42)
    assert pool_from_env("40-44") == (40, 41, 43, 44)
    for spec, words in (("60", "expected LOW-HIGH"), ("9-3", "LOW <= HIGH"),
                        ("150-160", "1..101"), ("42-42", "without 42")):
        with pytest.raises(DomainPoolError, match=words):
            pool_from_env(spec)


def test_a_domain_held_by_another_lease_is_not_handed_out(lock_dir):
    first = lease_domain((90, 91))
    second = lease_domain((90, 91))
    assert {first.domain, second.domain} == {90, 91}
    with pytest.raises(DomainPoolError, match="no free DDS domain among 2"):
        lease_domain((90, 91), timeout=0.3)
    first.release()
    assert lease_domain((90, 91)).domain == first.domain
    second.release()


def test_a_domain_with_a_socket_in_its_port_range_is_skipped(lock_dir):
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.bind(("127.0.0.1", domain_ports(93)[10]))    # a participant's unicast port
    except OSError:
        pytest.skip("the port is taken on this machine")
    try:
        assert domain_in_use(93)
        assert os.getpid() in holders(93)
        lease = lease_domain((93, 94))
        assert lease.domain == 94
        assert lease.leftovers(0.0) == {}
        lease.release()
    finally:
        sock.close()
    assert not domain_in_use(93)


def test_the_domain_released_longest_ago_comes_first(lock_dir):
    a = lease_domain((95, 96, 97))
    b = lease_domain((95, 96, 97))
    c = lease_domain((95, 96, 97))
    order = [a.domain, b.domain, c.domain]
    for lease in (b, a, c):               # released in this order: b rested longest
        lease.release()
    again = [lease_domain((95, 96, 97)) for _ in range(3)]
    assert [lease.domain for lease in again] == [order[1], order[0], order[2]]
    for lease in again:
        lease.release()
