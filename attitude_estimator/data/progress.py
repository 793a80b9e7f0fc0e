"""Progress bars of the tools: tqdm on stderr, shown only when stderr is a terminal.

ROS-free. Every long job (reading a bag, converting, replaying, evaluating) draws one bar
with :func:`progress_bar`; on a pipe, a file or under a test nothing is written, so outputs
stay machine-readable. The jobs themselves report through a ``(done since the last call,
total) → None`` callback (:func:`counting` turns a bar into one), called every so many items
by a :class:`StepProgress`; tqdm is imported only when a bar is made.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from typing import TYPE_CHECKING

if TYPE_CHECKING:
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
    from tqdm import tqdm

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


class StepProgress:
    """Reports items done to a ``progress(done since the last call, total)`` callback: every
    ``step`` items (:meth:`advance` once an item), the rest at :meth:`finish`; nothing at all
    when ``progress`` is ``None``.

    Args:
        progress: the callback, or ``None``.
        total: items to do in all (passed on with every call).
        step: items between two calls.
    """

    def __init__(self, progress: Callable[[int, int], None] | None, total: int,
                 step: int) -> None:
        self._progress, self._total, self._step = progress, total, step
        self._pending = 0

    def advance(self) -> None:
        """One more item done."""
        self._pending += 1
        if self._progress is not None and self._pending >= self._step:
            self._report()

    def finish(self) -> None:
        """Report the items not reported yet."""
        if self._progress is not None and self._pending:
            self._report()

    def _report(self) -> None:
        self._progress(self._pending, self._total)
        self._pending = 0
