"""The package builds with colcon (from .venv) into the layout `ros2 run` expects."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent


def test_package_xml_declares_the_ros_package():
    root = ET.parse(ROOT / "package.xml").getroot()
    assert root.get("format") == "3"
    assert root.findtext("name") == "attitude_estimator"
    assert root.find("export/build_type").text == "ament_python"
    depends = {e.text for e in root if e.tag.endswith("depend")}
    for name in ("rclpy", "sensor_msgs", "geometry_msgs", "std_msgs", "diagnostic_msgs",
                 "python3-numpy"):
        assert name in depends, name
    assert any("filterpy" in d for d in depends)


@pytest.fixture(scope="module")
def colcon_install(tmp_path_factory) -> Path:
    colcon = shutil.which("colcon", path=str(BIN))
    assert colcon, "colcon is part of the pinned environment (scripts/setup)"
    work = tmp_path_factory.mktemp("colcon")
    # Build a copy of the sources, as a normal workspace does (src/attitude_estimator).
    src = work / "src" / "attitude_estimator"
    shutil.copytree(
        ROOT, src,
        ignore=shutil.ignore_patterns(".venv", ".git", "build", "install", "log", "__pycache__",
                                      "*.egg-info", ".pytest_cache", ".hypothesis", "bags", "out"),
    )
    env = dict(os.environ, AMENT_PREFIX_PATH=str(BIN.parent))
    result = subprocess.run(
        [colcon, "build", "--base-paths", "src", "--build-base", "build",
         "--install-base", "install"],
        cwd=work, env=env, capture_output=True, text=True, timeout=300,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    return work / "install"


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
    assert "attitude_estimator.yaml" in configs
    assert (colcon_install / "setup.bash").is_file()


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
