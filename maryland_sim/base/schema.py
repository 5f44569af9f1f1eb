"""The schema engine: one declaration per parameter, and the ROS 2 parameter files that carry them.

A parameter is a field of a frozen dataclass whose metadata (`spec`) says what it means, its unit
and what is allowed (range, choices, list length). That one declaration serves three readers:
the YAML loader (`build` checks a nested mapping against it, naming the dotted key), the nodes
(`maryland_sim.ros.parameters` makes ROS parameter descriptors from the same metadata) and the
validation of a live `ros2 param set` (the nodes call `build` again). The engine is written here
here on pydantic v2 (a trial, see docs/DESIGN.md section 7), and the rig needs its own wording
anyway (one line naming the key and the allowed values, units and range), the ROS descriptors
and the ROS 2 file layout, which no validation library knows.

Parameter files are read as rcl reads them (`read_parameter_file`): a mapping of node sections
(``/**``, ``sim``, ``/ns/limb1_controller``, namespaces nesting node names), each holding
``ros__parameters``; nested mappings below it become dotted names; a section or key given twice
is merged, the later value winning, exactly as rcl merges them (PyYAML alone would keep only the
last); a number is a double when it has a point or an exponent (``1e3`` and ``1.0e9`` too, which
YAML 1.1 reads as strings); a list holds one type. What rcl rejects is rejected here with one
line naming the file, so the nodes (which check their files with this before rcl sees them) and
the offline tools reject the same files with the same words.
"""

from __future__ import annotations

import dataclasses
import math
import re
from dataclasses import field
from pathlib import Path
from typing import Any, Iterable, Mapping

import functools
from typing import Annotated, Literal

import pydantic
import yaml
from pydantic import BeforeValidator, ConfigDict, Field, TypeAdapter, ValidationError

#: Longest value a message shows in full; longer ones are cut (a 100 kB value is not echoed).
SHOWN_CHARS = 60
INT64_MIN, INT64_MAX = -2 ** 63, 2 ** 63 - 1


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


def names(default: tuple, description: str):
    """A list-of-strings field (a tuple in the dataclass), at least one entry."""
    meta = spec(description)
    meta["strings"] = True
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


# --- the trial: check_value / _check_list / build on pydantic v2 (strict, extra='forbid')
def _list_words(meta: Mapping) -> str:
    kind = "strings" if meta.get("strings") else "floats"
    n, fewest = meta.get("length"), meta.get("min_length", 1)
    lo, hi = meta.get("low"), meta.get("high")
    rng = f" in [{lo}, {hi}]" if lo is not None and hi is not None else ""
    unit = f" ({meta['unit']})" if meta.get("unit") else ""
    return (f"{n} {kind} (x, y, z)" if n == 3 else f"{n} {kind}" if n else
            f"a list of at least {fewest} {kind}") + rng + unit


_KINDS = {"float": float, "int": int, "str": str, "bool": bool}


def _not_an_int(value):
    """pydantic's strict float takes an int; the rig's files say 1.0 (ROS types 1 an integer)."""
    if isinstance(value, int):
        raise ValueError("an integer for a float")
    return value


_ONLY_FLOAT = Annotated[float, BeforeValidator(_not_an_int)]


def _annotation(ftype: str, meta: Mapping) -> Any:
    """The pydantic type of one field: strict, finite, within its range or choices."""
    bounds = {"ge": meta.get("low"), "le": meta.get("high")}
    if ftype not in _KINDS and ftype != "tuple":
        return Any                  # a field its owner checks itself (tuning bounds)
    if ftype == "tuple":
        item = (Annotated[str, Field(strict=True)] if meta.get("strings") else
                Annotated[_ONLY_FLOAT, Field(strict=True, allow_inf_nan=False, **bounds)])
        n = meta.get("length")
        return Annotated[list[item], Field(strict=True, min_length=n or meta.get("min_length", 1),
                                           max_length=n)]
    if meta.get("choices"):
        return Literal[tuple(meta["choices"])]
    kind = _KINDS[ftype]
    extra = bounds if kind in (int, float) else {}
    if kind is float:
        extra["allow_inf_nan"] = False
    return Annotated[_ONLY_FLOAT if kind is float else kind, Field(strict=True, **extra)]


