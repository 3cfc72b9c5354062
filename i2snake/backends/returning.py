"""A device's return to where it started, not cut short by a stop signal.

A procedure that moves a device (a calibration's sweep, its wrist poses) brings it back at its
end, and from wherever it was when it failed or was stopped.  On the robot the command line
turns SIGINT and SIGTERM into an exception raised where the program is
(:class:`~i2snake.runtime.robot_session.SafeStopSignals`); the first one arriving *during* such a
return would cut it short and leave the arm or the snake where it was.  Inside
:func:`returning_safely` the signal's handler does not raise: it hands its exception to
:func:`defer`, which :func:`returning_safely` raises once the return is over (unless the return
itself failed: that error goes on instead).

Only the main thread, where Python runs signal handlers, uses it.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

_depth = 0
_deferred: list[BaseException] = []


def shielded() -> bool:
    """A return is under way: a stop signal's handler should :func:`defer`, not raise."""
    return _depth > 0


def defer(exc: BaseException) -> None:
    """Raise ``exc`` when the return under way is over (the first one deferred wins)."""
    _deferred.append(exc)


@contextmanager
def returning_safely() -> Iterator[None]:
    """Run a device's return to its start to its end, then raise a stop deferred meanwhile."""
    global _depth
    _depth += 1
    try:
        yield
    finally:
        _depth -= 1
        pending = _deferred[:1] if _depth == 0 else []
        if _depth == 0:
            _deferred.clear()
    if pending:
        raise pending[0]
