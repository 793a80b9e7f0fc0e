"""The ``attitude_estimator`` console script: start-up, signals, one-line errors, exit status.

This module imports nothing heavy at first: SIGINT and SIGTERM handlers are installed as its
first statements, when it runs as the console script (or ``python -m``), and again by
:func:`main` before rclpy, numpy and filterpy are imported (≈ 1 s), so a signal at any moment
after CPython's own start-up (≈ 40 ms, see the README) ends the process cleanly:

* before :func:`main` runs, or during those imports: exit status 0, no traceback;
* while the node starts or runs: the fast loop is asked to stop (it returns within
  ``executor_period``), the node is destroyed and rclpy shut down on this thread, exit 0;
* any later signal (Ctrl-C under a launch file often delivers two, a few ms apart) is
  ignored: by the handler while ``main`` runs, then by the kernel — ``main`` sets both signals
  to ``SIG_IGN`` before it returns, because CPython resets a Python handler to the default
  during its finalisation (~0.1 s after ``main`` returns) and the process would die of the
  signal, while it keeps an ignored signal ignored. So a second signal can neither touch a
  destroyed entity nor kill the process half-way through its shutdown. (Set from the handler
  itself, ``SIG_IGN`` would make CPython report a signal still pending as "ignored due to
  race condition"; ``signal.signal`` in plain code runs the pending handlers first.) Called
  in-process, ``main`` therefore leaves SIGINT and SIGTERM ignored.

The handlers are ours, not rclpy's: rclpy's shut the context down from another thread while
this one may still be tearing down publishers. Invalid start-up parameters (a wrong type, a
value out of range, an unknown choice, a params file that does not parse) print one line on
stderr and exit with status 1, and so does an rclpy the node was not written for
(:mod:`.compat`: it names the version found and what is missing) or none at all.
"""

from __future__ import annotations

import signal
import sys

EARLY_SIGNALS: list[int] = []
"""Signals that came after this module started loading and before :func:`main` ran."""


def _early_stop(signum: int, frame: object) -> None:
    EARLY_SIGNALS.append(signum)


if __name__ == "__main__" or sys.argv[0].rsplit("/", 1)[-1] == "attitude_estimator":
    # the console script (or python -m): from here on a signal is a stop request, not a
    # KeyboardInterrupt traceback out of the next import (before this line, CPython's own
    # start-up and the package's two __init__ files run: ≈ 40 ms in which it still is)
    for _signal in (signal.SIGINT, signal.SIGTERM):
        signal.signal(_signal, _early_stop)

import re  # noqa: E402
from collections.abc import Callable  # noqa: E402

USAGE = """\
usage: attitude_estimator [--ros-args [-p NAME:=VALUE ...] [--params-file FILE] [-r FROM:=TO ...]]

Estimates the attitude from sensor_msgs/Imu on imu/data_raw; publishes attitude
(geometry_msgs/QuaternionStamped), imu/data (sensor_msgs/Imu) and /diagnostics.
Parameters: README "Parameters", or config/attitude_estimator.yaml (every one, with defaults).

example:
  attitude_estimator --ros-args -r imu/data_raw:=/mavros/imu/data_raw -p use_ekf:=true
"""


SIGNALS = (signal.SIGINT, signal.SIGTERM)
"""The signals that stop the node."""


class _Interrupted(BaseException):
    """A signal arrived while the modules were still being imported."""


class StopRequest:
    """SIGINT/SIGTERM handler: the first signal requests a stop, later ones are ignored."""

    def __init__(self) -> None:
        self.requested = False
        self.importing = True  # a signal now abandons the imports
        self._on_stop: Callable[[], None] | None = None

    def __call__(self, signum: int, frame: object) -> None:
        if self.requested:
            return
        self.requested = True
        if self.importing:
            raise _Interrupted
        if self._on_stop is not None:
            self._on_stop()

    def on_stop(self, callback: Callable[[], None] | None) -> None:
        """Call ``callback`` on the stop request (at once if it already came); None detaches."""
        self._on_stop = callback
        if callback is not None and self.requested:
            callback()


def _one_line(error: BaseException) -> str:
    """The first line of ``error`` without rcl's source locations (``, at file.c:123``)."""
    text = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
    return re.sub(r",? at /\S+:\d+", "", text)


def main(args: list[str] | None = None) -> int:
    """Run the node until SIGINT/SIGTERM (see the module docstring); returns the exit status.

    ``args``: the command line (default ``sys.argv``), ROS arguments after ``--ros-args``.
    """
    argv = list(sys.argv if args is None else args)
    stop = StopRequest()
    try:
        for sig in SIGNALS:
            signal.signal(sig, stop)
        if EARLY_SIGNALS:  # a stop request while this module was still loading
            return _ignore_signals(0)
        own = argv[1:argv.index("--ros-args")] if "--ros-args" in argv else argv[1:]
        if "-h" in own or "--help" in own:
            print(USAGE, end="")
            return 0
        # the heavy imports (rclpy, numpy, filterpy: ≈ 1 s) while a signal abandons them
        from attitude_estimator.ros import fast_loop, node  # noqa: F401
        stop.importing = False
    except _Interrupted:
        return _ignore_signals(0)
    except ImportError as error:  # no rclpy, or not one .compat supports (it names what lacks)
        if error.name != "rclpy":
            raise
        print(f"attitude_estimator: cannot start: {_one_line(error)}", file=sys.stderr)
        return _ignore_signals(1)
    return _ignore_signals(_run(argv, stop))


def _run(argv: list[str], stop: StopRequest) -> int:
    """Start rclpy with ``argv``, run the node in a :class:`~.fast_loop.FastLoop` until
    ``stop`` is requested (or the context shuts down), destroy both and shut rclpy down;
    returns the exit status (1 after a one-line error)."""
    import gc

    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    from attitude_estimator.ros.fast_loop import FastLoop
    from attitude_estimator.ros.node import AttitudeEstimatorNode

    try:
        rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    except Exception as error:  # rcl: a params file that does not parse, bad --ros-args
        print(f"attitude_estimator: cannot start: {_one_line(error)}", file=sys.stderr)
        return 1
    node = loop = None
    status = 0
    try:
        node = AttitudeEstimatorNode()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        loop = FastLoop(node, executor)
        stop.on_stop(loop.request_stop)
        gc.collect()
        gc.freeze()  # start-up objects (rclpy, numpy, scipy) out of the collector's way
        if not stop.requested:
            loop.spin()
    except ExternalShutdownException:
        pass
    except ValueError as error:  # invalid start-up parameters: the message names them
        print(f"attitude_estimator: {_one_line(error)}", file=sys.stderr)
        status = 1
    finally:
        stop.on_stop(None)
        if loop is not None:
            loop.destroy()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return status


def _ignore_signals(status: int) -> int:
    """Ignore SIGINT and SIGTERM from now on (module docstring); returns ``status``."""
    for sig in SIGNALS:
        signal.signal(sig, signal.SIG_IGN)
    return status


if __name__ == "__main__":
    sys.exit(main())