@functools.cache
def _model(cls) -> type[pydantic.BaseModel]:
    """A pydantic model of config dataclass `cls` (sections nested), every field optional."""
    fields: dict[str, Any] = {
        f.name: (_model(f.default_factory) if _is_section(f) else
                 _annotation(field_type(f), f.metadata), None) for f in dataclasses.fields(cls)}
    return pydantic.create_model(cls.__name__, __config__=ConfigDict(extra="forbid", strict=True),
                                 **fields)


@functools.cache
def _adapter(ftype: str, meta_items: tuple) -> TypeAdapter:
    return TypeAdapter(_annotation(ftype, dict(meta_items)))


def _plain_lists(value):
    """Tuples as lists and None sections dropped, the shape the strict models take."""
    if isinstance(value, Mapping):
        return {k: _plain_lists(v) for k, v in value.items()}
    return list(value) if isinstance(value, tuple) else value


def _reason(key: str, value: Any, ftype: str, meta: Mapping, error: Mapping) -> ConfigError:
    """Today's one-line wording for pydantic's first error on one field."""
    what = _list_words(meta) if ftype == "tuple" else allowed(meta, ftype)
    bad = error["input"]
    if error["type"] in ("greater_than_equal", "less_than_equal") and math.isfinite(bad):
        return ConfigError(f"{key}: {bad!r} is outside the allowed range; expected {what}")
    if error["type"] in ("too_short", "too_long"):
        return ConfigError(f"{key}: expected {what}, got {len(value)}")
    floats = ftype == "float" or (ftype == "tuple" and not meta.get("strings"))
    hint = (f" (write {float(bad)!r}, not {bad!r})"
            if floats and isinstance(bad, int) and not isinstance(bad, bool) else "")
    shown = show(list(value)) if isinstance(value, (list, tuple)) else show(value)
    return ConfigError(f"{key}: expected {what}, got {shown}{hint}")


def check_value(key: str, value: Any, ftype: str, meta: Mapping) -> Any:
    """Check one value against its field's type and metadata; raises ConfigError naming `key`."""
    items = tuple((k, v) for k, v in meta.items())
    try:
        out = _adapter(ftype, items).validate_python(_plain_lists(value))
    except ValidationError as exc:
        raise _reason(key, value, ftype, meta, exc.errors()[0]) from None
    return tuple(out) if ftype == "tuple" else out


def _error(cls, mapping: Mapping, prefix: str, error: Mapping) -> ConfigError:
    """The one-line message of pydantic's error `error` on `mapping`, by dotted key."""
    names = [p for p in error["loc"] if isinstance(p, str)]
    owner, where, value = cls, prefix, mapping
    for name in names:
        fields = {f.name: f for f in dataclasses.fields(owner)}
        key = dotted(where, name)
        if name not in fields:
            return ConfigError(f"{key}: unknown key; allowed keys of "
                               f"{where or NODE_PARAMETERS} are " + ", ".join(fields))
        f, value = fields[name], value[name]
        if not _is_section(f):
            if isinstance(value, Mapping):
                return ConfigError(f"{key}: a parameter, not a section; expected "
                                   f"{allowed(f.metadata, field_type(f))}, got {show(dict(value))}")
            return _reason(key, value, field_type(f), f.metadata, error)
        owner, where = f.default_factory, key
        if not isinstance(value, Mapping):
            break
    return ConfigError(f"{where}: expected a mapping of {owner.__name__} fields "
                       f"({', '.join(f.name for f in dataclasses.fields(owner))}), "
                       f"got {show(value)}")


NODE_PARAMETERS = "the node's parameters"


