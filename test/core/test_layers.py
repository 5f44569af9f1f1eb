"""The package's layers: every module imports only its own layer and the layers below it.

Read from the source with `ast` (nothing is imported), so a lazy import inside a function
counts as much as one at the top of a module.
"""

import ast
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]

#: Layers bottom up; a module belongs to the longest prefix it matches. `maryland_control` (the
#: declaration engine, the gains schema, the controller kernels, the kernel cache) is the bottom:
#: it imports nothing of `maryland_sim` (`test_maryland_control_imports_nothing_of_maryland_sim`).
#: Its example node sits with the nodes: it imports rclpy and the messages, nothing of the rig.
LAYERS = [
    ("controllers", ["maryland_control"]),
    ("base", ["maryland_sim.base"]),
    ("model", ["maryland_sim.model"]),
    ("loop", ["maryland_sim.loop"]),
    ("bags", ["maryland_sim.bags"]),
    ("studies", ["maryland_sim.studies"]),
    ("ros", ["maryland_sim.ros"]),
    ("nodes", ["maryland_control.examples", "maryland_sim.nodes"]),
    ("cli", ["maryland_sim.cli"]),
    ("package", ["maryland_sim"]),
]
#: The lowest layer allowed to import rclpy (and other ROS client packages).
ROS_FROM = "ros"
ROS_PACKAGES = ("rclpy", "rcl_interfaces", "rosgraph_msgs", "sensor_msgs", "geometry_msgs",
                "maryland_msgs", "std_msgs", "tf2_msgs")
RANK = {name: i for i, (name, _) in enumerate(LAYERS)}


def layer_of(module: str) -> str:
    best = None
    for name, prefixes in LAYERS:
        for prefix in prefixes:
            if module == prefix or module.startswith(prefix + "."):
                if best is None or len(prefix) > len(best[1]):
                    best = (name, prefix)
    assert best is not None, module
    return best[0]


def modules():
    for pkg in ("maryland_sim", "maryland_control"):
        for path in sorted((REPO / pkg).rglob("*.py")):
            rel = path.relative_to(REPO).with_suffix("")
            parts = list(rel.parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            yield ".".join(parts), path


def imports_of(module: str, path: Path):
    tree = ast.parse(path.read_text())
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name, node.lineno
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module
            yield target, node.lineno
            for alias in node.names:   # `from pkg import submodule`
                yield f"{target}.{alias.name}", node.lineno


ALL = list(modules())


@pytest.mark.parametrize("module,path", ALL, ids=[m for m, _ in ALL])
def test_imports_only_go_down(module, path):
    mine = RANK[layer_of(module)]
    climbing = []
    for target, line in imports_of(module, path):
        top = target.split(".")[0]
        if top in ("maryland_sim", "maryland_control"):
            known = {m for m, _ in ALL}
            if target not in known:          # `from pkg import name`: a name, not a module
                continue
            theirs = RANK[layer_of(target)]
            if theirs > mine and layer_of(target) != "package":
                climbing.append(f"line {line}: {target} ({layer_of(target)})")
        elif top in ROS_PACKAGES and mine < RANK[ROS_FROM]:
            climbing.append(f"line {line}: {target} (ROS below the ros layer)")
    assert not climbing, f"{module} ({layer_of(module)}) imports upwards: " + "; ".join(climbing)


def test_every_layer_is_populated():
    seen = {layer_of(m) for m, _ in ALL}
    assert seen == set(RANK), set(RANK) - seen


@pytest.mark.parametrize("module,path", [(m, p) for m, p in ALL
                                         if m.split(".")[0] == "maryland_control"],
                         ids=[m for m, _ in ALL if m.split(".")[0] == "maryland_control"])
def test_maryland_control_imports_nothing_of_maryland_sim(module, path):
    found = sorted({f"line {line}: {target}" for target, line in imports_of(module, path)
                    if target.split(".")[0] == "maryland_sim"})
    assert not found, f"{module} imports maryland_sim: " + "; ".join(found)


def module_graph() -> dict[str, set[str]]:
    """{module: the modules of the two packages it imports}: `from pkg import sub` imports the
    submodule `sub`, and the package itself only for a name that is not a submodule."""
    known = {m for m, _ in ALL}
    graph: dict[str, set[str]] = {m: set() for m in known}
    for module, path in ALL:
        package = module if path.name == "__init__.py" else module.rpartition(".")[0]
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                graph[module] |= {a.name for a in node.names if a.name in known}
            elif isinstance(node, ast.ImportFrom):
                target = node.module or ""
                if node.level:
                    parts = package.split(".")
                    parts = parts[:len(parts) - node.level + 1]
                    target = ".".join(parts + ([node.module] if node.module else []))
                for alias in node.names:
                    sub = f"{target}.{alias.name}"
                    graph[module].add(sub if sub in known else target)
        graph[module] &= known - {module}
    return graph


def import_cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected sets of more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    cycles: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            members = []
            while True:
                w = stack.pop()
                members.append(w)
                if w == v:
                    break
            if len(members) > 1:
                cycles.append(sorted(members))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return cycles


def test_no_import_cycles():
    assert import_cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    graph = module_graph()
    assert "maryland_control.fractional" in graph["maryland_control.controllers"]
    assert import_cycles(graph) == []
