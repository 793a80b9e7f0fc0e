"""ament_python build of attitude_estimator (colcon) and editable pip install (scripts/setup)."""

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
    ],
    install_requires=["setuptools"],
    extras_require={
        # Peers for `evaluate --compare` and the benchmarks (not needed at run time).
        "bench": ["vqf", "imufusion", "ahrs"],
    },
    zip_safe=True,
    maintainer="attitude_estimator maintainers",
    maintainer_email="maintainers@attitude-estimator.invalid",
    description="Drone attitude from an IMU: exponential gyro integration + accelerometer EKF.",
    license="Apache-2.0",
    python_requires=">=3.10",
    entry_points={
        "console_scripts": [
            f"attitude_estimator = {PACKAGE}.ros.node:main",
        ],
    },
)
