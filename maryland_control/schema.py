"""The schema engine: one declaration per parameter, and the checks that read it.

A parameter is a field of a frozen dataclass whose metadata (`spec`) says what it means, its unit
and what is allowed (range, choices, list length). That one declaration serves three readers:
the loaders (`build` checks a nested mapping against it, naming the dotted key), the nodes
(`maryland_sim.ros.parameters` makes ROS parameter descriptors from the same metadata) and the
validation of a live `ros2 param set` (the nodes call `build` again). The engine is written here
rather than taken from a library: on pydantic v2 the same one-line messages (the key, the
allowed values, units and range) took more code than this, not less, and the ROS descriptors
are no validation library's (docs/DESIGN.md section 7 has the trial).

It is the bottom of both packages: the gains (`maryland_control.gains`) and the rig's own
configuration (`maryland_sim.base.config`) are declared with it; the ROS 2 parameter files that
carry the values are read by `maryland_sim.base.schema`.
"""


from __future__ import annotations

import dataclasses
import math
import os
from dataclasses import field
from typing import Any, Mapping

#: Longest value a message shows in full; longer ones are cut (a 100 kB value is not echoed).
SHOWN_CHARS = 60
INT64_MIN, INT64_MAX = -2 ** 63, 2 ** 63 - 1
#: The longest path and the longest path component the file system takes, in bytes.
PATH_MAX = os.pathconf("/", "PC_PATH_MAX")
NAME_MAX = os.pathconf("/", "PC_NAME_MAX")


class ConfigError(ValueError):
    """A configuration value is missing, unknown, of the wrong type or non-physical."""


def show(value: Any) -> str:
    """`repr(value)`, cut to SHOWN_CHARS characters."""
    text = repr(value)
    return text if len(text) <= SHOWN_CHARS else f"{text[:SHOWN_CHARS]}... ({len(text)} chars)"


def spec(description: str, unit: str = "", low: float | None = None, high: float | None = None,
         choices: tuple = (), length: int | None = None, min_length: int = 1) -> dict:
    """Field metadata: what a value means, its unit and what is allowed.

    For a list field, `low`/`high` bound each element, `length` fixes the number of elements and
    `min_length` is the fewest allowed."""
    return {"description": description, "unit": unit, "low": low, "high": high,
            "choices": choices, "length": length, "min_length": min_length}


def number(default: float, description: str, unit: str = "", low=None, high=None):
    """A float (or int, from its default) field with its unit and range."""
    return field(default=default, metadata=spec(description, unit, low, high))


def choice(default: str, description: str, choices: tuple):
    """A string field that takes one of `choices`."""
    return field(default=default, metadata=spec(description, choices=tuple(choices)))


def flag(default: bool, description: str):
    """A boolean field."""
    return field(default=default, metadata=spec(description))


def vector(default: tuple, description: str, unit: str, low: float, high: float,
           length: int | None = 3, min_length: int = 1):
    """A list-of-floats field (a tuple in the dataclass): per-element range, fixed length."""
    return field(default=tuple(default), metadata=spec(description, unit, low, high,
                                                       length=length, min_length=min_length))


def path(default: str, description: str):
    """A string field naming a file or folder: no longer than PATH_MAX, no component longer
    than NAME_MAX (bytes), so an over-long one is refused by its key, not by the OS later."""
    meta = spec(description)
    meta["path"] = True
    return field(default=default, metadata=meta)


def names(default: tuple, description: str):
    """A list-of-strings field (a tuple in the dataclass), at least one entry."""
    meta = spec(description)
    meta["strings"] = True
    return field(default=tuple(default), metadata=meta)


def integers(default: tuple, description: str, low: int, high: int):
    """A list-of-integers field (a tuple in the dataclass): per-element range, at least one
    entry, none repeated."""
    meta = spec(description, "", low, high)
    meta["integers"] = True
    return field(default=tuple(default), metadata=meta)


def field_type(f: dataclasses.Field) -> str:
    return f.type if isinstance(f.type, str) else getattr(f.type, "__name__", str(f.type))


