"""ROS 2 parameter files, read as rcl reads them; the declarations they fill are
`maryland_control.schema`'s.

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

import copy
import re
from pathlib import Path
from typing import Iterable, Mapping

import yaml

from maryland_control.schema import INT64_MAX, INT64_MIN, ConfigError, deep_merge, dotted, show


# --------------------------------------------------------------------------------------------
# ROS 2 parameter files, read as rcl reads them
# --------------------------------------------------------------------------------------------
class _RclTyping(yaml.constructor.SafeConstructor):
    """YAML as rcl types it: a repeated key merges (mappings) or the later value wins, and a
    number with a point or an exponent is a double (the loaders below add the resolver)."""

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


class _RclLoader(_RclTyping, getattr(yaml, "CSafeLoader", yaml.SafeLoader)):  # type: ignore[misc]
    """The rcl typing over libyaml's parser where PyYAML has it (about 9 times faster than
    PyYAML's own: every node reads its files at start-up)."""


class _RclPythonLoader(_RclTyping, yaml.SafeLoader):
    """The rcl typing over PyYAML's own parser, whose errors say more than libyaml's (which
    character cannot start a token): a file libyaml rejects is read again with it."""


_FLOAT = re.compile(r"^[-+]?(\d+\.\d*|\.\d+|\d+)([eE][-+]?\d+)?$|^[-+]?\.(inf|Inf|INF)$|"
                    r"^\.(nan|NaN|NAN)$")
for _loader in (_RclLoader, _RclPythonLoader):
    _loader.add_implicit_resolver("tag:yaml.org,2002:float", _FLOAT, list("-+0123456789."))
    _loader.add_constructor("tag:yaml.org,2002:map",  # type: ignore[type-var]
                            _loader.construct_mapping)


def _load_yaml(text: str):
    """The YAML document of `text`, typed as rcl types it; a YAMLError is PyYAML's own."""
    try:
        return yaml.load(text, Loader=_RclLoader)
    except yaml.YAMLError:
        pass
    return yaml.load(text, Loader=_RclPythonLoader)      # the error in PyYAML's words


def _yaml_scalar_fix(value):
    """Ints that do not fit rcl's int64 become doubles, as rcl reads them."""
    if isinstance(value, int) and not isinstance(value, bool) and not (
            INT64_MIN <= value <= INT64_MAX):
        return float(value)
    return value


def parse_value(text: str):
    """A command-line parameter value as rcl types YAML (``1.0e9`` a double, ``-.inf`` too)."""
    try:
        value = _load_yaml(text)
    except yaml.YAMLError:
        return text
    if value is None:
        return text
    return value


def read_mapping_text(text: str, what: str, prefix: str = "") -> dict:
    """{dotted name: value} of a YAML mapping given as text (a goal's field, e.g.
    "{kind: hold, offset: [0.01, 0.0, 0.0]}"), typed and checked as a parameter file's
    `ros__parameters` are, its names under `prefix` (e.g. "run.reference"); errors name `what`
    and the dotted key."""
    try:
        doc = _load_yaml(text)
    except yaml.YAMLError as exc:
        raise _yaml_error(what, exc) from None
    if not isinstance(doc, dict) or not doc:
        raise ConfigError(f"{what}: expected a YAML mapping of parameters (e.g. '{{name: "
                          f"value}}'), got {show(doc)}")
    out: dict = {}
    _flatten_values(what, doc, prefix, out)
    return out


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
        stat = path.stat()
        key = (str(path.resolve()), stat.st_mtime_ns, stat.st_size)
        if key not in _DOCUMENTS:
            _DOCUMENTS[key] = _load_yaml(path.read_text())
    except yaml.YAMLError as exc:
        raise _yaml_error(path, exc) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: cannot read the file: {exc}") from None
    return copy.deepcopy(_DOCUMENTS[key])


#: The documents read so far, by (file, modification time [ns], size): a process reads each of
#: its parameter files once (a composed rig's nodes all read the same three).
_DOCUMENTS: dict[tuple[str, int, int], object] = {}


def read_parameter_file(path: str | Path) -> list[tuple[str, dict]]:
    """The node sections of a ROS 2 parameter file, in file order: [(node pattern, {dotted: v})].

    Checks the layout as rcl does and raises ConfigError naming the file and what is wrong."""
    doc = read_document(path)
    if doc is None:
        raise ConfigError(f"{path}: an empty file (nothing but blanks or comments); {LAYOUT}")
    if not isinstance(doc, dict):
        raise ConfigError(f"{path}: expected node sections at the top level, got a "
                          f"{type(doc).__name__} ({show(doc)}); {LAYOUT}")
    sections: list[tuple[str, dict]] = []
    _collect_sections(path, doc, "", sections)
    return sections


def _collect_sections(path, doc: dict, namespace: str, out: list) -> None:
    for key, value in doc.items():
        name = f"{namespace}/{str(key).lstrip('/')}" if namespace else str(key)
        if value is None or value == {}:          # `rig: {}`, or a file cut after `/**:`
            raise ConfigError(f"{path}: {name}: an empty section; {LAYOUT}")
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


def check_nothing_empty(path, doc: Mapping, prefix: str = "") -> None:
    """Refuse a section of a plain settings mapping that says nothing: no value (a file cut
    after ``algorithm:``) or an empty mapping; errors name the file and the dotted key."""
    for key, value in doc.items():
        name = dotted(prefix, str(key))
        if value is None:
            raise ConfigError(f"{path}: {name}: no value")
        if isinstance(value, Mapping):
            if not value:
                raise ConfigError(f"{path}: {name}: an empty section")
            check_nothing_empty(path, value, name)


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
