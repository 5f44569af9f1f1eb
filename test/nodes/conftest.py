"""Fixtures of the in-process node tests: a fresh rclpy context on the test's own domain."""

import pytest

rclpy = pytest.importorskip("rclpy")


@pytest.fixture
def context(ros_domain_id):
    """An initialised rclpy Context, localhost-only on a domain no other test uses; at the end
    every node of it is destroyed and its participant deleted (shutdown, then destroy)."""
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=ros_domain_id)
    yield ctx
    ctx.try_shutdown()
    ctx.destroy()


@pytest.fixture
def foreign_context(ros_domain_id):
    """A second rclpy Context on the test's domain: a participant of its own, as a node of
    another process on the machine is (its gids carry another participant prefix)."""
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=ros_domain_id)
    yield ctx
    ctx.try_shutdown()
    ctx.destroy()
