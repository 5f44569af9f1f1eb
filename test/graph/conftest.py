"""Fixtures of the whole-graph tests (helpers in processes.py)."""

import contextlib

import pytest

from processes import Graph


@pytest.fixture
def graph(ros_env, tmp_path):
    g = Graph(ros_env, tmp_path)
    yield g
    g.stop_all()


@pytest.fixture(scope="module")
def module_graphs(leased_ros_env, tmp_path_factory):
    """A module's shared graphs: `module_graphs(name)` starts a `Graph` on a domain of its own
    (in a folder of its own), for a recording that several read-only tests of the module check;
    every process of them is stopped and every domain released when the module is done."""
    with contextlib.ExitStack() as stack:

        def new_graph(name: str) -> Graph:
            g = Graph(stack.enter_context(leased_ros_env()), tmp_path_factory.mktemp(name))
            stack.callback(g.stop_all)
            return g

        yield new_graph
