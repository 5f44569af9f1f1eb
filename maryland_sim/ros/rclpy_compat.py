"""Where the rig leans on rclpy beyond its documented API, in one place.

Each workaround names the rclpy it was checked against: the venv's rclpy 9.1.2 (ROS 2 Kilted,
the ros-kilted-rclpy wheel). A newer rclpy that changes one of these breaks it here, and the
node tests that exercise each one (test/nodes) say which.
"""

from __future__ import annotations

import ctypes
import functools
import inspect
import os
from pathlib import Path
from typing import Any, Callable

from rclpy.clock import Clock, ROSClock
from rclpy.executors import Executor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.subscription import Subscription
from rclpy.time import Time

#: The exception rcl's C layer raises (a rejected --ros-args, ...). rclpy 9.1.2 exports it
#: only from its private implementation module.
RCLError: type[Exception] = _rclpy.RCLError
#: What rcl raises for words after --ros-args it does not know (their list its first
#: argument); rclpy 9.1.2: private too.
UnknownROSArgsError: type[Exception] = _rclpy.UnknownROSArgsError


def events_executor(context=None) -> Executor:
    """rclpy's EventsExecutor (rclpy 9.1.2: still in `rclpy.experimental`). Its plain `spin()`
    busy-loops without running callbacks in this build; `spin_once` and
    `spin_until_future_complete` work."""
    from rclpy.experimental import EventsExecutor
    return EventsExecutor(context=context)


def set_ros_time(clock: Clock, t: Time) -> None:
    """Set the sim time of a node's clock, as its TimeSource does on a /clock message.
    rclpy 9.1.2: `Node.get_clock()` is typed Clock but is a ROSClock (its `use_sim_time`
    clock), and `ROSClock.set_ros_time_override` is what the TimeSource calls."""
    if not isinstance(clock, ROSClock):
        raise TypeError(f"expected a node's ROSClock, got {type(clock).__name__}")
    clock.set_ros_time_override(t)


def time_source_subscriptions(node: Node, clock_type: type) -> list[Subscription]:
    """The subscriptions `node`'s TimeSource made for /clock (or where a remap sends it).
    rclpy 9.1.2: the TimeSource subscribes with the node's own `create_subscription`, typed
    (not raw), so it is the node's one typed subscription of `clock_type`; a raw one (a
    recorder's) records the clock."""
    return [sub for sub in node.subscriptions if sub.msg_type is clock_type and not sub.raw]


def wrap_callback(sub: Subscription, wrap: Callable[[Callable], Callable]) -> None:
    """Replace the callback of `sub` by `wrap(callback)`. rclpy 9.1.2 reads a subscription's
    `callback` attribute on every message, so a TimeSource's callback can be guarded in place."""
    sub.callback = wrap(sub.callback)


class TimerCallback:
    """A timer callback `callback()` whose signature costs nothing to read.

    rclpy 9.1.2's executors look at a timer callback's signature on every call, to hand it a
    TimerInfo if it asks for one; `inspect.signature` of a bound method takes a fiftieth of a
    1 ms tick. This object's signature (no arguments) is an attribute."""

    __signature__ = inspect.Signature()

    def __init__(self, callback: Callable[[], Any]):
        self.callback = callback

    def __call__(self):
        return self.callback()


class WithMessageInfo:
    """A subscription callback `callback(msg, info)` that gets each message's MessageInfo (its
    publisher's gid, its timestamps) under both executors.

    rclpy hands a callback whose signature takes two arguments the message and its info. The
    stock executors call it with the two; rclpy 9.1.2's EventsExecutor calls it with the
    (message, info) tuple as its one argument. This object's signature says two arguments, and
    it takes either call.
    """

    __signature__ = inspect.Signature([
        inspect.Parameter("msg", inspect.Parameter.POSITIONAL_OR_KEYWORD),
        inspect.Parameter("info", inspect.Parameter.POSITIONAL_OR_KEYWORD)])

    def __init__(self, callback: Callable[..., Any]):
        self.callback = callback

    def __call__(self, *args):
        if len(args) == 1:                      # the EventsExecutor's (msg, info) tuple
            args = tuple(args[0])
        return self.callback(*args)


