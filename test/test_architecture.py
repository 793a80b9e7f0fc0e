"""The layers are real: folders, import direction, ROS confinement; functions stay small.

``attitude_estimator/{core,data,evaluation,ros}``: core (numpy + filterpy) ← data (no rclpy) ←
evaluation (no rclpy) ← ros (everything that touches rclpy or a ROS message package). Every
rule is checked on the real package by reading its source (every ``import``, also those inside
functions) and by importing it with the forbidden packages blocked; each checker is also run
once on a small synthetic package that breaks its rule, so the test can fail.
"""

from __future__ import annotations

import ast
import importlib.util
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = "attitude_estimator"
LAYERS = {"core": 0, "data": 1, "evaluation": 2, "ros": 3}
"""Rank of each subpackage: a module may import only modules of its own or a lower rank."""
ROS_LAYER = "ros"
MAX_FUNCTION_LINES = 60
"""No function (or method) of the package is longer, from ``def`` to its last line."""
MAX_COMPLEXITY = 12
"""McCabe complexity bound (ruff's C901), the same as ``[tool.ruff.lint.mccabe]``."""
ROS_PACKAGES = ("rclpy", "rcl_interfaces", "builtin_interfaces", "rosidl_runtime_py",
                "rosgraph_msgs", "tf2_ros", "launch", "launch_ros", "ament_index_python")
"""Top-level packages that only the ros layer may import (plus every ``*_msgs`` / ``*_srvs``)."""
FILE_FORMAT_PACKAGES = ("h5py", "rosbags", "matplotlib", "pyulog", "tqdm", "mcap")
"""Packages the estimator core must not need."""


def _is_ros_package(name: str) -> bool:
    top = name.split(".")[0]
    return top in ROS_PACKAGES or top.endswith(("_msgs", "_srvs"))


def modules(root: Path, package: str = PACKAGE) -> dict[str, Path]:
    """``{dotted module name: file}`` of every module of ``package`` under ``root``."""
    out = {}
    for path in sorted((root / package).rglob("*.py")):
        parts = path.relative_to(root).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = path
    return out


def _typing_only(tree: ast.Module) -> set[ast.AST]:
    """Nodes inside ``if TYPE_CHECKING:`` blocks (never run, so never part of a cycle)."""
    nodes = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            for child in node.body:
                nodes.update(ast.walk(child))
    return nodes


def imports(name: str, path: Path, runtime_only: bool = False) -> set[str]:
    """Absolute names of everything ``path`` imports, at any depth (lazy imports too);
    ``runtime_only`` leaves out ``if TYPE_CHECKING:`` imports."""
    tree = ast.parse(path.read_text(), str(path))
    is_package = path.name == "__init__.py"
    skip = _typing_only(tree) if runtime_only else set()
    found = set()
    for node in ast.walk(tree):
        if node in skip:
            continue
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = name.split(".")
                anchor = anchor if is_package else anchor[:-1]
                anchor = anchor[:len(anchor) - node.level + 1]
                base = ".".join(anchor + ([base] if base else []))
            found.add(base)
            found.update(f"{base}.{alias.name}" for alias in node.names)
    return found


def _layer(module: str) -> str | None:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 and parts[0] == PACKAGE else None


def internal_edges(mods: dict[str, Path], runtime_only: bool = False) -> dict[str, set[str]]:
    """Import graph restricted to the package's own modules."""
    return {m: {i for i in imports(m, p, runtime_only) if i in mods and i != m}
            for m, p in mods.items()}


def layer_violations(mods: dict[str, Path]) -> list[str]:
    """Imports that point upward (or out of the four layers)."""
    bad = []
    for source, targets in internal_edges(mods).items():
        for target in targets:
            if target == PACKAGE:
                continue
            s, t = _layer(source), _layer(target)
            if source == PACKAGE:  # the top-level package must not pull any layer in
                bad.append(f"{source} imports {target}")
            elif s not in LAYERS or t not in LAYERS:
                bad.append(f"{source} → {target}: outside the layers {sorted(LAYERS)}")
            elif LAYERS[t] > LAYERS[s]:
                bad.append(f"{source} ({s}) imports upward {target} ({t})")
    return sorted(bad)


def cycles(mods: dict[str, Path]) -> list[list[str]]:
    """Import cycles among the package's modules (typing-only imports do not count)."""
    graph = internal_edges(mods, runtime_only=True)
    found, state = [], {}

    def visit(node: str, stack: list[str]) -> None:
        state[node] = "open"
        for nxt in sorted(graph[node]):
            if state.get(nxt) == "open":
                found.append([*stack[stack.index(nxt):], nxt])
            elif nxt not in state:
                visit(nxt, [*stack, nxt])
        state[node] = "done"

    for node in sorted(graph):
        if node not in state:
            visit(node, [node])
    return found


def ros_outside_ros_layer(mods: dict[str, Path]) -> list[str]:
    """Modules outside ``ros/`` that import rclpy or a ROS message package."""
    return sorted(f"{m} imports {i}" for m, p in mods.items() if _layer(m) != ROS_LAYER
                  for i in imports(m, p) if _is_ros_package(i))


