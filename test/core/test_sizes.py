"""Small rooms: no module of the two packages over MAX_MODULE_LINES lines, no function over
MAX_FUNCTION_LINES (a function's lines run from its `def`, decorators excluded, to its last
line, nested functions included). Read from the source with `ast`; nothing is imported."""

import ast
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
PACKAGES = ("maryland_sim", "maryland_control")
MAX_MODULE_LINES = 500
MAX_FUNCTION_LINES = 80


def sources() -> list[Path]:
    return [p for pkg in PACKAGES for p in sorted((REPO / pkg).rglob("*.py"))]


def functions(tree: ast.AST, qualname: str = ""):
    """(qualified name, lines) of every function and method under `tree`, nested ones too."""
    for node in ast.iter_child_nodes(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            name = f"{qualname}.{node.name}" if qualname else node.name
            if not isinstance(node, ast.ClassDef):
                yield name, node.end_lineno - node.lineno + 1
            yield from functions(node, name)
        else:
            yield from functions(node, qualname)


def test_the_packages_have_sources():
    assert len(sources()) > 50
    names = {n for n, _ in functions(ast.parse((REPO / "maryland_sim/loop/runner.py").read_text()))}
    assert {"Runner.simulate", "_closed_loop"} <= names      # methods by class, kernels by name


def test_no_module_over_the_limit():
    long = [f"{p.relative_to(REPO)}: {n} lines" for p in sources()
            if (n := len(p.read_text().splitlines())) > MAX_MODULE_LINES]
    assert not long, f"modules over {MAX_MODULE_LINES} lines: " + "; ".join(long)


def test_no_function_over_the_limit():
    long = [f"{p.relative_to(REPO)}: {name} {n} lines" for p in sources()
            for name, n in functions(ast.parse(p.read_text())) if n > MAX_FUNCTION_LINES]
    assert not long, f"functions over {MAX_FUNCTION_LINES} lines: " + "; ".join(long)
