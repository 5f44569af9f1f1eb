"""Fixtures of the whole-graph tests (helpers in processes.py)."""

import pytest

from processes import Graph


@pytest.fixture
def graph(ros_env, tmp_path):
    g = Graph(ros_env, tmp_path)
    yield g
    g.stop_all()