def _dataclass(cls, model: pydantic.BaseModel):
    kwargs = {}
    for f in dataclasses.fields(cls):
        if f.name in model.model_fields_set and (v := getattr(model, f.name)) is not None:
            kwargs[f.name] = (_dataclass(f.default_factory, v) if _is_section(f) else
                              tuple(v) if isinstance(v, list) else v)
    return cls(**kwargs)


def build(cls, mapping: Mapping | None, prefix: str):
    """Build dataclass `cls` from `mapping`, rejecting unknown keys and bad values by full key.

    `prefix` is the dotted name of the section (``rig.geometry``); "" for a node's own top-level
    parameters."""
    mapping = {} if mapping is None else mapping
    if not isinstance(mapping, Mapping):
        raise ConfigError(
            f"{prefix}: expected a mapping of {cls.__name__} fields "
            f"({', '.join(f.name for f in dataclasses.fields(cls))}), got {show(mapping)}")
    try:
        model = _model(cls).model_validate(_plain_lists(mapping))
    except ValidationError as exc:
        errors = sorted(exc.errors(), key=lambda e: (e["type"] != "extra_forbidden",
                                                     e["loc"] if e["type"] == "extra_forbidden"
                                                     else ()))
        raise _error(cls, mapping, prefix, errors[0]) from None
    return _dataclass(cls, model)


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


# --------------------------------------------------------------------------------------------
# ROS 2 parameter files, read as rcl reads them
# --------------------------------------------------------------------------------------------
class _RclLoader(yaml.SafeLoader):
    """YAML as rcl types it: a repeated key merges (mappings) or the later value wins, and a
    number with a point or an exponent is a double."""

    def construct_mapping(self, node, deep=False):
        if not isinstance(node, yaml.MappingNode):
            return super().construct_mapping(node, deep)
        self.flatten_mapping(node)
        out: dict = {}
        for key_node, value_node in node.value:
            key = self.construct_object(key_node, deep=True)
            if not isinstance(key, (str, int, float, bool)):
                raise yaml.constructor.ConstructorError(
                    None, None, "a key must be a name", key_node.start_mark)
            value = self.construct_object(value_node, deep=True)
            if isinstance(value, dict) and isinstance(out.get(key), dict):
                deep_merge(out[key], value)
            else:
                out[key] = value
        return out


_FLOAT = re.compile(r"^[-+]?(\d+\.\d*|\.\d+|\d+)([eE][-+]?\d+)?$|^[-+]?\.(inf|Inf|INF)$|"
                    r"^\.(nan|NaN|NAN)$")
_RclLoader.add_implicit_resolver("tag:yaml.org,2002:float", _FLOAT, list("-+0123456789."))
_RclLoader.add_constructor("tag:yaml.org,2002:map", _RclLoader.construct_mapping)


def _yaml_scalar_fix(value):
    """Ints that do not fit rcl's int64 become doubles, as rcl reads them."""
    if isinstance(value, int) and not isinstance(value, bool) and not (
            INT64_MIN <= value <= INT64_MAX):
        return float(value)
    return value


def parse_value(text: str):
    """A command-line parameter value as rcl types YAML (``1.0e9`` a double, ``-.inf`` too)."""
    try:
        value = yaml.load(text, Loader=_RclLoader)
    except yaml.YAMLError:
        return text
    if value is None:
        return text
    return value


def _yaml_error(path, exc: yaml.YAMLError) -> ConfigError:
    problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
    mark = getattr(exc, "problem_mark", None)
    where = f" (line {mark.line + 1}, column {mark.column + 1})" if mark is not None else ""
    return ConfigError(f"{path}: not valid YAML: {problem}{where}")


LAYOUT = ("a ROS 2 parameter file maps node names ('/**' for every node) to "
          "'ros__parameters:' mappings")


