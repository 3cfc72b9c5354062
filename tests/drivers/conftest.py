"""Shared helpers of the driver tests: unique virtual CAN channels, waits that end early."""

from __future__ import annotations

import time
import uuid
from collections.abc import Callable

import numpy as np
import pytest

from i2snake.runtime.clock import GcPauses

pytest.importorskip("can", reason="python-can is in the test extra")


def wait_until(cond: Callable[[], bool], timeout: float = 10.0, what: str = "condition") -> None:
    """Poll ``cond`` every 2 ms; fail after ``timeout`` s (generous: CI machines are loaded)."""
    end = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > end:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(0.002)


@pytest.fixture
def channel() -> str:
    """A virtual CAN channel name no other test uses."""
    return f"test-{uuid.uuid4().hex}"


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(1234)


@pytest.fixture(autouse=True)
def frozen_heap():
    """Each driver test runs on a frozen heap, as the runtime runs its control loop.

    By the drivers' tests this session's heap holds ~200,000 objects; a full collection of
    them stopped every thread for 130–220 ms here (and 280 ms on CI, where an EPOS2 heartbeat
    consumer of 50 ms then tripped during a fixture's start-up).  Freezing is not a way round
    the drivers' timing: the drivers and emulators still see every pause the test's own
    allocations cause.
    """
    with GcPauses(collect=False):
        yield
