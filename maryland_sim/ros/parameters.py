"""Config dataclasses as ROS parameters: descriptors from the fields' metadata, validated reads.

One parameter per field, with a descriptor built from its metadata (description, unit, range,
choices), read back through the same validating `build()` the offline tools use: the two sides
cannot disagree on what a value means or allows.
"""

from __future__ import annotations

import math
from typing import Any, Mapping

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterType)
from rclpy.exceptions import InvalidParameterTypeException, ParameterException
from rclpy.node import Node

from maryland_sim.base.config import ConfigError, build, unflatten


def descriptor(name: str, value: Any, meta: Mapping, read_only: bool = False) -> ParameterDescriptor:
    """A ParameterDescriptor from a config field's metadata."""
    text = meta.get("description", "")
    if meta.get("unit"):
        text += f" [{meta['unit']}]"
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
        d.type = ParameterType.PARAMETER_DOUBLE_ARRAY
    return d


def declare_table(node: Node, table: Mapping[str, tuple[Any, Mapping]],
                  read_only: bool = False) -> None:
    """Declare one parameter per entry of {dotted name: (default, metadata)}.

    A value of the wrong type from a parameter file stops the node here with a ConfigError
    naming the parameter and the expected type.
    """
    for name, (default, meta) in table.items():
        value = list(default) if isinstance(default, tuple) else default
        try:
            node.declare_parameter(name, value, descriptor(name, value, meta, read_only))
        except (InvalidParameterTypeException, ParameterException) as exc:
            raise ConfigError(f"parameter {name}: {exc}; expected "
                              f"{type(value).__name__} like {value!r}") from None


def read_table(node: Node, table: Mapping[str, tuple[Any, Mapping]]) -> dict:
    """{dotted name: current value} of the declared parameters of a table."""
    out = {}
    for name in table:
        v = node.get_parameter(name).value
        out[name] = tuple(v) if isinstance(v, (list, tuple)) or type(v).__name__ == "array" else v
    return out


def build_from_parameters(cls, values: Mapping[str, Any], prefix: str):
    """Validate dotted parameter values into config dataclass `cls` (raises ConfigError)."""
    nested = unflatten(values, prefix) if prefix else _nest(values)
    return build(cls, nested, prefix or cls.__name__)


def _nest(values: Mapping[str, Any]) -> dict:
    nested: dict = {}
    for key, value in values.items():
        parts = key.split(".")
        d = nested
        for p in parts[:-1]:
            d = d.setdefault(p, {})
        d[parts[-1]] = list(value) if isinstance(value, tuple) else value
    return nested
