"""`maryland param`: get and set a running node's parameters where no `ros2` CLI is installed.

    maryland param set /limb1_controller controller_type fopid
    maryland param set /limb2_controller llfc.ku 3.0
    maryland param get /limb1_controller controller_type
    maryland param describe /limb1_controller pid.kp

It makes the same SetParameters / GetParameters / DescribeParameters service calls as
`ros2 param set|get|describe` (the PyPI wheels ship rclpy but not the ros2 CLI). A value is typed
as rcl types a parameter file's YAML: `3.0`, `1.0e9` and `-.inf` are doubles, `3` an integer,
`true` a bool, `[1.0, 2.0]` a double array, anything else a string (the value is everything after
the name, so a leading minus needs no `--`). A rejected request prints the node's reason and what
the parameter allows (its descriptor), and exits 1; a value no ROS parameter can hold exits 2; a
node that does not answer exits 3. When two nodes on the domain have the target's name, it talks
to neither (one of them is an impostor, and which one answers would vary) and exits 4.
"""

from __future__ import annotations

import argparse
import sys
import time

from maryland_control.schema import INT64_MAX, INT64_MIN, show
from maryland_sim.base.schema import parse_value

EXIT_REJECTED = 1
EXIT_BAD_INPUT = 2
EXIT_UNREACHABLE = 3
EXIT_AMBIGUOUS = 4
#: Seconds the graph is given, once the target answers, to show every node of its name
#: (a second node's name comes with its participant's discovery data, after its services).
SETTLE_SEC = 1.0
#: Longest node reason printed in full.
REASON_CHARS = 300


def value_of(tokens) -> object:
    """The parameter value of the command line's words after the name; ValueError if no ROS
    parameter can hold it."""
    if not tokens:
        raise ValueError("expected a value after the parameter name")
    text = " ".join(tokens)
    value = parse_value(text)
    items = value if isinstance(value, list) else [value]
    for v in items:
        if isinstance(v, int) and not isinstance(v, bool) and not INT64_MIN <= v <= INT64_MAX:
            raise ValueError(f"{show(v)} does not fit a ROS integer parameter (64 bits); write it "
                             f"as a double, e.g. {float(v):.6g}")
        if isinstance(v, (dict, list)) or v is None:
            raise ValueError(f"{show(text)} is not a ROS parameter value (a bool, integer, "
                             f"double, string or a list of one of them)")
    if isinstance(value, list) and len({type(v) for v in value}) > 1:
        raise ValueError(f"{show(text)}: a list holds values of one type")
    if isinstance(value, dict):
        raise ValueError(f"{show(text)} is not a ROS parameter value")
    return value


def _cut(text: str) -> str:
    return text if len(text) <= REASON_CHARS else text[:REASON_CHARS] + "..."


def describe(descriptor) -> str:
    """One line of what a parameter allows, from its descriptor."""
    from rclpy.parameter import Parameter
    words = [descriptor.description or "(no description)"]
    try:
        words.append(f"type {Parameter.Type(descriptor.type).name.lower()}")
    except ValueError:
        pass
    for r in list(descriptor.floating_point_range) + list(descriptor.integer_range):
        words.append(f"range [{r.from_value}, {r.to_value}]")
    if descriptor.additional_constraints:
        words.append(descriptor.additional_constraints)
    if descriptor.read_only and "read-only" not in descriptor.description:
        words.append("read-only")
    return f"{descriptor.name}: " + "; ".join(words)


def run(args) -> int:
    import rclpy
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient

    from maryland_sim.ros.node_names import nodes_named

    node_name = args.node if args.node.startswith("/") else "/" + args.node
    if args.action == "set":
        try:
            value = value_of(args.value)
        except ValueError as exc:
            print(f"maryland param: {args.name}: {exc}", file=sys.stderr)
            return EXIT_BAD_INPUT
    with rclpy.init(args=[]):
        node = rclpy.create_node("maryland_param_client", start_parameter_services=False)
        client = AsyncParameterClient(node, node_name)
        if not client.wait_for_services(timeout_sec=args.timeout):
            print(f"maryland param: no node {node_name} answers on ROS_DOMAIN_ID "
                  f"{_domain()} (is it running, on this domain?)", file=sys.stderr)
            return EXIT_UNREACHABLE
        deadline, same = time.monotonic() + SETTLE_SEC, nodes_named(node, node_name)
        while time.monotonic() < deadline and same < 2:
            rclpy.spin_once(node, timeout_sec=0.05)
            same = nodes_named(node, node_name)
        if same > 1:
            print(f"maryland param: {same} nodes on ROS_DOMAIN_ID {_domain()} are named "
                  f"{node_name}: not talking to either (one is not the rig's, and either may "
                  f"answer); stop the other one first", file=sys.stderr)
            return EXIT_AMBIGUOUS

        def call(future):
            rclpy.spin_until_future_complete(node, future, timeout_sec=args.timeout)
            if not future.done():
                print(f"maryland param: {node_name} did not answer within {args.timeout:g} s",
                      file=sys.stderr)
                return None
            return future.result()

        if args.action == "describe":
            answer = call(client.describe_parameters([args.name]))
            if answer is None:
                return EXIT_UNREACHABLE
            if not answer.descriptors or not answer.descriptors[0].name:
                print(f"Parameter not declared: {args.name}", file=sys.stderr)
                return EXIT_REJECTED
            print(describe(answer.descriptors[0]))
            return 0
        if args.action == "set":
            answer = call(client.set_parameters([Parameter(args.name, value=value)]))
            if answer is None:
                return EXIT_UNREACHABLE
            result = answer.results[0]
            if not result.successful:
                print(f"Setting parameter failed: {_cut(result.reason)}", file=sys.stderr)
                described = call(client.describe_parameters([args.name]))
                if described is not None and described.descriptors \
                        and described.descriptors[0].name:
                    print(f"  allowed: {describe(described.descriptors[0])}", file=sys.stderr)
                return EXIT_REJECTED
            print("Set parameter successful")
            return 0
        answer = call(client.get_parameters([args.name]))
        if answer is None:
            return EXIT_UNREACHABLE
        values = answer.values
        if not values or values[0].type == 0:
            print(f"Parameter not set: {args.name}", file=sys.stderr)
            return EXIT_REJECTED
        print(f"{args.name}: {Parameter.from_parameter_msg(_named(args.name, values[0])).value}")
        return 0


def _named(name, value):
    from rcl_interfaces.msg import Parameter as ParameterMsg
    return ParameterMsg(name=name, value=value)


def _domain() -> str:
    import os
    return os.environ.get("ROS_DOMAIN_ID", "0")


def register(subparsers) -> None:
    """Add `maryland param {get,set,describe}` to the CLI."""
    p = subparsers.add_parser("param", help="get, set or describe a running node's parameter "
                                            "(what `ros2 param` does)")
    sub = p.add_subparsers(dest="action", required=True)
    s = sub.add_parser("set", help="set a parameter, e.g. /limb1_controller controller_type fopid")
    g = sub.add_parser("get", help="print a parameter's value")
    d = sub.add_parser("describe", help="print what a parameter means and allows")
    for q in (s, g, d):
        q.add_argument("--timeout", type=float, default=10.0, help="seconds to wait (default 10)")
        q.add_argument("node")
        q.add_argument("name")
        q.set_defaults(func=run)
    s.add_argument("value", nargs=argparse.REMAINDER,
                   help="the value (YAML as in a parameter file; the rest of the line)")
