"""Keep pybullet's C-level chatter (``pybullet build time``, ``argv[0]=``, b3 warnings) off the terminal.

Pipeline stage 3 (labels, physics): :mod:`dataset_gen.sim` imports pybullet and connects its clients through
:func:`quiet_fds`, so progress bars of the dataset job stay clean.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import sys
from collections.abc import Iterator

__all__ = ["quiet_fds"]

try:
    _LIBC = ctypes.CDLL(None)
except OSError:  # no C runtime to flush (not on Linux/macOS)
    _LIBC = None


def _flush_c_streams() -> None:
    """Flush C stdio buffers: on a pipe, C ``printf`` output sits there until exit unless flushed."""
    if _LIBC is not None:
        _LIBC.fflush(None)


@contextlib.contextmanager
def quiet_fds() -> Iterator[None]:
    """Point the process's file descriptors 1 and 2 at /dev/null for the block (what C code writes is lost).

    Python's own ``sys.stdout`` / ``sys.stderr`` are flushed first, so nothing written before is lost; an
    exception raised inside still propagates (its traceback is printed after the descriptors are restored).
    """
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (AttributeError, ValueError):  # closed or replaced streams
            pass
    _flush_c_streams()
    try:
        saved = [os.dup(1), os.dup(2)]
    except OSError:  # no descriptors 1/2 (some embedded interpreters): nothing to silence
        yield
        return
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        os.dup2(devnull, 2)
        yield
    finally:
        _flush_c_streams()  # what C wrote inside the block goes to /dev/null, not out after it
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in (*saved, devnull):
            os.close(fd)
