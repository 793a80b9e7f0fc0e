"""Running the commands as a user does: in-process through their ``main(argv)`` (what the
error and option tests need: the exit status and what was printed), or on a pseudo-terminal
in a subprocess (progress bars). One subprocess smoke test per command stays in its module."""

from __future__ import annotations

import contextlib
import fcntl
import io
import os
import pty
import struct
import subprocess
import termios
from collections.abc import Callable
from pathlib import Path

from helpers.paths import ROOT


def run_main(main: Callable[[list[str]], int], *args: str | Path) -> subprocess.CompletedProcess:
    """``main([*args])`` in this process, as ``python -m MODULE ARGS`` would run it: the exit
    status (argparse's ``SystemExit`` included) and what it printed on stdout and stderr
    (not a terminal: no progress bar), as a :class:`subprocess.CompletedProcess`."""
    argv = [str(a) for a in args]
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            status = main(argv)
        except SystemExit as exit_:
            status = exit_.code if isinstance(exit_.code, int) else (exit_.code is not None)
    return subprocess.CompletedProcess(argv, status, out.getvalue(), err.getvalue())


def on_terminal(args: list[str], timeout: float = 300) -> tuple[int, str]:
    """Run ``args`` with stderr on a pseudo-terminal; (exit status, what stderr showed)."""
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 120, 0, 0))  # 24×120
    with subprocess.Popen(args, cwd=ROOT, stdin=subprocess.DEVNULL,
                          stdout=subprocess.DEVNULL, stderr=slave) as process:
        os.close(slave)
        chunks = []
        while True:
            try:
                data = os.read(master, 65536)
            except OSError:  # EIO: the terminal's other end closed
                break
            if not data:
                break
            chunks.append(data)
        status = process.wait(timeout=timeout)
    os.close(master)
    return status, b"".join(chunks).decode(errors="replace")
