"""WithMessageInfo: a subscription callback gets each message's publisher gid, under the
EventsExecutor the rig spins and under the SingleThreadedExecutor (MARYLAND_EXECUTOR=single)."""

import pytest
from rclpy.executors import SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from std_msgs.msg import String

from maryland_sim.ros.qos import LOCKSTEP_QOS
from maryland_sim.ros.rclpy_compat import WithMessageInfo
from spinning import wait_until


@pytest.mark.parametrize("executor_class", [EventsExecutor, SingleThreadedExecutor])
def test_a_callback_with_message_info_gets_the_publishers_gid(context, executor_class):
    import rclpy

    node = rclpy.create_node("info_test", context=context)
    got = []
    node.create_subscription(String, "info_topic",
                             WithMessageInfo(lambda msg, info: got.append((msg.data, info))),
                             LOCKSTEP_QOS)
    pubs = [node.create_publisher(String, "info_topic", LOCKSTEP_QOS) for _ in range(2)]
    ex = executor_class(context=context)
    ex.add_node(node)
    wait_until(lambda: node.count_publishers("/info_topic") == 2 and all(
        p.get_subscription_count() for p in pubs), lambda: ex.spin_once(timeout_sec=0.05), 10.0,
        "the endpoints to match")
    for j, p in enumerate(pubs):
        p.publish(String(data=f"from {j}"))
    wait_until(lambda: len(got) == 2, lambda: ex.spin_once(timeout_sec=0.05), 10.0,
               "both messages")
    gids = {bytes(i.endpoint_gid): i for i in node.get_publishers_info_by_topic("/info_topic")}
    senders = [bytes(info["publisher_gid"]["data"]) for _, info in sorted(got)]
    assert len(set(senders)) == 2 and set(senders) <= set(gids)
    ex.shutdown()
    node.destroy_node()
