"""check_backend() on in-memory backends: it passes a correct one and catches broken ones."""

from __future__ import annotations

import numpy as np
import pytest

from i2snake.backends.base import (
    Arm,
    ArmSession,
    ArmState,
    DeviceFault,
    ForceSensor,
    JointActuators,
    JointState,
    LinkQuality,
    Master,
    MasterSample,
    Pedal,
    Pedals,
    PedalState,
    StaleData,
    Wrench,
    WrenchBlock,
)
from i2snake.errors import InvalidInput, NotWithinLimits
from i2snake.testing import ContractViolation, check_backend


class Clock:
    def __init__(self):
        self.t = 0.0


class FakeMotors(JointActuators):
    def __init__(self, clock, n=3, **kw):
        super().__init__(
            "fake motors",
            tuple(f"m{i}" for i in range(n)),
            -np.ones(n),
            np.ones(n),
            np.full(n, 2.0),
            0.01,
            **kw,
        )
        self.clock = clock
        self.q = np.zeros(n)
        self.t_meas = 0.0
        self.closed_safely = False

    def now(self):
        return self.clock.t

    def _command(self, position):
        self.q = position.copy()

    def _read(self):
        return JointState(self.t_meas, self.q.copy(), np.zeros(self.dof), np.zeros(self.dof))

    def _close(self):
        self.closed_safely = True


class FakeArm(Arm):
    def __init__(self, clock, session=ArmSession.COMMANDING_ACTIVE, quality=LinkQuality.EXCELLENT):
        super().__init__(
            "fake arm", tuple(f"a{i}" for i in range(7)), -np.ones(7), np.ones(7), np.ones(7), 0.001
        )
        self.clock, self.session, self.quality, self.q = clock, session, quality, np.zeros(7)

    def now(self):
        return self.clock.t

    def _command(self, position):
        self.q = position.copy()

    def _read(self):
        return ArmState(
            self.clock.t,
            self.q.copy(),
            np.zeros(7),
            np.zeros(7),
            session=self.session,
            quality=self.quality,
        )


class FakeFT(ForceSensor):
    def __init__(self, clock):
        super().__init__("fake ft")
        self.clock = clock

    def now(self):
        return self.clock.t

    def _read(self):
        return Wrench(self.clock.t, np.array([1.0, 2, 3]), np.array([0.1, 0.2, 0.3]))


class FakeMaster(Master):
    def __init__(self, clock):
        super().__init__("fake master", max_age=0.05)
        self.clock = clock
        self.t_meas = 0.0

    def now(self):
        return self.clock.t

    def _read(self):
        return MasterSample(self.t_meas, np.eye(4), 0.2)


class FakePedals(Pedals):
    def __init__(self, clock):
        super().__init__("fake pedals")
        self.clock = clock

    def now(self):
        return self.clock.t

    def _read(self):
        return PedalState(self.clock.t, frozenset({Pedal.TELEOP}))


def _advance(clock, dt=0.01):
    def f():
        clock.t += dt

    return f


@pytest.mark.parametrize("make", [FakeMotors, FakeArm, FakeFT, FakeMaster, FakePedals])
def test_correct_backends_pass(make):
    clock = Clock()
    b = make(clock)
    check_backend(b, _advance(clock, 0.0))
    assert b.closed


def test_close_is_idempotent_and_a_safe_stop():
    clock = Clock()
    m = FakeMotors(clock)
    with m:
        m.command(np.array([0.01, 0, 0]))
    assert m.closed and m.closed_safely
    m.close()


def test_shared_checks_refuse_bad_commands_before_the_device():
    m = FakeMotors(Clock())
    with pytest.raises(NotWithinLimits, match="m1"):
        m.command(np.array([0, 1.5, 0]))
    with pytest.raises(InvalidInput):
        m.command(np.array([0, np.nan, 0]))
    m.command(np.array([0, 0.01, 0]))
    with pytest.raises(NotWithinLimits, match="velocity"):
        m.command(np.array([0, 0.5, 0]))  # 0.49 rad in one 10 ms period = 49 rad/s > 2
    assert m.q[1] == pytest.approx(0.01)  # the refused command never reached the device


def test_stale_measurements_raise():
    clock = Clock()
    master = FakeMaster(clock)
    master.read()
    clock.t = 0.051
    with pytest.raises(StaleData, match=r"51\.0 ms old"):
        master.read()


def test_arm_refuses_commands_unless_commanding_with_good_quality():
    clock = Clock()
    arm = FakeArm(clock, quality=LinkQuality.FAIR)
    with pytest.raises(DeviceFault, match="FAIR"):
        arm.command(np.zeros(7))
    arm = FakeArm(clock, session=ArmSession.MONITORING_READY)
    with pytest.raises(DeviceFault, match="MONITORING_READY"):
        arm.command(np.zeros(7))


class LeakyMotors(FakeMotors):
    """Broken: reports measurements from the future."""

    def _read(self):
        return JointState(self.clock.t + 1.0, self.q.copy(), np.zeros(self.dof), np.zeros(self.dof))


class NoShapeMotors(FakeMotors):
    """Broken: returns the wrong number of positions."""

    def _read(self):
        return JointState(
            self.clock.t, np.zeros(self.dof + 1), np.zeros(self.dof), np.zeros(self.dof)
        )


class ReadAfterCloseMotors(FakeMotors):
    """Broken: read() bypasses the closed check."""

    def read(self):
        return self._read()


@pytest.mark.parametrize(
    ("cls", "words"),
    [
        (LeakyMotors, "in the future"),
        (NoShapeMotors, "must have shape"),
        (ReadAfterCloseMotors, "after close"),
    ],
)
def test_contract_catches_broken_backends(cls, words):
    with pytest.raises(ContractViolation, match=words):
        check_backend(cls(Clock()))


