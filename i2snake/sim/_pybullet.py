"""PyBullet, imported once, with its native console chatter sent to stderr.

PyBullet's C++ core prints to the process' stdout (the build time on import, URDF importer
warnings on load).  ``--json`` commands must print JSON alone on stdout, so those native
writes are redirected to stderr (file descriptor level) around import, connect and load.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import sys
from collections.abc import Iterator


def _flush_c_stdio() -> None:
    """Flush the C library's stdout buffer (PyBullet prints with printf)."""
    with contextlib.suppress(Exception):
        ctypes.CDLL(None).fflush(None)


@contextlib.contextmanager
def stdout_to_stderr() -> Iterator[None]:
    """Send writes to file descriptor 1 (including from C code) to file descriptor 2."""
    try:
        sys.stdout.flush()
        saved = os.dup(1)
    except (OSError, ValueError):  # no real stdout (e.g. under a test runner capture)
        yield
        return
    try:
        os.dup2(2, 1)
        yield
    finally:
        with contextlib.suppress(OSError, ValueError):
            sys.stdout.flush()
        _flush_c_stdio()
        os.dup2(saved, 1)
        os.close(saved)


with stdout_to_stderr():
    import pybullet as pb

__all__ = ["pb", "stdout_to_stderr"]
