"""The package builds with colcon (from .venv) into the layout `ros2 run` expects."""

from __future__ import annotations

import ast
import contextlib
import os
import re
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from importlib import metadata
from pathlib import Path

import pytest
import yaml

pytestmark = pytest.mark.xdist_group("colcon")  # one colcon build (module fixture) per run

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent


ROSDEP_KEYS = {
    "numpy": "python3-numpy", "scipy": "python3-scipy", "filterpy": "python3-filterpy-pip",
    "rosbags": "python3-rosbags-pip", "pyulog": "python3-pyulog-pip", "h5py": "python3-h5py",
    "matplotlib": "python3-matplotlib", "tqdm": "python3-tqdm", "yaml": "python3-yaml",
    "pytest": "python3-pytest", "hypothesis": "python3-hypothesis", "mcap": "python3-mcap-pip",
    "vqf": "python3-vqf-pip", "imufusion": "python3-imufusion-pip", "ahrs": "python3-ahrs-pip",
}
"""rosdep key of every third-party Python package the sources import (ROS packages: their
name). A new import fails the test below until it is listed here and in package.xml."""
ROS_PACKAGES = ("rclpy", "rcl_interfaces", "builtin_interfaces", "tf2_ros", "launch",
                "launch_ros", "ament_index_python")
OPTIONAL = {"vqf", "imufusion", "ahrs"}
"""Imported by the package but only for `evaluate --compare`: test dependencies."""
NOT_AT_START_UP = ("matplotlib", "h5py", "rosbags", "tqdm", "pyulog", "mcap", "PIL", "yaml")
"""What the node must not import at start-up (the offline tools' packages)."""


def _depends(kind: str) -> set[str]:
    root = ET.parse(ROOT / "package.xml").getroot()
    return {e.text for e in root if e.tag == kind}


def _third_party_imports(paths: list[Path]) -> set[str]:
    stdlib = set(sys.stdlib_module_names) | {"__future__"}
    local = {"attitude_estimator", "imu_source", "soak", "benchmark", "tune_core"}  # bench/
    local |= {path.stem for path in paths}  # the scanned files' own modules (conftest, …)
    local |= {path.parent.name for path in paths if path.name == "__init__.py"}  # helpers
    names = set()
    for path in paths:
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                names.update(a.name.split(".")[0] for a in node.names)
            elif isinstance(node, ast.ImportFrom) and not node.level and node.module:
                names.add(node.module.split(".")[0])
    return {n for n in names if n not in stdlib and n not in local}


def _rosdep_key(module: str) -> str:
    if module.endswith(("_msgs", "_srvs")) or module in ROS_PACKAGES:
        return module
    assert module in ROSDEP_KEYS, f"{module}: add its rosdep key to ROSDEP_KEYS and package.xml"
    return ROSDEP_KEYS[module]


def test_package_xml_declares_the_ros_package():
    root = ET.parse(ROOT / "package.xml").getroot()
    assert root.get("format") == "3"
    assert root.findtext("name") == "attitude_estimator"
    assert root.find("export/build_type").text == "ament_python"


def test_package_xml_lists_every_dependency_exec_or_test():
    """Every third-party import of the package and the launch file is an exec_depend (the
    comparison filters of evaluate --compare: test_depend), every one of the tests an
    exec_depend or test_depend; pip-only keys missing from the public rosdep database are
    defined in rosdep.yaml."""
    exec_, test = _depends("exec_depend"), _depends("test_depend")
    package = _third_party_imports([*(ROOT / "attitude_estimator").rglob("*.py"),
                                    *(ROOT / "launch").glob("*.py")])
    assert {"rclpy", "numpy", "filterpy", "rosbags", "pyulog", "tf2_ros", "launch"} <= package
    for module in package:
        key = _rosdep_key(module)
        assert key in (exec_ | test if module in OPTIONAL else exec_), (module, key)
    for module in _third_party_imports(list((ROOT / "test").rglob("*.py"))):
        key = _rosdep_key(module)
        assert key in exec_ | test, (module, key)
    assert not exec_ & test
    custom = yaml.safe_load((ROOT / "rosdep.yaml").read_text())
    for key in custom:
        assert key in exec_ | test and key.endswith("-pip"), key


def _requirement_closure(requirements: list[str]) -> set[str]:
    """Distribution names (normalised) reachable from ``requirements`` in this venv."""
    def norm(name: str) -> str:
        return re.sub(r"[-_.]+", "-", name).lower()

    seen: set[str] = set()
    todo = list(requirements)
    while todo:
        req = todo.pop()
        if ";" in req and "extra ==" in req and "fastrtps" not in req:
            continue
        name = norm(re.split(r"[\s\[<>=!~;]", req, maxsplit=1)[0])
        if name in seen:
            continue
        seen.add(name)
        with contextlib.suppress(metadata.PackageNotFoundError):
            todo += metadata.requires(name) or []
    return seen