def _shown(path: Path) -> str:
    return str(path.relative_to(ROOT) if path.is_relative_to(ROOT) else path)


def long_functions(mods: dict[str, Path]) -> list[str]:
    """``file:line name: N lines`` of every function over :data:`MAX_FUNCTION_LINES`."""
    found = []
    for path in mods.values():
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                n = node.end_lineno - node.lineno + 1
                if n > MAX_FUNCTION_LINES:
                    found.append(f"{_shown(path)}:{node.lineno} {node.name}: {n} lines")
    return sorted(found)


def complex_functions(mods: dict[str, Path]) -> list[str]:
    """ruff's C901 findings (McCabe complexity over :data:`MAX_COMPLEXITY`) in ``mods``
    (skips the test where ruff is not installed, e.g. the Python 3.12 run)."""
    if importlib.util.find_spec("ruff") is None:
        pytest.skip("ruff is not installed in this environment")
    result = subprocess.run(
        [sys.executable, "-m", "ruff", "check", "--no-cache", "--isolated", "--select", "C901",
         "--config", f"lint.mccabe.max-complexity={MAX_COMPLEXITY}",
         "--output-format", "concise", *map(str, mods.values())],
        capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert result.returncode in (0, 1), result.stderr
    return sorted(line for line in result.stdout.splitlines() if "C901" in line)


# ------------------------------------------------------------------ the real package
MODULES = modules(ROOT)


def test_the_four_layers_are_folders() -> None:
    layers = {_layer(m) for m in MODULES} - {None}
    assert layers == set(LAYERS)
    assert {m for m in MODULES if _layer(m) is None} == {PACKAGE}


def test_imports_point_one_way() -> None:
    assert layer_violations(MODULES) == []


def test_no_import_cycles() -> None:
    assert cycles(MODULES) == []


def test_only_the_ros_layer_touches_ros() -> None:
    assert ros_outside_ros_layer(MODULES) == []


def test_no_function_over_the_limit() -> None:
    assert long_functions(MODULES) == []


def test_no_function_over_the_complexity_bound() -> None:
    assert complex_functions(MODULES) == []


def _import_blocked(names: list[str], blocked: list[str]) -> subprocess.CompletedProcess:
    """Import ``names`` in a fresh interpreter where ``blocked`` packages cannot be imported."""
    code = textwrap.dedent(f"""
        import importlib, sys
        for name in {blocked!r}:
            sys.modules[name] = None   # `import name` now raises ImportError
        for name in {names!r}:
            importlib.import_module(name)
    """)
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120, cwd=ROOT)


def _ros_blocked() -> list[str]:
    msgs = ["sensor_msgs", "geometry_msgs", "std_msgs", "diagnostic_msgs", "nav_msgs",
            "rosgraph_msgs", "std_srvs"]
    return [*ROS_PACKAGES, *msgs]


def test_everything_outside_ros_imports_without_rclpy() -> None:
    names = [m for m in MODULES if _layer(m) != ROS_LAYER]
    result = _import_blocked(names, _ros_blocked())
    assert result.returncode == 0, result.stderr


def test_the_core_imports_without_ros_or_file_formats() -> None:
    names = [m for m in MODULES if _layer(m) == "core"]
    result = _import_blocked(names, [*_ros_blocked(), *FILE_FORMAT_PACKAGES])
    assert result.returncode == 0, result.stderr


# ------------------------------------------------------------------ the checkers can fail
@pytest.fixture
def broken(tmp_path: Path) -> dict[str, Path]:
    """A package that breaks every rule once."""
    files = {
        "__init__.py": "",
        "core/__init__.py": "",
        "core/a.py": "from attitude_estimator.data import b\n",  # upward
        "data/__init__.py": "",
        "data/b.py": "def f():\n    import rclpy\n    from . import c\n",  # ROS, lazy import
        "data/c.py": ("from .b import f\n\n\ndef g(x):\n"  # cycle b ↔ c, long, complex
                      + "".join(f"    if x == {i}:\n        return {i}\n"
                                for i in range(MAX_FUNCTION_LINES // 2))),
        "evaluation/__init__.py": "",
        "ros/__init__.py": "",
        "ros/node.py": "import rclpy\nfrom attitude_estimator.core import a\n",  # allowed
    }
    for rel, text in files.items():
        path = tmp_path / PACKAGE / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    return modules(tmp_path)


def test_checkers_find_each_broken_rule(broken: dict[str, Path]) -> None:
    assert layer_violations(broken) == [
        f"{PACKAGE}.core.a (core) imports upward {PACKAGE}.data (data)",
        f"{PACKAGE}.core.a (core) imports upward {PACKAGE}.data.b (data)"]
    assert [f"{PACKAGE}.data.b", f"{PACKAGE}.data.c", f"{PACKAGE}.data.b"] in cycles(broken)
    assert ros_outside_ros_layer(broken) == [f"{PACKAGE}.data.b imports rclpy"]
    assert [line.split(":")[0].endswith("c.py") for line in long_functions(broken)] == [True]
    assert [line.split(":")[0].endswith("c.py") for line in complex_functions(broken)] == [True]