def _is_section(f: dataclasses.Field) -> bool:
    return f.default_factory is not dataclasses.MISSING and dataclasses.is_dataclass(
        f.default_factory)


def allowed(meta: Mapping, ftype: str) -> str:
    """Words for what a field allows, e.g. "a float in [0.0, 10000.0] (V/deg)"."""
    if meta.get("choices"):
        return "one of " + ", ".join(repr(c) for c in meta["choices"])
    lo, hi = meta.get("low"), meta.get("high")
    rng = f" in [{lo}, {hi}]" if lo is not None and hi is not None else ""
    if ftype == "bool":
        return "true or false"
    article = "an" if ftype[0] in "aeiou" else "a"
    return f"{article} {ftype}{rng}" + (f" ({meta['unit']})" if meta.get("unit") else "")


def _in_range(value, meta: Mapping) -> bool:
    lo, hi = meta.get("low"), meta.get("high")
    return not ((lo is not None and value < lo) or (hi is not None and value > hi))


def check_value(key: str, value: Any, ftype: str, meta: Mapping) -> Any:
    """Check one value against its field's type and metadata; raises ConfigError naming `key`."""
    words = allowed(meta, ftype)
    if ftype == "float":
        if isinstance(value, bool) or not isinstance(value, float):
            hint = (f" (write {float(value)!r}, not {value!r})"
                    if isinstance(value, int) and not isinstance(value, bool) else "")
            raise ConfigError(f"{key}: expected {words}, got {show(value)}{hint}")
        if not math.isfinite(value):
            raise ConfigError(f"{key}: expected {words}, got {value!r}")
    elif ftype == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{key}: expected {words}, got {show(value)}")
    elif ftype == "str":
        if not isinstance(value, str) or (meta.get("choices") and value not in meta["choices"]):
            raise ConfigError(f"{key}: expected {words}, got {show(value)}")
        if meta.get("path"):
            _check_path(key, value)
        return value
    elif ftype == "bool":
        if not isinstance(value, bool):
            raise ConfigError(f"{key}: expected true or false, got {show(value)}")
        return value
    elif ftype == "tuple":
        return _check_list(key, value, meta)
    if not _in_range(value, meta):
        raise ConfigError(f"{key}: {value!r} is outside the allowed range; expected {words}")
    return value


def _check_path(key: str, value: str) -> None:
    size = len(os.fsencode(value))
    if size > PATH_MAX:
        raise ConfigError(f"{key}: a path of {size} bytes, longer than PATH_MAX ({PATH_MAX} "
                          f"bytes): {show(value)}")
    longest = max(value.split("/"), key=lambda part: len(os.fsencode(part)))
    if len(os.fsencode(longest)) > NAME_MAX:
        raise ConfigError(f"{key}: a path component of {len(os.fsencode(longest))} bytes, "
                          f"longer than NAME_MAX ({NAME_MAX} bytes): {show(longest)}")


def _check_list(key: str, value: Any, meta: Mapping) -> tuple:
    strings, ints = bool(meta.get("strings")), bool(meta.get("integers"))
    kind = "strings" if strings else "distinct integers" if ints else "floats"
    n, fewest = meta.get("length"), meta.get("min_length", 1)
    lo, hi = meta.get("low"), meta.get("high")
    rng = f" in [{lo}, {hi}]" if lo is not None and hi is not None else ""
    unit = f" ({meta['unit']})" if meta.get("unit") else ""
    what = (f"{n} {kind} (x, y, z)" if n == 3 else f"{n} {kind}" if n else
            f"a list of at least {fewest} {kind}") + rng + unit
    if not isinstance(value, (list, tuple)):
        raise ConfigError(f"{key}: expected {what}, got {show(value)}")
    for x in value:
        if strings:
            ok = isinstance(x, str)
        elif ints:
            ok = isinstance(x, int) and not isinstance(x, bool)
        else:
            ok = isinstance(x, float) and not isinstance(x, bool) and math.isfinite(x)
        if not ok:
            hint = (f" (write {float(x)!r}, not {x!r})"
                    if isinstance(x, int) and not isinstance(x, bool) and not strings
                    and not ints else "")
            raise ConfigError(f"{key}: expected {what}, got {show(list(value))}{hint}")
        if not strings and not _in_range(x, meta):
            raise ConfigError(f"{key}: {x!r} is outside the allowed range; expected {what}")
    if (n is not None and len(value) != n) or len(value) < fewest:
        raise ConfigError(f"{key}: expected {what}, got {len(value)}")
    if ints and len(set(value)) != len(value):
        raise ConfigError(f"{key}: expected {what}, got {show(list(value))} (a repeat)")
    return tuple(value)


