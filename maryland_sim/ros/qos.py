"""QoS of the rig's endpoints and the lean event callbacks of its 1 kHz endpoints."""

from __future__ import annotations

from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

#: The lockstep topics: every message matters, none may be dropped (depth covers a few seconds
#: of 1 kHz traffic if a subscriber falls behind).
LOCKSTEP_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                          reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE)
#: /clock: reliable, as ROS 2 publishes it, with the lockstep depth: a reliable keep-last writer
#: drops a sample a slow reader has not acknowledged once its history is full, so a recorder
#: that falls behind (up to `sync_every` steps) must find every tick still there. The rclpy time
#: sources take it best-effort and keep only the newest.
CLOCK_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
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
#: /run/status as the nodes that act on it take it: a reader's keep-last history holds the
#: samples of every writer together, so with depth 1 a status that comes just before another
#: writer's is lost before it is taken; a deeper history keeps a node of the rig from missing
#: the status it must act on when another writer (a hostile peer's flood) sends at once.
STATUS_READER_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                               reliability=ReliabilityPolicy.RELIABLE,
                               durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: The picture is a view: joint states are taken best-effort, so a slow viewer never holds the
#: lockstep simulator (which waits for its reliable readers' acknowledgements); the pictures
#: themselves go out reliably, so a recorder gets every one. Keep-last 50 (50 ms at 1 kHz): the
#: marker node draws by stamp, so a node scheduled late by up to that on a loaded machine
#: still finds the state of each 1/30 s, and is never more behind; a state it
#: does not draw costs it a stamp decode.
VIEWER_STATE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=50,
                              reliability=ReliabilityPolicy.BEST_EFFORT,
                              durability=DurabilityPolicy.VOLATILE)
MARKER_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)
#: /tf as tf2's TransformBroadcaster and TransformListener use it.
TF_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                    reliability=ReliabilityPolicy.RELIABLE,
                    durability=DurabilityPolicy.VOLATILE)
#: /tf_static and robot_description: latched, as tf2's StaticTransformBroadcaster and
#: robot_state_publisher publish them (a viewer that comes late still gets them): /run/status's.
LATCHED_QOS = STATUS_QOS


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
