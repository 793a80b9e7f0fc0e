"""Rate-limited logging for the per-message path: a flood of bad input must not flood the log."""

from __future__ import annotations

import math
import time
from typing import Any


class ThrottledLog:
    """``warn`` / ``info`` at most once per key every ``interval`` s (monotonic clock); the
    next warning that gets through says how many were suppressed in between."""

    def __init__(self, logger: Any, interval: float) -> None:
        self._logger = logger
        self.interval = interval  # s
        self._at: dict[str, float] = {}  # s, time.monotonic() of the last message per key
        self._suppressed: dict[str, int] = {}

    def warn(self, key: str, text: str) -> None:
        """Warn ``text`` unless ``key`` was warned about less than ``interval`` s ago."""
        now = time.monotonic()
        last = self._at.get(key)
        if last is not None and now - last < self.interval:
            self._suppressed[key] = self._suppressed.get(key, 0) + 1
            return
        self._at[key] = now
        more = self._suppressed.pop(key, 0)
        self._logger.warn(text + (f" ({more} more since the last warning)" if more else ""))

    def info(self, key: str, text: str, interval: float) -> None:
        """Log ``text`` at info level at most once every ``interval`` s per ``key``."""
        now = time.monotonic()
        if now - self._at.get(key, -math.inf) >= interval:
            self._at[key] = now
            self._logger.info(text)
