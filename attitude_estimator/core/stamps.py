"""Stamp sequencing: which samples advance the state, and over which interval.

The filter integrates the gyro over ``Δt = t_k − t_last`` from header stamps, so one wrong
stamp can cost far more than its own sample: a stamp 0.5 s ahead used to re-initialise the
filter and then make the next 0.5 s of good samples look stale; one stamp far in the past used
to reset it. A single sample cannot tell an outlier from a real jump, the next one can:

* ``0 < Δt ≤ W``: in sequence, the state advances (``W`` = :meth:`StampGate.window`, a few
  observed sample intervals);
* ``−time_jump_threshold ≤ Δt ≤ 0``: stale (repeated or reordered), dropped;
* otherwise the sample is *held* (:data:`HOLD`). The next sample decides: if it follows the
  last accepted stamp, the held one was an outlier and is dropped (counted as
  ``stamp_outlier``); if it follows the held one, the stream really jumped, and the held
  sample is applied first — as a reset (backward jump: bag loop, simulator restart), a
  re-initialisation (forward gap longer than :meth:`StampGate.gap`), or a plain step across
  (a short loss, or the rate dropped, e.g. 1 kHz → 100 Hz).

The observed interval ``τ̂`` is a running mean of in-sequence steps (re-seeded by a confirmed
jump), so the window and the gap follow the sensor's rate from 2 kHz down to 5 Hz, and ±50 %
jitter stays in sequence. Before the first step, ``W`` is :data:`INITIAL_WINDOW`.
"""

from __future__ import annotations

from attitude_estimator.core.parameters import EstimatorParameters

WINDOW_INTERVALS = 4.0
"""``W = max(WINDOW_INTERVALS · τ̂, …)``: ±50 % jitter and rate doubling stay in sequence."""
INTERVAL_GAIN = 0.05
"""Weight of one in-sequence step in the running interval ``τ̂`` (≈ 20 samples)."""

INITIAL_WINDOW = 1.0
"""s: ``W`` before any step was seen (the slowest supported IMU, 5 Hz, steps 0.2 s)."""

IN_SEQUENCE, STALE, HOLD = "in_sequence", "stale", "hold"
"""What :meth:`StampGate.judge` says about a stamp."""
OUTLIER, CONFIRMED, NEITHER = "outlier", "confirmed", "neither"
"""What :meth:`StampGate.resolve` says about a held stamp."""


class StampGate:
    """Sequencing of stamps against the last accepted one (see module docstring)."""

    def __init__(self, params: EstimatorParameters) -> None:
        self.configure(params)
        self.restart()

    def configure(self, params: EstimatorParameters) -> None:
        """Thresholds from validated parameters."""
        self._max_dt = params.max_dt
        self._jump = params.time_jump_threshold
        self._gap_intervals = params.gap_intervals

    def restart(self) -> None:
        """Forget the observed interval (after a reset: the next sensor may be another)."""
        self.interval: float | None = None
        self.window = max(self._max_dt, INITIAL_WINDOW)
        """``W`` (s): the largest forward step taken as in sequence."""

    def gap(self) -> float:
        """Forward jump (s) above which a confirmed jump re-initialises instead of stepping
        across: ``max(max_dt, gap_intervals · τ̂)``."""
        if self.interval is None:
            return self._max_dt
        return max(self._max_dt, self._gap_intervals * self.interval)

    def judge(self, dt: float) -> str:
        """:data:`IN_SEQUENCE`, :data:`STALE` or :data:`HOLD` for ``dt`` (s) after the last
        accepted stamp."""
        if dt <= 0.0:
            return STALE if dt >= -self._jump else HOLD
        return IN_SEQUENCE if dt <= self.window else HOLD

    def resolve(self, dt_last: float, dt_held: float) -> str:
        """With a sample held, the next one is ``dt_last`` s after the last accepted stamp and
        ``dt_held`` s after the held one: :data:`OUTLIER` if it continues from the last
        accepted stamp, :data:`CONFIRMED` if it continues from the held one (any step up to
        :meth:`gap` or :data:`INITIAL_WINDOW`, so a drop of the rate, or a recording's own
        first gap after a loop, confirms too), else :data:`NEITHER`."""
        if 0.0 < dt_last <= self.window:
            return OUTLIER
        if 0.0 < dt_held <= max(self.gap(), self.window, INITIAL_WINDOW):
            return CONFIRMED
        return NEITHER

    def stepped(self, dt: float) -> None:
        """An in-sequence step of ``dt`` s was taken: update ``τ̂`` and ``W``."""
        interval = self.interval
        interval = dt if interval is None else interval + INTERVAL_GAIN * (dt - interval)
        self.interval = interval
        self.window = WINDOW_INTERVALS * interval

    def reseed(self, dt: float) -> None:
        """A confirmed jump: the stream now runs at steps of ``dt`` s."""
        self.interval = dt
        self.window = WINDOW_INTERVALS * dt
