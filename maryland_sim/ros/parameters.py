"""The schema as ROS parameters: descriptors from the fields' metadata, the overrides checked.

One parameter per field, with a descriptor built from its metadata (description, unit, range,
choices), so `ros2 param describe` shows what is allowed and rclpy's own descriptor checks (type,
range, read-only) guard every `ros2 param set`. A node is created with
``automatically_declare_parameters_from_overrides=True``, rclpy's public way to see everything
its params files, ``-p`` arguments and constructor gave it, declared ones or not. `adopt_schema`
then runs those values through the one check of the rig (`config.check_parameters`: an unknown
key or section, a wrong type, a value out of range stops the node with the loader's own words),
takes back what is not the node's and declares the node's table with its descriptors, the given
values winning over the defaults. The node's own --params-file inputs (rcl keeps them, and
`node_params_files` asks rcl for them) are checked first, as the offline loaders check them, so
a node built without a `main` rejects a file (an empty one too) in the loader's words, naming it.

The start-up helpers let every node's `main` say one line and exit 2 on bad input:
`check_params_files` reads the --params-file inputs through the offline loader before rcl
parses them (so the same file gets the same message, naming it), `ros_init` turns what rcl
still rejects into a ConfigError, and `params_file_warnings` finds the file sections that apply
to no node of the process (a `ros2 param dump` of a node of another name) and rig or run values
set for one node only.
"""

from __future__ import annotations

import math
import os
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterable, Mapping, TypedDict

import rclpy
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
    SetParametersResult,
)
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions

from maryland_control.schema import allowed, check_value
from maryland_sim.base.config import (
    ConfigError,
    check_parameter_files,
    check_parameters,
    is_ros_parameter,
)
from maryland_sim.base.schema import node_pattern_matches, read_parameter_file
from maryland_sim.ros.dds import PROFILE_VARIABLE, loopback_warnings, use_rig_profile
from maryland_sim.ros.rclpy_compat import RCLError, UnknownROSArgsError, node_params_files


class NodeKwargs(TypedDict):
    """Keyword arguments of rclpy's Node that every node of the rig passes."""

    automatically_declare_parameters_from_overrides: bool


#: What the last `ros_init` found that puts DDS beyond 127.0.0.1 (`dds.loopback_warnings`),
#: for the process's nodes to warn about.
DDS_WARNINGS: list[str] = []

#: Keyword arguments every node of the rig passes to rclpy's Node (see the module doc).
NODE_KWARGS = NodeKwargs(automatically_declare_parameters_from_overrides=True)


def descriptor(name: str, value: Any, meta: Mapping,
               read_only: bool = False) -> ParameterDescriptor:
    """A ParameterDescriptor from a config field's metadata."""
    text = meta.get("description", "")
    if meta.get("unit"):
        text += f" [{meta['unit']}]"
    if read_only:
        text += " (read-only: fixed at start-up)"
    d = ParameterDescriptor(name=name, description=text, read_only=read_only)
    lo, hi = meta.get("low"), meta.get("high")
    if isinstance(value, bool):
        d.type = ParameterType.PARAMETER_BOOL
    elif isinstance(value, float):
        d.type = ParameterType.PARAMETER_DOUBLE
        if lo is not None and hi is not None and math.isfinite(lo) and math.isfinite(hi):
            d.floating_point_range = [FloatingPointRange(from_value=float(lo), to_value=float(hi),
                                                         step=0.0)]
    elif isinstance(value, int):
        d.type = ParameterType.PARAMETER_INTEGER
        if lo is not None and hi is not None:
            d.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=1)]
    elif isinstance(value, str):
        d.type = ParameterType.PARAMETER_STRING
        if meta.get("choices"):
            d.additional_constraints = "one of: " + ", ".join(meta["choices"])
    elif isinstance(value, (list, tuple)):
        if meta.get("strings"):
            d.type = ParameterType.PARAMETER_STRING_ARRAY
        elif meta.get("integers"):
            d.type = ParameterType.PARAMETER_INTEGER_ARRAY
            d.additional_constraints = "each " + allowed(meta, "int") + ", none repeated"
        else:
            d.type = ParameterType.PARAMETER_DOUBLE_ARRAY
            d.additional_constraints = "each " + allowed(meta, "float") + (
                f", {meta['length']} values" if meta.get("length") else "")
    return d


def _plain(value):
    return list(value) if isinstance(value, (list, tuple)) or type(value).__name__ == "array" \
        else value


def given_values(node: Node) -> dict:
    """{name: value} of every parameter the node holds that is not ROS's own: before
    `adopt_schema`, what its overrides gave it."""
    names = node.list_parameters([], 0).names
    return {n: _plain(node.get_parameter(n).value) for n in names if not is_ros_parameter(n)}


def adopt_schema(node: Node, table: Mapping[str, tuple[Any, Mapping]],
                 read_only: Iterable[str] = (),
                 defaults: Mapping[str, Any] | None = None) -> dict:
    """Check what the node was given and declare its table {dotted name: (default, metadata)}.

    Raises ConfigError (the loader's message) on an unknown name or a bad value among all the
    node was given; `read_only` names are fixed at start-up; `defaults` replace table defaults
    (a given value still wins). Returns what the node was given."""
    files = node_params_files(node)
    if files:
        check_parameter_files(files)        # the file's values, by the file's name
    given = given_values(node)
    check_parameters(given)                 # the rest: -p values, constructor overrides
    for name in given:
        node.undeclare_parameter(name)
    fixed = set(read_only)
    for name, (default, meta) in table.items():
        value = _plain((defaults or {}).get(name, default))
        node.declare_parameter(name, value, descriptor(name, value, meta, name in fixed))
    return given


