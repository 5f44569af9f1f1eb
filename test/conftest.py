"""Shared test set-up.

Every DDS participant a test starts stays on this machine (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST)
and gets a ROS_DOMAIN_ID of its own from `ros_domain_id`, so tests never hear each other or
anything off the machine.
"""

import itertools
import os
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("FASTDDS_DEFAULT_PROFILES_FILE", str(REPO / "config" / "fastdds_profile.xml"))
os.environ.setdefault("MPLBACKEND", "Agg")

# Domain ids 1..100 are handed out in turn; the start depends on the process id so that two
# suites running at once on one machine are unlikely to collide. MARYLAND_TEST_DOMAINS=LOW-HIGH
# confines a suite to its own range (two checkouts tested side by side on one machine).
_range = os.environ.get("MARYLAND_TEST_DOMAINS", "")
if _range:
    try:
        _low, _high = (int(v) for v in _range.split("-"))
    except ValueError:
        raise pytest.UsageError(f"MARYLAND_TEST_DOMAINS={_range!r}: expected LOW-HIGH, two "
                                "domain ids, e.g. 60-99") from None
    if not 1 <= _low <= _high <= 100:
        raise pytest.UsageError(f"MARYLAND_TEST_DOMAINS={_range}: the test domains are 1..100 "
                                f"(LOW <= HIGH), got {_low}-{_high}")
    _domains = itertools.cycle(range(_low - 1, _high))
else:
    _domains = itertools.count((os.getpid() % 10) * 10)


#: The default domain of .venv/maryland.env, where a user's own graph may be running.
USER_DOMAIN = 42


@pytest.fixture
def ros_domain_id() -> int:
    """A ROS_DOMAIN_ID no other test in this session uses (never the user's default domain)."""
    domain = 1 + next(_domains) % 100
    return domain if domain != USER_DOMAIN else 1 + next(_domains) % 100


@pytest.fixture
def ros_env(ros_domain_id) -> dict:
    """Environment for a process a test starts: localhost-only DDS on the test's own domain."""
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["ROS_DOMAIN_ID"] = str(ros_domain_id)
    env["PYTHONUNBUFFERED"] = "1"
    return env