# --- the F/T block read ------------------------------------------------------------------------


class StreamFT(ForceSensor):
    """A streaming sensor: ``emit`` queues raw samples; the hook hands over the pending ones."""

    def __init__(self, clock, **kw):
        super().__init__("stream ft", **kw)
        self.clock = clock
        self.pending: list[tuple[float, np.ndarray]] = []
        self.lost = 0

    def now(self):
        return self.clock.t

    def emit(self, t, w):
        self.pending.append((t, np.asarray(w, dtype=float)))

    def _read(self):
        t, w = self.pending[-1]
        return Wrench(t, w[:3], w[3:])

    def _read_block(self, max_samples):
        got, self.pending = self.pending, []
        t = np.array([p[0] for p in got])
        w = np.array([p[1] for p in got]).reshape(-1, 6)
        lost, self.lost = self.lost, 0
        return WrenchBlock(t, w, np.zeros(len(got), dtype=bool), lost=lost)


def _emit_ramp(s, t0, n, dt=1 / 8000):
    for i in range(n):
        s.emit(t0 + i * dt, [i, 0, 0, 0, 0, -i])


def test_a_block_is_every_sample_since_the_last_oldest_first_with_the_bias_removed():
    clock = Clock()
    s = StreamFT(clock)
    s.set_bias(np.array([1.0, 0, 0, 0, 0, 0]))
    _emit_ramp(s, 0.0, 8)
    clock.t = 0.001
    b = s.read_block(64)
    assert len(b) == 8 and b.complete and b.dropped == 0 and b.t_read == 0.001
    np.testing.assert_allclose(b.t, np.arange(8) / 8000)
    np.testing.assert_allclose(b.wrench[:, 0], np.arange(8) - 1.0)  # bias removed
    np.testing.assert_allclose(b.wrench[:, 5], -np.arange(8))
    assert b.newest.t == b.t[-1] and b.newest.force[0] == 6.0
    assert len(s.read_block(64)) == 0  # nothing new since: an empty block
    _emit_ramp(s, 0.001, 3)
    assert s.read_block(64).t[0] == pytest.approx(0.001)  # only the new ones


def test_the_bound_drops_the_oldest_and_counts_them():
    clock = Clock()
    s = StreamFT(clock)
    _emit_ramp(s, 0.0, 20)
    s.lost = 2
    clock.t = 0.0025
    b = s.read_block(5)
    assert len(b) == 5 and b.dropped == 15 and b.lost == 2
    np.testing.assert_allclose(b.wrench[:, 0], np.arange(15, 20))  # the newest five


def test_a_sample_the_previous_block_returned_is_not_returned_again():
    clock = Clock()
    s = StreamFT(clock)
    _emit_ramp(s, 0.0, 4)
    s.read_block(8)
    _emit_ramp(s, 2 / 8000, 4)  # overlaps the last two
    b = s.read_block(8)
    np.testing.assert_allclose(b.t, np.arange(4, 6) / 8000)


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_a_non_finite_sample_in_a_block_is_a_device_fault(bad):
    clock = Clock()
    s = StreamFT(clock)
    _emit_ramp(s, 0.0, 4)
    s.pending[2] = (s.pending[2][0], np.array([0, bad, 0, 0, 0, 0]))
    with pytest.raises(DeviceFault, match="non-finite wrench"):
        s.read_block(8)


def test_block_times_that_do_not_increase_are_a_device_fault():
    clock = Clock()
    s = StreamFT(clock)
    _emit_ramp(s, 0.0, 4)
    s.pending[3] = (s.pending[1][0], s.pending[3][1])
    with pytest.raises(DeviceFault, match="increasing"):
        s.read_block(8)


def test_a_block_whose_newest_sample_is_old_is_stale_and_so_is_an_empty_one():
    clock = Clock()
    s = StreamFT(clock, max_age=0.01)
    with pytest.raises(StaleData, match="no data yet"):
        s.read_block(8)  # nothing ever came
    _emit_ramp(s, 0.0, 8)
    clock.t = 0.005
    assert len(s.read_block(8)) == 8
    clock.t = 0.009
    assert len(s.read_block(8)) == 0  # nothing new, the newest still fresh
    clock.t = 0.0115
    with pytest.raises(StaleData, match=r"10\.6 ms old"):
        s.read_block(8)
    _emit_ramp(s, 0.0005, 2)  # new samples, but old ones
    with pytest.raises(StaleData):
        s.read_block(8)


@pytest.mark.parametrize("bound", [0, -1, 2.5, None])
def test_a_bound_that_is_not_a_positive_integer_is_refused(bound):
    with pytest.raises(InvalidInput, match="max_samples"):
        FakeFT(Clock()).read_block(bound)


def test_the_default_block_of_a_backend_without_blocks_is_its_newest_sample():
    clock = Clock()
    s = FakeFT(clock)  # implements _read only
    s.set_bias(np.array([0.5, 0, 0, 0, 0, 0]))
    b = s.read_block(8)
    assert len(b) == 1 and not b.complete and b.t[0] == 0.0
    np.testing.assert_allclose(b.wrench[0], [0.5, 2, 3, 0.1, 0.2, 0.3])
    assert len(s.read_block(8)) == 0  # the same sample again: not new
    clock.t = 0.001
    assert len(s.read_block(8)) == 1


class MalformedBlockFT(StreamFT):
    def _read_block(self, max_samples):
        return WrenchBlock(np.zeros(2), np.zeros((3, 6)), np.zeros(2, dtype=bool))


def test_a_malformed_block_is_a_device_fault():
    with pytest.raises(DeviceFault, match="malformed block"):
        MalformedBlockFT(Clock()).read_block(8)