class TypeReasons:
    """A wrong-typed `ros2 param set` answered in the loader's words, rclpy's checks kept.

    rclpy checks a request against the descriptors before any on-set callback, and its reason
    for a wrong type is "Wrong parameter type, expected '3' got '4'" (type codes, no name). The
    pre-set callback (rclpy's hook to modify a request) stands the node's current value in for a
    wrong-typed one and keeps the reason (`check_value`'s, e.g. "pid.kp: expected a float in
    [0.0, 10000.0] (V/deg), got 1 (write 1.0, not 1)"); the stand-in passes the descriptors and
    the on-set callback rejects the request with that reason. Nothing is set; the range and
    read-only checks stay rclpy's (their reasons name the parameter and the bounds)."""

    def __init__(self, node: Node, table: Mapping[str, tuple[Any, Mapping]]):
        self.node, self.table = node, table
        self.held: list[tuple[Parameter, str]] = []
        node.add_pre_set_parameters_callback(self._pre_set)
        node.add_on_set_parameters_callback(self._on_set)

    def _pre_set(self, params):
        self.held = []
        out = []
        for p in params:
            if p.name in self.table and p.type_ != Parameter.Type.NOT_SET and \
                    p.type_.value != self.node.describe_parameter(p.name).type:
                default, meta = self.table[p.name]
                try:
                    check_value(p.name, _plain(p.value), _field_kind(default), meta)
                except ConfigError as exc:
                    stand_in = Parameter(p.name, value=self.node.get_parameter(p.name).value)
                    self.held.append((stand_in, str(exc)))
                    out.append(stand_in)
                    continue
            out.append(p)
        return out

    def _on_set(self, params) -> SetParametersResult:
        held, self.held = self.held, []
        for stand_in, reason in held:
            if any(p is stand_in for p in params):
                return SetParametersResult(successful=False, reason=reason)
        return SetParametersResult(successful=True)


def _field_kind(default) -> str:
    return ("bool" if isinstance(default, bool) else "int" if isinstance(default, int) else
            "float" if isinstance(default, float) else "str" if isinstance(default, str) else
            "tuple")


def read_table(node: Node, table: Mapping[str, tuple[Any, Mapping]]) -> dict:
    """{dotted name: current value} of the declared parameters of a table (arrays as tuples)."""
    out = {}
    for name in table:
        v = _plain(node.get_parameter(name).value)
        out[name] = tuple(v) if isinstance(v, list) else v
    return out


# ------------------------------------------------------------------------------ start-up
def params_files(argv: Iterable[str] | None) -> list[Path]:
    """The --params-file inputs among the ROS arguments of a command line, in order."""
    files, ros, it = [], False, iter(argv or ())
    for a in it:
        if a == "--ros-args":
            ros = True
        elif a == "--":
            ros = False
        elif ros and a == "--params-file":
            f = next(it, None)
            if f is not None:
                files.append(Path(f))
    return files


def check_params_files(argv: Iterable[str] | None) -> list[Path]:
    """Check a node's --params-file inputs as the offline tools do (raises ConfigError naming
    the file) before rcl parses them; returns the files."""
    files = params_files(argv)
    if files:
        check_parameter_files(files)
    return files


@contextmanager
def ros_init(argv):
    """`rclpy.init(args=argv)` with the rig's signal handling; what rcl rejects (a -p it cannot
    parse, a file it reads otherwise) is a one-line ConfigError. The rig's DDS profile applies
    unless the user chose another (`dds.use_rig_profile`)."""
    given = os.environ.get(PROFILE_VARIABLE)
    use_rig_profile()
    DDS_WARNINGS[:] = loopback_warnings(profile_given=given)
    try:
        manager = rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    except RCLError as exc:
        text = str(exc).split(", at /")[0].replace("failed to initialize rcl: ", "")
        raise ConfigError(f"the ROS arguments were rejected: {text}") from None
    except UnknownROSArgsError as exc:
        words = str(exc).strip("[]").replace("'", "")       # rcl gives "['--help', ...]"
        raise ConfigError(
            f"unknown ROS argument(s) after --ros-args: {words}; allowed there: -p NAME:=VALUE, "
            f"--params-file FILE, -r FROM:=TO, --log-level LEVEL, -e FILE (the executable's "
            f"own -h goes before --ros-args)") from None
    with manager:
        yield


def params_file_warnings(files: Iterable[Path], nodes: Iterable[Node]) -> list[str]:
    """Warnings for files whose node sections (beyond '/**') apply to none of `nodes`, and for
    a rig or run value set for one node only, other than what '/**' gives every node (the
    simulator and the trajectory would then run different rigs)."""
    names = [n.get_fully_qualified_name() for n in nodes]
    out = []
    for f in files:
        sections = read_parameter_file(f)
        named = [s for s, _ in sections if s not in ("/**", "**")]
        if named and not any(node_pattern_matches(s, n) for s in named for n in names):
            out.append(f"{f}: its sections {', '.join(named)} match no node here "
                       f"({', '.join(names)}), so their values are not used; name the node "
                       f"as the file does, e.g. --ros-args -r __node:={named[0].strip('/')}")
        shared = {k: v for s, flat in sections if s in ("/**", "**") for k, v in flat.items()}
        for section, flat in sections:
            if section in ("/**", "**"):
                continue
            for key, value in flat.items():
                if key.startswith(("rig.", "run.")) and key in shared and shared[key] != value:
                    out.append(f"{f}: {section} sets {key} = {value!r} for itself while '/**' "
                               f"gives every node {shared[key]!r}: the nodes would not run one "
                               f"rig; set it under '/**' only")
    return out
