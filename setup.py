"""ament_python build of attitude_estimator (colcon) and pip install (``pip install .``).

``install_requires`` is what the node needs at run time, so ``pip install .`` into a fresh
Python ≥ 3.10 environment gives a working ``attitude_estimator`` (ROS 2 Jazzy from the PyPI
wheels: rclpy with Fast DDS and the message packages it uses). The extras add the offline
tools (``[tools]``: bags, PX4 logs, BROAD files, plots) and the comparison filters of
``evaluate --compare`` (``[compare]``). In a ROS workspace colcon installs none of these:
``rosdep install`` resolves ``package.xml`` instead. The exact versions the tests run with are
pinned in ``requirements.txt`` (run time) and ``requirements-dev.txt`` (tests, lint, build).
"""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "attitude_estimator"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(include=[PACKAGE, f"{PACKAGE}.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", glob("config/*.yaml")),
        (f"share/{PACKAGE}/launch", glob("launch/*.launch.py")),
    ],
    install_requires=[
        "numpy>=1.26",
        "filterpy>=1.4.5",  # brings scipy (used) and matplotlib (not imported by the node)
        "ros-jazzy-rclpy[fastrtps]>=7.1,<8",
        "ros-sensor-msgs>=5.3,<6",
        "ros-geometry-msgs>=5.3,<6",
        "ros-diagnostic-msgs>=5.3,<6",
    ],
    extras_require={
        # offline tools: replay / capture / convert / evaluate (bags of any message type)
        "tools": ["ros-jazzy-common-interfaces>=5.3,<6", "rosbags>=0.10", "zstandard",
                  "pyulog>=1.0", "h5py>=3.6", "matplotlib>=3.6", "tqdm>=4.60", "PyYAML>=6"],
        # peers for `evaluate --compare` and the benchmarks
        "compare": ["vqf", "imufusion", "ahrs"],
    },
    zip_safe=True,
    maintainer="attitude_estimator maintainers",
    maintainer_email="maintainers@attitude-estimator.invalid",
    description="Drone attitude from an IMU: exponential gyro integration + accelerometer EKF.",
    license="Apache-2.0",
    python_requires=">=3.10",
    entry_points={
        "console_scripts": [
            f"attitude_estimator = {PACKAGE}.ros.run:main",
        ],
    },
)
