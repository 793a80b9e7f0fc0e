"""Where things are: the repository, its bundled bags and the shared datasets (ROS-free)."""

from __future__ import annotations

import os
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
"""The repository (the checkout that holds ``test/``)."""

BAGS = ROOT / "bags"
"""The bundled rosbag2 bags."""

DATASETS = Path(os.environ.get("ATTITUDE_ESTIMATOR_DATASETS", ROOT.parent / "shared" / "datasets"))
"""The project's shared datasets (BROAD trials, PX4 logs): ``shared/datasets`` beside the
repository, as in the workspace and in CI; override with ``ATTITUDE_ESTIMATOR_DATASETS``."""