def build(cls, mapping: Mapping | None, prefix: str):
    """Build dataclass `cls` from `mapping`, rejecting unknown keys and bad values by full key.

    `prefix` is the dotted name of the section (``rig.geometry``); "" for a node's own top-level
    parameters."""
    mapping = {} if mapping is None else mapping
    where = prefix or "the node's parameters"
    if not isinstance(mapping, Mapping):
        raise ConfigError(f"{prefix}: expected a mapping of {cls.__name__} fields "
                          f"({', '.join(f.name for f in dataclasses.fields(cls))}), "
                          f"got {show(mapping)}")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(mapping) - set(fields))
    if unknown:
        raise ConfigError(f"{dotted(prefix, unknown[0])}: unknown key; allowed keys of {where} "
                          f"are " + ", ".join(fields))
    kwargs = {}
    for name, f in fields.items():
        if name not in mapping:
            continue
        key, value = dotted(prefix, name), mapping[name]
        if _is_section(f):
            kwargs[name] = build(f.default_factory, value, key)
        elif isinstance(value, Mapping):
            raise ConfigError(f"{key}: a parameter, not a section; expected "
                              f"{allowed(f.metadata, field_type(f))}, got {show(dict(value))}")
        else:
            kwargs[name] = check_value(key, value, field_type(f), f.metadata)
    return cls(**kwargs)


def dotted(prefix: str, name: str) -> str:
    return f"{prefix}.{name}" if prefix else name


def flatten(obj, prefix: str) -> dict[str, tuple[Any, Mapping]]:
    """Dotted parameter names of a config dataclass: ``{"rig.geometry.a": (0.15, metadata)}``.

    The nodes declare one ROS parameter per entry, with a descriptor built from the metadata.
    Lists come out as lists (ROS arrays)."""
    out: dict[str, tuple[Any, Mapping]] = {}
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        key = dotted(prefix, f.name)
        if dataclasses.is_dataclass(value):
            out.update(flatten(value, key))
        else:
            out[key] = (list(value) if isinstance(value, tuple) else value, f.metadata)
    return out


def unflatten(values: Mapping[str, Any], prefix: str = "") -> dict:
    """Dotted names (under `prefix`, or all of them) back to a nested dict; arrays as lists."""
    nested: dict = {}
    for key, value in values.items():
        if prefix and not key.startswith(prefix + "."):
            continue
        parts = (key[len(prefix) + 1:] if prefix else key).split(".")
        d = nested
        for p in parts[:-1]:
            sub = d.setdefault(p, {})
            if not isinstance(sub, dict):         # 'a' and 'a.b' both given
                raise ConfigError(f"{key}: {'.'.join(parts[:-1])} is a parameter, not a section")
            d = sub
        d[parts[-1]] = list(value) if isinstance(value, tuple) else value
    return nested


def deep_merge(into: dict, other: Mapping) -> dict:
    """Merge nested mapping `other` into `into` (in place): mappings merge, the rest replaces."""
    for k, v in other.items():
        if isinstance(v, Mapping) and isinstance(into.get(k), dict):
            deep_merge(into[k], v)
        else:
            into[k] = deep_merge({}, v) if isinstance(v, Mapping) else v
    return into
