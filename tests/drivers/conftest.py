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


def payload_weigher(scene, mass: float, com):
    """``weigh(q_arm)``: what ``mass`` at ``com`` weighs on the sensor of ``scene``'s
    platform and placement (6, sensor frame), as the runtime takes it out."""
    from i2snake.calibration.payload import weigher
    from i2snake.config.scene import load_scene
    from i2snake.runtime.teleop import GRAVITY

    sc = load_scene(scene)
    return weigher(sc.load_platform(), sc.placement, mass, com, GRAVITY)


def wrench_readings(r, weigh=None):
    """``(t, w, left)`` of a recording's ``/wrench``: times, readings (n × 6) and, with
    ``weigh``, the readings less the weight at the commanded joints of the same moment (what
    the admittance was given; ``None`` without ``weigh``)."""
    t = np.array([m.t for m in r.topic("/wrench")])
    w = np.hstack([r.field("/wrench", "force_n", 3), r.field("/wrench", "torque_nm", 3)])
    if weigh is None:
        return t, w, None
    tc = np.array([m.t for m in r.topic("/command")])
    qc = r.field("/command", "arm_rad", 7)
    c = np.minimum(np.searchsorted(tc, t), len(tc) - 1)
    return t, w, w - np.array([weigh(qc[i]) for i in c])


def arm_motion_report(path, weigh=None, since: float = 0.0, tol: float = 1e-6) -> str:
    """What a recording says about the arm's first motion after ``since`` [s] (run time): the
    tick it began, the measured and commanded joints' change, the events around it and the
    F/T reading then; with ``weigh(q_arm)`` (the payload's weight on the sensor, 6), what is
    left of the reading once the weight at the commanded joints is taken out — what the
    admittance was given.  For a failure's message: a test that says the arm should stand
    still says, when it did not, when and with what it moved."""
    from i2snake.recording.mcap_log import read_recording

    r = read_recording(path)
    meas, cmd = r.topic("/measured"), r.topic("/command")
    t = np.array([m.t for m in meas])
    q = r.field("/measured", "arm_rad", 7)
    later = np.flatnonzero(t >= since)
    if later.size == 0:
        return f"{path}: nothing measured after {since:.3f} s"
    k0 = int(later[0])
    moved = np.flatnonzero(np.abs(q[k0:] - q[k0]).max(axis=1) > tol)
    lines = [f"{len(meas)} /measured from {t[0]:.3f} to {t[-1]:.3f} s"]
    if moved.size == 0:
        return lines[0] + f"; the arm moved less than {tol:g} rad after {since:.3f} s"
    k = k0 + int(moved[0])
    tk = float(t[k])
    np_fmt = {"precision": 5, "suppress": True, "linewidth": 200}
    with np.printoptions(**np_fmt):
        lines.append(f"first moved at {tk:.4f} s: measured Δq {q[k] - q[k0]}")
        tc = np.array([m.t for m in cmd])
        qc = r.field("/command", "arm_rad", 7)
        j = int(np.searchsorted(tc, tk))
        for i in range(max(j - 2, 0), min(j + 3, len(tc))):
            lines.append(f"  /command {tc[i]:.4f} s: Δq {qc[i] - q[k0]}")
        tw, w, left = wrench_readings(r, weigh)
        i = int(np.searchsorted(tw, tk))
        for n in range(max(i - 3, 0), min(i + 2, len(tw))):
            extra = "" if left is None else f" less the weight {left[n]}"
            lines.append(f"  /wrench {tw[n]:.4f} s: {w[n]}{extra}")
    for m in r.topic("/events"):
        if abs(m.t - tk) < 0.5 or m.data.get("kind") not in ("mode",):
            lines.append(f"  event {m.t:.4f} s {m.data.get('kind')}: {m.data.get('text')}")
    return "\n".join(lines)
