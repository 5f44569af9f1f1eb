"""`maryland param`: get and set a running node's parameters where no `ros2` CLI is installed.

    maryland param set /limb1_controller controller_type fopid
    maryland param set /limb2_controller llfc.ku 3.0
    maryland param get /limb1_controller controller_type

It makes the same SetParameters / GetParameters service calls as `ros2 param set|get` (the PyPI
wheels ship rclpy but not the ros2 CLI). A value is parsed as YAML, as `ros2 param set` does:
`3.0` is a double, `3` an integer, `true` a bool, anything else a string. A rejected request
prints the node's reason and exits 1.
"""

from __future__ import annotations

import sys

import yaml

EXIT_REJECTED = 1
EXIT_UNREACHABLE = 3


def parse_value(text: str):
    """A command-line value as `ros2 param set` reads it (YAML scalars and lists)."""
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError:
        return text


def run(args) -> int:
    import rclpy
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient

    node_name = args.node if args.node.startswith("/") else "/" + args.node
    with rclpy.init():
        node = rclpy.create_node("maryland_param_client", start_parameter_services=False)
        client = AsyncParameterClient(node, node_name)
        if not client.wait_for_services(timeout_sec=args.timeout):
            print(f"maryland param: no node {node_name} answers on ROS_DOMAIN_ID "
                  f"{_domain()} (is it running, on this domain?)", file=sys.stderr)
            return EXIT_UNREACHABLE
        if args.action == "set":
            value = parse_value(args.value)
            future = client.set_parameters([Parameter(args.name, value=value)])
        else:
            future = client.get_parameters([args.name])
        rclpy.spin_until_future_complete(node, future, timeout_sec=args.timeout)
        if not future.done():
            print(f"maryland param: {node_name} did not answer within {args.timeout:g} s",
                  file=sys.stderr)
            return EXIT_UNREACHABLE
        if args.action == "set":
            result = future.result().results[0]
            if not result.successful:
                print(f"Setting parameter failed: {result.reason}", file=sys.stderr)
                return EXIT_REJECTED
            print("Set parameter successful")
            return 0
        values = future.result().values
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
    """Add `maryland param {get,set}` to the CLI."""
    p = subparsers.add_parser("param", help="get or set a running node's parameter "
                                            "(what `ros2 param` does)")
    sub = p.add_subparsers(dest="action", required=True)
    s = sub.add_parser("set", help="set a parameter, e.g. /limb1_controller controller_type fopid")
    s.add_argument("node")
    s.add_argument("name")
    s.add_argument("value")
    g = sub.add_parser("get", help="print a parameter's value")
    g.add_argument("node")
    g.add_argument("name")
    for q in (s, g):
        q.add_argument("--timeout", type=float, default=10.0, help="seconds to wait (default 10)")
        q.set_defaults(func=run)
