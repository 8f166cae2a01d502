"""The packages stand as the design says: one package per concern, libraries without rclpy,
perception and planning beside the world (never on it) at run time, no import circles.

The import graph is read from the sources (every import, at module level or inside a function),
so a lazy import cannot hide a dependency; the run-time check imports the nodes for real."""

from __future__ import annotations

import ast
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from ros_harness import REPO

SRC = REPO / "src"
PACKAGES = ["osf_bringup", "osf_common", "osf_interfaces", "osf_perception", "osf_planner",
            "osf_sim_bridge", "osf_viperx"]
# The only modules of perception and planning that may use the simulator: they generate the
# training data their models learn from, when it is missing.
TRAINING_DATA = {"osf_perception.kiloosf.training", "osf_planner.propnet.training"}
# What each package may import of the others (its package.xml says the same).
ALLOWED = {
    "osf_common": set(),
    "osf_interfaces": {"osf_common"},
    "osf_viperx": {"osf_common", "osf_interfaces"},
    "osf_sim_bridge": {"osf_common", "osf_interfaces", "osf_viperx"},
    "osf_perception": {"osf_common", "osf_interfaces"},
    "osf_planner": {"osf_common", "osf_interfaces"},
    "osf_bringup": {"osf_common", "osf_interfaces", "osf_perception", "osf_planner",
                    "osf_sim_bridge", "osf_viperx"},
}


def source_files() -> dict[str, Path]:
    """module name -> file, for every first-party module under src/."""
    out = {}
    for package in PACKAGES:
        root = SRC / package / (package + "_py" if package == "osf_interfaces" else package)
        for path in sorted(root.rglob("*.py")):
            parts = list(path.relative_to(root).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join([package, *parts])] = path
    return out


def imports(path: Path, modules: dict[str, Path]) -> set[str]:
    """Every module ``path`` imports anywhere in it: first-party ones resolved to the longest
    known module, others by their top-level name."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        names = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [f"{node.module}.{a.name}" for a in node.names] + [node.module]
        for name in names:
            parts = name.split(".")
            while parts and ".".join(parts) not in modules:
                parts.pop()
            found.add(".".join(parts) if parts else name.split(".")[0])
    return found


@pytest.fixture(scope="module")
def graph() -> dict[str, set[str]]:
    modules = source_files()
    return {name: imports(path, modules) for name, path in modules.items()}


def package_of(module: str) -> str:
    return module.split(".")[0]


def is_node_module(module: str) -> bool:
    return ".nodes" in module


def test_library_modules_never_import_rclpy(graph):
    offenders = sorted(m for m, deps in graph.items()
                       if not is_node_module(m) and "rclpy" in deps)
    assert not offenders, f"library modules importing rclpy: {offenders}"


def test_packages_import_only_what_they_stand_on(graph):
    wrong = sorted(f"{m} -> {d}" for m, deps in graph.items() for d in deps
                   if package_of(d) in ALLOWED and package_of(d) != package_of(m)
                   and package_of(d) not in ALLOWED[package_of(m)]
                   and not (m in TRAINING_DATA and package_of(d) == "osf_sim_bridge"))
    assert not wrong, "imports across packages that the layout forbids:\n" + "\n".join(wrong)


def test_the_package_manifests_declare_what_the_code_imports(graph):
    for package in PACKAGES:
        xml = ET.parse(SRC / package / "package.xml").getroot()
        declared = {e.text for tag in ("depend", "exec_depend") for e in xml.iter(tag)}
        used = {package_of(d) for m, deps in graph.items() if package_of(m) == package
                for d in deps if package_of(d) in ALLOWED and package_of(d) != package}
        assert used <= declared, f"{package}/package.xml lacks {sorted(used - declared)}"
        description = xml.findtext("description").strip()
        assert description and "\n" not in description, package


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle among first-party modules, if any (depth-first search)."""
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m: str) -> list[str] | None:
        state[m] = 1
        stack.append(m)
        for d in sorted(graph.get(m, ())):
            if d not in graph or d == m:
                continue
            if state.get(d) == 1:
                return stack[stack.index(d):] + [d]
            if d not in state and (found := visit(d)):
                return found
        stack.pop()
        state[m] = 2
        return None

    for m in sorted(graph):
        if m not in state and (found := visit(m)):
            return found
    return None


def test_no_import_circle_between_modules(graph):
    # A package's __init__ importing its own modules is not a circle of two modules.
    edges = {m: {d for d in deps if not m.startswith(d + ".")} for m, deps in graph.items()}
    cycle = _cycle(edges)
    assert cycle is None, " -> ".join(cycle)


def test_the_cycle_finder_finds_a_planted_circle():
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b"}, "b": set()}) is None


def test_perception_and_planning_nodes_run_without_the_simulator():
    """Imported for real: neither the simulator package nor PyBullet is loaded."""
    nodes = ["osf_perception.nodes.camera_ingest", "osf_perception.nodes.estimator",
             "osf_perception.nodes.calibrator", "osf_planner.nodes.planner",
             "osf_viperx.nodes.viperx_driver"]
    script = ("import sys\n" + "".join(f"import {n}\n" for n in nodes) +
              "print(sorted(m for m in sys.modules if m.split('.')[0] in "
              "('osf_sim_bridge', 'pybullet')))\n")
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().splitlines()[-1] == "[]", out.stdout
