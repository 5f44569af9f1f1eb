"""package.xml declares every package the code imports, with keys `rosdep` resolves.

Every top-level import of the installed code (maryland_sim/, maryland_control/, launch/) must map
to an exec_depend, every import of the tests (test/, `pytest.importorskip` included) to an
exec_depend or a test_depend, through IMPORT_KEYS. A declared key must resolve: a ROS package,
one of the standard rosdep keys this project relies on (STANDARD_KEYS), or a key of the
repository's rosdep.yaml (a custom rosdep source, README "In a ROS 2 workspace"), which installs
it with pip on Debian and Ubuntu.
"""

from __future__ import annotations

import ast
import re
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parents[2]
INSTALLED = ("maryland_sim", "maryland_control", "launch")
FIRST_PARTY = {"maryland_sim", "maryland_control"}

#: The rosdep database cannot be reached from the test: these are the standard keys (rosdistro's
#: rosdep/python.yaml) package.xml relies on, each an apt package of Debian and Ubuntu. A key
#: added to package.xml that is neither here, a ROS package nor in rosdep.yaml fails the test.
STANDARD_KEYS = {"python3-numpy", "python3-scipy", "python3-yaml", "python3-matplotlib",
                 "python3-pytest", "python3-pil", "python3-ruamel.yaml"}
#: ROS packages (of the ROS 2 distribution, and maryland_msgs of this repository).
ROS_PACKAGES = {"rclpy", "builtin_interfaces", "std_msgs", "sensor_msgs", "geometry_msgs",
                "rosgraph_msgs", "visualization_msgs", "trajectory_msgs", "diagnostic_msgs",
                "control_msgs", "action_msgs", "rcl_interfaces", "ament_index_python",
                "tf2_msgs",
                "launch", "launch_ros", "maryland_msgs"}
#: Top-level import name -> the rosdep key that provides it.
IMPORT_KEYS = {
    **{name: name for name in ROS_PACKAGES},
    "numpy": "python3-numpy", "scipy": "python3-scipy", "yaml": "python3-yaml",
    "matplotlib": "python3-matplotlib", "pytest": "python3-pytest", "PIL": "python3-pil",
    "ruamel": "python3-ruamel.yaml",
    "numba": "python3-numba-pip", "pymoo": "python3-pymoo-pip", "rosbags": "python3-rosbags-pip",
    "mcap": "python3-mcap-pip", "distributed": "python3-dask-distributed-pip",
    "dask": "python3-dask-distributed-pip", "rerun": "python3-rerun-sdk-pip",
    "mcap_ros2": "python3-mcap-ros2-support-pip", "skfuzzy": "python3-scikit-fuzzy-pip",
}


def declared() -> dict[str, set[str]]:
    """{'exec': keys, 'test': keys} of package.xml (<depend> counts as both)."""
    root = ET.parse(REPO / "package.xml").getroot()
    both = {e.text.strip() for e in root.iter("depend")}
    return {"exec": both | {e.text.strip() for e in root.iter("exec_depend")},
            "test": both | {e.text.strip() for e in root.iter("test_depend")}}


def imports_of(path: Path) -> set[str]:
    """Top-level names `path` imports: import statements (absolute) and the string given to
    `pytest.importorskip` or `importlib.import_module`."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            found.add(node.module.split(".")[0])
        elif (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
              and node.func.attr in ("importorskip", "import_module") and node.args
              and isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str)):
            found.add(node.args[0].value.split(".")[0])
    return found


def third_party(folders, local: set[str] = frozenset()) -> dict[str, set[str]]:
    """{import name: files importing it} of the .py files under `folders`, without the standard
    library, the first-party packages and the `local` modules (the tests' own helpers)."""
    out: dict[str, set[str]] = {}
    for folder in folders:
        for path in sorted((REPO / folder).rglob("*.py")):
            for name in imports_of(path):
                if name in sys.stdlib_module_names or name in FIRST_PARTY or name in local:
                    continue
                out.setdefault(name, set()).add(str(path.relative_to(REPO)))
    return out


def helper_modules() -> set[str]:
    """The modules the tests import from their own folders (and from bench/, its scripts)."""
    return {p.stem for folder in ("test", "bench") for p in (REPO / folder).rglob("*.py")}


def imports_of_the_tests() -> dict[str, set[str]]:
    """{import name: files} of the tests' third-party imports."""
    return third_party(["test"], helper_modules())


def rosdep_yaml() -> dict:
    return yaml.safe_load((REPO / "rosdep.yaml").read_text())


def test_every_import_of_the_installed_code_is_an_exec_depend():
    keys = declared()["exec"]
    missing = {name: sorted(files)[0] for name, files in third_party(INSTALLED).items()
               if IMPORT_KEYS.get(name) not in keys}
    assert not missing, ("imported but not declared as exec_depend of package.xml (add the key, "
                         f"and the import to IMPORT_KEYS): {missing}")


def test_every_import_of_the_tests_is_declared():
    keys = declared()
    missing = {name: sorted(files)[0] for name, files in imports_of_the_tests().items()
               if IMPORT_KEYS.get(name) not in keys["exec"] | keys["test"]}
    assert not missing, f"imported by the tests but not declared in package.xml: {missing}"


def test_every_declared_key_resolves_and_is_used():
    keys = declared()
    custom = set(rosdep_yaml())
    unresolved = sorted(k for k in keys["exec"] | keys["test"]
                        if k not in STANDARD_KEYS | ROS_PACKAGES | custom)
    assert not unresolved, (f"package.xml keys neither standard, a ROS package nor in "
                            f"rosdep.yaml: {unresolved}")
    used = {IMPORT_KEYS[n] for n in third_party(INSTALLED) if n in IMPORT_KEYS}
    used |= {IMPORT_KEYS[n] for n in imports_of_the_tests() if n in IMPORT_KEYS}
    assert sorted((keys["exec"] | keys["test"]) - used) == [], "declared but imported nowhere"


def test_the_custom_keys_install_with_pip_what_requirements_pins():
    pinned = set()
    for line in (REPO / "requirements" / "python.txt").read_text().splitlines():
        match = re.match(r"([A-Za-z0-9_.\-]+(\[[a-z,]+\])?)==", line.strip())
        if match:
            pinned.add(match.group(1).lower())
    for key, rules in rosdep_yaml().items():
        assert key.endswith("-pip"), key
        for os_name in ("debian", "ubuntu"):
            packages = rules[os_name]["pip"]["packages"]
            assert packages and all(p.lower() in pinned for p in packages), (key, os_name, packages)


def test_the_readme_names_the_standard_keys_and_the_custom_source():
    """The workspace section of the user docs (docs/ROS.md, linked from the README)."""
    readme = (REPO / "README.md").read_text()
    assert "docs/ROS.md" in readme
    doc = (REPO / "docs" / "ROS.md").read_text()
    workspace = doc[doc.index("## In a ROS 2 workspace"):]
    assert all(f"`{key}`" in workspace for key in STANDARD_KEYS), sorted(
        k for k in STANDARD_KEYS if f"`{k}`" not in workspace)
    assert "rosdep.yaml" in workspace and "sources.list.d" in workspace
