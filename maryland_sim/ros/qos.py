"""QoS of the rig's endpoints and the lean event callbacks of its 1 kHz endpoints."""

from __future__ import annotations

from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

#: The lockstep topics: every message matters, none may be dropped (depth covers a few seconds
#: of 1 kHz traffic if a subscriber falls behind).
LOCKSTEP_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                          reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE)
#: /clock, as ROS 2 publishes it (reliable, shallow): only the newest time matters.
CLOCK_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                       reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)
#: Free-running mode: the newest sample is what counts.
FREE_RUNNING_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                              reliability=ReliabilityPolicy.RELIABLE,
                              durability=DurabilityPolicy.VOLATILE)
#: /run/status: latched (a subscriber that comes late still gets the run's verdict).
STATUS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL)

#: The `lockstep` parameter every node of the graph declares (the simulator's decides the mode;
#: the others pick their QoS by it: after a stall a free-running node answers the newest sample,
#: not a backlog).
LOCKSTEP_PARAMETER = {"lockstep": (True, {"description": "lockstep (true) or free-running "
                                                      "(false) graph"})}


def lockstep_qos(lockstep: bool) -> QoSProfile:
    """The QoS of the per-step topics in either mode."""
    return LOCKSTEP_QOS if lockstep else FREE_RUNNING_QOS



def lean_publisher_events() -> PublisherEventCallbacks:
    """No QoS event handlers on a 1 kHz endpoint.

    rclpy's default handlers (incompatible QoS or type warnings) add an entity to every wait of
    the executor; on the lockstep topics, where all endpoints are the rig's own with the QoS
    above, they cost a third of a composed rig's step for no information.
    """
    return PublisherEventCallbacks(use_default_callbacks=False)


def lean_subscription_events() -> SubscriptionEventCallbacks:
    """The subscription counterpart of `lean_publisher_events`."""
    return SubscriptionEventCallbacks(use_default_callbacks=False)