def publisher_gid(info) -> bytes:
    """The publisher gid of a message, from the MessageInfo `WithMessageInfo` hands over (b''
    if it has none); the same bytes as a TopicEndpointInfo's endpoint_gid."""
    gid_info = info.get("publisher_gid") if info else None
    return bytes(gid_info["data"]) if gid_info else b""


# ------------------------------------------------ the params files a node was given (rcl)
class _Allocator(ctypes.Structure):
    """rcutils_allocator_t (rcutils/allocator.h)."""

    _fields_ = [(name, ctypes.c_void_p) for name in
                ("allocate", "deallocate", "reallocate", "zero_allocate", "state")]


class _NodeOptionsHead(ctypes.Structure):
    """The leading members of rcl_node_options_t (rcl/node_options.h), up to its arguments."""

    _fields_ = [("allocator", _Allocator), ("use_global_arguments", ctypes.c_bool),
                ("arguments", ctypes.c_void_p)]     # rcl_arguments_t: one impl pointer


@functools.cache
def _rcl() -> ctypes.CDLL:
    """librcl (the one rclpy loaded), with the prototypes of the calls made here."""
    rcl = ctypes.CDLL("librcl.so")
    rcl.rcl_node_get_options.argtypes = [ctypes.c_void_p]
    rcl.rcl_node_get_options.restype = ctypes.c_void_p
    rcl.rcl_arguments_get_param_files_count.argtypes = [ctypes.c_void_p]
    rcl.rcl_arguments_get_param_files_count.restype = ctypes.c_int
    rcl.rcl_arguments_get_param_files.argtypes = [
        ctypes.c_void_p, _Allocator, ctypes.POINTER(ctypes.POINTER(ctypes.c_void_p))]
    return rcl


@functools.cache
def _default_allocator() -> Callable[[], _Allocator]:
    """rcutils_get_default_allocator, typed."""
    rutils = ctypes.CDLL("librcutils.so")
    rutils.rcutils_get_default_allocator.restype = _Allocator
    return rutils.rcutils_get_default_allocator


def _rcl_param_files(arguments: int) -> list[Path]:
    """The --params-file inputs of an rcl_arguments_t (by address), in order, by rcl's public
    `rcl_arguments_get_param_files`; the copies rcl makes are freed with its allocator."""
    rcl = _rcl()
    count = rcl.rcl_arguments_get_param_files_count(arguments)
    if count <= 0:                          # none, or arguments never parsed
        return []
    allocator = _default_allocator()()
    names = ctypes.POINTER(ctypes.c_void_p)()
    if rcl.rcl_arguments_get_param_files(arguments, allocator, ctypes.byref(names)) != 0:
        return []
    free = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_void_p)(allocator.deallocate)
    files = []
    for i in range(count):
        files.append(Path(os.fsdecode(ctypes.string_at(names[i]))))
        free(names[i], allocator.state)
    free(ctypes.cast(names, ctypes.c_void_p), allocator.state)
    return files


def node_params_files(node: Node) -> list[Path]:
    """The --params-file inputs a node was given: its context's (the process's command line,
    unless the node ignores it), then its own `cli_args`' ones. rclpy 9.1.2 does not expose them
    and rcl does, through its public `rcl_arguments_get_param_files`; reaching the arguments
    relies on two layouts of rcl 10 (Kilted): an rcl_context_t begins with its global
    rcl_arguments_t, and rcl_node_options_t begins as `_NodeOptionsHead`."""
    head = _NodeOptionsHead.from_address(_rcl().rcl_node_get_options(node.handle.pointer))
    context = node.context.handle
    files = (_rcl_param_files(context.pointer)
             if head.use_global_arguments and context is not None else [])
    return files + _rcl_param_files(ctypes.addressof(head) + _NodeOptionsHead.arguments.offset)