def read_document(path: str | Path):
    """The YAML document of a file, typed as rcl types it; errors name the file, on one line."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"config file not found: {path}")
    try:
        return yaml.load(path.read_text(), Loader=_RclLoader)
    except yaml.YAMLError as exc:
        raise _yaml_error(path, exc) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: cannot read the file: {exc}") from None


def read_parameter_file(path: str | Path) -> list[tuple[str, dict]]:
    """The node sections of a ROS 2 parameter file, in file order: [(node pattern, {dotted: v})].

    Checks the layout as rcl does and raises ConfigError naming the file and what is wrong."""
    doc = read_document(path)
    if doc is None:
        return []
    if not isinstance(doc, dict):
        raise ConfigError(f"{path}: expected node sections at the top level, got a "
                          f"{type(doc).__name__} ({show(doc)}); {LAYOUT}")
    sections: list[tuple[str, dict]] = []
    _collect_sections(path, doc, "", sections)
    return sections


def _collect_sections(path, doc: dict, namespace: str, out: list) -> None:
    for key, value in doc.items():
        name = f"{namespace}/{str(key).lstrip('/')}" if namespace else str(key)
        if not isinstance(value, dict):
            raise ConfigError(f"{path}: {name}: a value outside any 'ros__parameters:' "
                              f"section; {LAYOUT}, e.g. '/**: {{ros__parameters: {{rig: ...}}}}'")
        if "ros__parameters" not in value:
            _collect_sections(path, value, name, out)        # a namespace
            continue
        extra = sorted(str(k) for k in value if k != "ros__parameters")
        if extra:
            raise ConfigError(f"{path}: {name}: {extra[0]!r} beside 'ros__parameters'; a node "
                              f"section holds only 'ros__parameters'")
        params = value["ros__parameters"]
        if not isinstance(params, dict) or not params:
            raise ConfigError(f"{path}: {name}.ros__parameters: expected a mapping of "
                              f"parameters, got {show(params)}")
        flat: dict = {}
        _flatten_values(path, params, "", flat)
        out.append((name, flat))


def _flatten_values(path, params: dict, prefix: str, out: dict) -> None:
    for key, value in params.items():
        name = dotted(prefix, str(key))
        if isinstance(value, dict):
            if not value:
                raise ConfigError(f"{path}: {name}: an empty section")
            _flatten_values(path, value, name, out)
        elif isinstance(value, list):
            out[name] = _check_array(path, name, value)
        elif value is None:
            raise ConfigError(f"{path}: {name}: no value")
        elif isinstance(value, (bool, int, float, str)):
            out[name] = _yaml_scalar_fix(value)
        else:
            raise ConfigError(f"{path}: {name}: {show(value)} is not a ROS parameter value")


def _check_array(path, name: str, value: list) -> list:
    if not value:
        raise ConfigError(f"{path}: {name}: an empty list (ROS 2 cannot tell its type)")
    value = [_yaml_scalar_fix(v) for v in value]
    kinds = {type(v) for v in value}
    if len(kinds) != 1 or not kinds <= {bool, int, float, str}:
        raise ConfigError(f"{path}: {name}: a list holds values of one type (bool, integer, "
                          f"double or string), got {show(value)}")
    return value


def merged_parameters(sections: Iterable[tuple[str, dict]]) -> dict:
    """{dotted name: value} of sections merged in order, the later value winning (as rcl merges
    the sections that match one node)."""
    out: dict = {}
    for _, flat in sections:
        out.update(flat)
    return out


def node_pattern_matches(pattern: str, fully_qualified_name: str) -> bool:
    """Whether a parameter file's node key (``/**``, ``sim``, ``/ns/*``, ``/**/sim``) applies to
    the node of that fully qualified name, by rcl's rules (``*`` one token, ``**`` any)."""
    pattern = pattern if pattern.startswith("/") else "/" + pattern
    regex = "".join(".*" if tok == "**" else "[^/]*" if tok == "*" else re.escape(tok)
                    for tok in re.split(r"(\*\*|\*)", pattern))
    regex = regex.replace("/.*", "(/.*)?") if "**" in pattern else regex
    return re.fullmatch(regex, fully_qualified_name) is not None
