"""Progress bars of the tools: tqdm on stderr, shown only when stderr is a terminal.

ROS-free. Every long job (reading a bag, converting, replaying, evaluating) draws one bar
with :func:`progress_bar`; on a pipe, a file or under a test nothing is written, so outputs
stay machine-readable.
"""

from __future__ import annotations

import sys
from collections.abc import Callable

from tqdm import tqdm


def progress_bar(desc: str, total: int | None = None, unit: str = "msg",
                 shown: bool = True) -> tqdm:
    """A tqdm bar on stderr, disabled unless stderr is a terminal (tqdm's ``disable=None``);
    its final state stays on the terminal.

    Args:
        desc: what is being done (e.g. ``"reading bags/x"``).
        total: units to do, ``None`` if not known yet (set ``bar.total`` later).
        unit: what is counted (``"msg"``, ``"sample"``).
        shown: false gives a bar that never shows (a step that reports no progress).
    """
    return tqdm(total=total, desc=desc, unit=unit, unit_scale=True, file=sys.stderr,
                disable=None if shown else True, leave=True, dynamic_ncols=True)


def counting(bar: tqdm) -> Callable[[int, int], None]:
    """A ``(done since last call, total) → None`` callback (as the bag reader calls it)
    that advances ``bar`` and sets its total."""

    def advance(done: int, total: int) -> None:
        if bar.total != total:
            bar.total = total
        bar.update(done)

    return advance
