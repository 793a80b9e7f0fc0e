"""One IMU per estimator: lock onto one ``frame_id`` and reject the others.

Two IMUs publishing on the same topic (a second sensor mounted rotated, a second driver) must
not be fused as one sensor: that gives tens of degrees of error, or, with two clocks, a
re-initialisation on every sample. The node therefore uses the messages of one source only:

* with ``expected_frame_id`` set, the source is that ``frame_id``, for the node's lifetime;
* otherwise the first sample the estimator *accepts* chooses it (garbage cannot lock); when the
  locked source has been silent for longer than ``source_timeout`` s (the IMU failed, the driver
  was restarted with another frame) the next accepted sample of another source takes over, and
  the estimator is reset first (the state of one sensor is meaningless for another).

Messages of any other ``frame_id`` are rejected under :data:`OTHER_SOURCE` and remembered by
name (at most :data:`MAX_OTHERS`), so ``/diagnostics`` can say what is going on.

The frame is compared as the raw CDR bytes of the string (NUL included), which the fast decoder
gives without decoding text: a slice and a bytes comparison per message.
"""

from __future__ import annotations

from attitude_estimator.core.outcome import Outcome

OTHER_SOURCE = Outcome.OTHER_SOURCE.value
"""Rejection reason (counter key) of messages from another IMU than the locked one."""
MAX_OTHERS = 8
"""Other frames remembered by name (garbage frame_ids must not grow memory)."""
REJECT, USE, SWITCH = 0, 1, 2
"""What :meth:`SourceLock.other` says about a message of another frame."""


def frame_key(frame_id: str) -> bytes:
    """The comparison key of ``frame_id``: its UTF-8 bytes and the NUL, as in CDR."""
    return frame_id.encode("utf-8", "replace") + b"\x00"


def frame_name(key: bytes) -> str:
    """``frame_id`` text of a key from :func:`frame_key` (or the CDR bytes)."""
    return key[:-1].decode("utf-8", "replace")


class SourceLock:
    """Which IMU source (``frame_id``) the node uses; see the module docstring.

    ``key`` is the locked frame's key (None: not locked yet); ``last_seen`` the arrival time
    (s, monotonic) of its last message. The node updates ``last_seen`` itself on the hot path
    and calls :meth:`other` only for a message whose key differs.
    """

    def __init__(self, expected_frame_id: str, timeout: float) -> None:
        self.timeout = timeout  # s, see source_timeout
        self.expected: bytes | None = None
        self.key: bytes | None = None
        self.last_seen = -1e300  # s
        self.others: dict[bytes, float] = {}  # other frame key → last arrival (s)
        self.switches = 0
        self.configure(expected_frame_id)

    def configure(self, expected_frame_id: str) -> None:
        """Set ``expected_frame_id`` ('' = lock onto the first accepted source). Setting one
        locks onto it at once; clearing it lets the next accepted sample choose."""
        expected = frame_key(expected_frame_id) if expected_frame_id else None
        if expected is not None:
            self.key = expected
        elif self.expected is not None:
            self.key = None
        self.expected = expected
        self.others.clear()

    def other(self, key: bytes, now: float) -> int:
        """A message of ``key`` ≠ :attr:`key` arrived at ``now`` (s): :data:`USE` (nothing
        locked yet), :data:`SWITCH` (the locked source timed out: the lock is released, the
        caller resets the estimator before using the sample) or :data:`REJECT`."""
        if self.key is None:
            return USE
        if self.expected is None and now - self.last_seen > self.timeout:
            self.key = None
            self.switches += 1
            return SWITCH
        if key in self.others or len(self.others) < MAX_OTHERS:
            self.others[key] = now
        return REJECT

    def take(self, key: bytes, now: float) -> None:
        """Lock onto ``key`` (its sample was accepted at ``now``, s)."""
        self.key = key
        self.last_seen = now

    def rejected_since(self, since: float) -> list[str]:
        """Names of the other frames rejected at or after ``since`` (s, monotonic), sorted."""
        return sorted(frame_name(k) for k, t in self.others.items() if t >= since)

    @property
    def frame_id(self) -> str:
        """The locked ``frame_id`` ('' while not locked)."""
        return "" if self.key is None else frame_name(self.key)
