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
