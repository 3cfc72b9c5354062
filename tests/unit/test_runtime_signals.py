"""The robot run's stop-signal handler (:class:`SafeStopSignals`), called as the interpreter
calls it: between any two bytecodes of whatever the main thread is doing."""

from __future__ import annotations

import logging
import signal
import sys

import pytest

from i2snake.runtime.robot_session import SafeStopSignals, StoppedBySignal


class _BusyStream:
    """A stream in the middle of a write (the handler interrupted it): what a buffered
    stream raises when a signal handler writes to it again."""

    def write(self, text: str) -> int:
        raise RuntimeError("reentrant call inside <_io.BufferedWriter name='<stderr>'>")

    def flush(self) -> None:
        raise RuntimeError("reentrant call inside <_io.BufferedWriter name='<stderr>'>")


def test_a_signal_during_the_cleanup_says_so_without_touching_a_busy_stream(monkeypatch, capfd):
    """Once stopping, further signals are ignored, with a line on stderr.  The cleanup may be
    writing to stderr when one comes (a drive's close, the recording's size): the handler
    went through logging to the same stream, the re-entered write raised, and logging's own
    error report to stderr raised again, out of the handler into the interrupted cleanup.  It
    now writes the line to the descriptor itself."""
    busy = _BusyStream()
    handler = logging.StreamHandler(busy)
    root = logging.getLogger()
    root.addHandler(handler)
    monkeypatch.setattr(sys, "stderr", busy)
    try:
        guard = SafeStopSignals()
        guard.loop = True
        guard.handle(signal.SIGTERM, None)  # the first: a stop request for the loop
        assert guard.stopping and guard.requests == [signal.SIGTERM]
        guard.handle(signal.SIGINT, None)  # a second, during the cleanup
        guard.handle(signal.SIGTERM, None)
    finally:
        root.removeHandler(handler)
    err = capfd.readouterr().err
    assert err.count("ignored: stopping safely") == 2, err
    assert "SIGINT ignored" in err and "SIGTERM ignored" in err
    assert guard.requests == [signal.SIGTERM]  # the ignored ones asked nothing


def test_the_first_signal_before_the_loop_raises_stopped_by_signal():
    guard = SafeStopSignals()
    with pytest.raises(StoppedBySignal):
        guard.handle(signal.SIGINT, None)
    assert guard.stopping


def test_a_first_signal_during_a_devices_return_is_raised_once_it_is_back():
    """A procedure's return of the arm or the snake to its start (a calibration's end, or its
    failure): a first SIGTERM in it raised there and left the device where it was."""
    from i2snake.backends.returning import returning_safely

    guard = SafeStopSignals()
    steps = []
    with pytest.raises(StoppedBySignal) as err:
        with returning_safely():
            for k in range(5):
                if k == 1:
                    guard.handle(signal.SIGTERM, None)  # as the interpreter would, mid-return
                steps.append(k)
    assert steps == [0, 1, 2, 3, 4] and err.value.name == "SIGTERM"
    assert guard.stopping  # and any later one is ignored
    with returning_safely():  # the deferred stop was raised once, not again
        steps.append(5)
    # a return that fails raises its own error, and the deferred stop is dropped with it
    guard = SafeStopSignals()
    with pytest.raises(ValueError):
        with returning_safely():
            guard.handle(signal.SIGINT, None)
            raise ValueError("the arm refused the command")
    with returning_safely():
        steps.append(6)
    assert steps[-2:] == [5, 6]
