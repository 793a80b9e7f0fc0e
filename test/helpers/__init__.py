"""Shared test helpers: the one place test modules import common code from.

Test modules never import each other (nor ``conftest``): streams, harnesses, rigs and paths
they share live here, one module per topic:

* :mod:`helpers.paths` — the repository, the bundled bags, the shared datasets (no ROS).
* :mod:`helpers.mag_streams` — synthetic IMU + magnetometer streams with an exact truth.
* :mod:`helpers.truth` — exact orientation of synthetic rotations (vectorised).
* :mod:`helpers.cli` — running the commands (in-process ``main(argv)``, on a terminal).
* :mod:`helpers.evaluate_cli` — the ROS-free evaluate command and a synthetic recording.
* :mod:`helpers.user_bags` — a user's own bag (MAVROS topics) written with rosbags.
* :mod:`helpers.dds` — waiting on DDS events (needs rclpy only when called).
* :mod:`helpers.node_harness` — the node in-process plus a test node (needs rclpy).
* :mod:`helpers.fault_rig` — the node as a process plus a feeding peer (needs rclpy).

``test/`` is on ``sys.path`` through pytest's rootdir-relative import of ``conftest.py``, and
``bench/`` through ``pythonpath`` in ``pyproject.toml``: no module edits ``sys.path``.
"""