@pytest.mark.ros
def test_node_start_up_imports_only_what_setup_py_declares():
    """What the console script imports at start-up: no offline-tool package, and every
    distribution it comes from is an install_requires of setup.py (or one of theirs), so
    `pip install .` gives a working node."""
    code = ("import sys; import attitude_estimator.ros.run, attitude_estimator.ros.node, "
            "attitude_estimator.ros.fast_loop; print(' '.join(sorted({m.split('.')[0] for m in "
            "sys.modules})))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120, check=True).stdout.split()
    loaded = set(out) - set(sys.stdlib_module_names) - {"attitude_estimator"}
    assert not loaded & set(NOT_AT_START_UP) - {"yaml"}, loaded & set(NOT_AT_START_UP)
    tree = ast.parse((ROOT / "setup.py").read_text())
    call = next(n for n in ast.walk(tree) if isinstance(n, ast.Call)
                and getattr(n.func, "id", "") == "setup")
    install_requires = ast.literal_eval(next(k.value for k in call.keywords
                                             if k.arg == "install_requires"))
    closure = _requirement_closure(install_requires)
    owners = metadata.packages_distributions()
    for module in sorted(loaded):
        dists = owners.get(module)
        if not dists:  # e.g. cython_runtime: created by a C extension, no distribution
            continue
        assert any(re.sub(r"[-_.]+", "-", d).lower() in closure for d in dists), (module, dists)


@pytest.fixture(scope="module")
def colcon_install(tmp_path_factory) -> Path:
    colcon = shutil.which("colcon", path=str(BIN))
    assert colcon, "colcon is part of the pinned environment (scripts/setup)"
    work = tmp_path_factory.mktemp("colcon")
    # Build a copy of the sources, as a normal workspace does (src/attitude_estimator).
    src = work / "src" / "attitude_estimator"
    shutil.copytree(
        ROOT, src,
        ignore=shutil.ignore_patterns(".venv", ".venv-py312", ".git", "build", "install", "log",
                                      "__pycache__", "*.egg-info", ".pytest_cache", ".hypothesis",
                                      "bags", "out"),
    )
    env = dict(os.environ, AMENT_PREFIX_PATH=str(BIN.parent))
    result = subprocess.run(
        [colcon, "build", "--base-paths", "src", "--build-base", "build",
         "--install-base", "install"],
        cwd=work, env=env, capture_output=True, text=True, timeout=300,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    return work / "install"


@pytest.mark.slow
@pytest.mark.ros
def test_colcon_build_gives_the_ros2_run_layout(colcon_install: Path):
    prefix = colcon_install / "attitude_estimator"
    executable = prefix / "lib" / "attitude_estimator" / "attitude_estimator"
    assert executable.is_file() and os.access(executable, os.X_OK)
    assert "attitude_estimator" in executable.read_text()
    share = prefix / "share" / "attitude_estimator"
    assert (share / "package.xml").is_file()
    assert (prefix / "share" / "ament_index" / "resource_index" / "packages"
            / "attitude_estimator").is_file()
    configs = sorted(p.name for p in (share / "config").glob("*.yaml"))
    assert {"attitude_estimator.yaml", "mavros.yaml"} <= set(configs)
    assert (share / "launch" / "attitude_estimator.launch.py").is_file()
    assert (colcon_install / "setup.bash").is_file()


@pytest.mark.ros
def test_sourced_workspace_resolves_the_package(colcon_install: Path):
    """After `source install/setup.bash`, ament_index finds the package and its executable,
    and Python imports it from the install space (what `ros2 run` relies on)."""
    script = (
        f"export AMENT_PREFIX_PATH={BIN.parent}; source {colcon_install}/setup.bash; "
        f"{sys.executable} -c \""
        "from ament_index_python.packages import get_package_prefix, get_package_share_directory;"
        "import attitude_estimator, os;"
        "p = get_package_prefix('attitude_estimator');"
        "print(p); print(get_package_share_directory('attitude_estimator'));"
        "print(os.path.dirname(attitude_estimator.__file__));"
        "assert os.access(os.path.join(p, 'lib/attitude_estimator/attitude_estimator'), os.X_OK)\""
    )
    out = subprocess.run(
        ["bash", "-c", script], capture_output=True, text=True, timeout=60, cwd=colcon_install
    )
    assert out.returncode == 0, out.stderr
    prefix, share, module = out.stdout.split()
    assert Path(prefix) == colcon_install / "attitude_estimator"
    assert Path(share) == colcon_install / "attitude_estimator" / "share" / "attitude_estimator"
    assert str(colcon_install) in module


def test_pre_commit_runs_the_pinned_ruff_and_the_yaml_and_xml_checks() -> None:
    """.pre-commit-config.yaml: ruff at the rev of requirements-dev.txt's pin (the same rules
    as .venv/bin/ruff), check-yaml and check-xml, every rev pinned to a release tag."""
    config = yaml.safe_load((ROOT / ".pre-commit-config.yaml").read_text())
    pins = dict(line.split("#")[0].strip().split("==") for line in
                (ROOT / "requirements-dev.txt").read_text().splitlines()
                if "==" in line.split("#")[0])
    repos = {r["repo"].rsplit("/", 1)[-1]: r for r in config["repos"]}
    assert repos["ruff-pre-commit"]["rev"] == f"v{pins['ruff']}"
    hooks = {h["id"] for r in config["repos"] for h in r["hooks"]}
    assert {"ruff-check", "check-yaml", "check-xml"} <= hooks
    assert all(re.fullmatch(r"v\d+\.\d+\.\d+", r["rev"]) for r in config["repos"])
