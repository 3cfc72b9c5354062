"""In-memory devices for trying and testing the calibration procedures without a simulator.

A snake transmission with deadband and gain per DOF (:class:`FakeTransmission`), a tip sensor
(joint angles or tip pose), an F/T sensor with bias, noise and a sensitivity matrix, a
tracked master that performs the guided motions, and motors with encoder offsets and hard
stops.  Each has a ``step()`` that lets one period pass (the procedures' ``advance``).

As in the simulator, the true parameters sit in ``ground_truth_*`` attributes, which the
procedures never read (the tests wrap the fakes to prove it).  Every RNG is passed in.
"""

from __future__ import annotations

import numpy as np

from i2snake.backends.base import (
    ForceSensor,
    JointActuators,
    JointState,
    Master,
    MasterSample,
    Wrench,
)
from i2snake.calibration.deadband import DeadbandDof
from i2snake.calibration.sensors import PoseSensor, TipMeasurement
from i2snake.model.snake import ACTUATED

DT = 0.01


class Clock:
    def __init__(self) -> None:
        self.t = 0.0


class FakeTransmission(JointActuators):
    """7 snake DOFs: the motor follows the command, the joint = gain·(play) + offset, reached
    with a first-order lag of time constant ``lag`` [s] (0: at once)."""

    def __init__(self, clock, backlash, gain, offset=None, *, stuck=(), lag=0.0, name="fake-snake"):
        n = len(ACTUATED)
        lower = np.array([-1.57] + [-1.396] * 6)
        super().__init__(name, ACTUATED, lower, -lower, np.full(n, 1.5), DT)
        self.clock = clock
        off = np.zeros(n) if offset is None else np.asarray(offset, float)
        self.ground_truth_backlash = np.asarray(backlash, float)
        self.ground_truth_gain = np.asarray(gain, float)
        self._dofs = [
            DeadbandDof(float(b), float(g), float(c))
            for b, g, c in zip(self.ground_truth_backlash, self.ground_truth_gain, off, strict=True)
        ]
        self._stuck = {ACTUATED.index(s) for s in stuck}
        self.lag = float(lag)  # first-order joint lag [s] behind the play output
        self._cmd = np.zeros(n)
        self.ground_truth_q = np.array([d.output(0.0) for d in self._dofs])
        self.commands = 0

    def now(self):
        return self.clock.t

    def _command(self, position):
        self._cmd = position.copy()
        self.commands += 1

    def step(self):
        self.clock.t += DT
        for i, d in enumerate(self._dofs):
            if i not in self._stuck:
                target = d.output(float(self._cmd[i]))
                a = 1.0 if self.lag <= 0 else 1.0 - np.exp(-DT / self.lag)
                self.ground_truth_q[i] += a * (target - self.ground_truth_q[i])

    def _read(self):
        z = np.zeros(self.dof)
        return JointState(self.clock.t, self._cmd.copy(), z, z)


class FakeTipSensor(PoseSensor):
    """Joint angles (mode "q") or the tip pose in the snake base frame (mode "pose"), noisy."""

    def __init__(self, trans, rng, *, mode="q", noise=1e-3, snake=None, blind=False):
        super().__init__("fake-tip")
        self.trans, self.rng, self.mode, self.noise, self.snake = trans, rng, mode, noise, snake
        self.blind = blind

    def now(self):
        return self.trans.clock.t

    def _read(self):
        t = self.trans.clock.t
        if self.blind:
            return TipMeasurement(t, q=np.full(7, np.nan), valid=False)
        q = self.trans.ground_truth_q
        if self.mode == "q":
            return TipMeasurement(t, q=q + self.rng.normal(0, self.noise, 7))
        T = self.snake.frame_pose(q, "tip")
        # noise: position [m] and a small rotation [rad]
        T[:3, 3] += self.rng.normal(0, self.noise, 3)
        w = self.rng.normal(0, 5 * self.noise, 3)
        K = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
        T[:3, :3] = (np.eye(3) + K + 0.5 * K @ K) @ T[:3, :3]
        U, _, Vt = np.linalg.svd(T[:3, :3])
        T[:3, :3] = U @ Vt
        return TipMeasurement(t, T_base_tip=T)


class FakeFT(ForceSensor):
    def __init__(self, clock, rng, bias, noise, sensitivity=None):
        super().__init__("FT-fake-1")
        self.clock, self.rng = clock, rng
        self.ground_truth_bias = np.asarray(bias, float)
        self.noise = np.asarray(noise, float)
        self.S = np.eye(6) if sensitivity is None else np.asarray(sensitivity, float)
        self.load = np.zeros(6)
        self.drift = np.zeros(6)  # per second

    def now(self):
        return self.clock.t

    def apply(self, w):
        self.load = np.zeros(6) if w is None else np.asarray(w, float)

    def step(self):
        self.clock.t += 1e-3

    def _read(self):
        v = (
            self.S @ self.load
            + self.ground_truth_bias
            + self.drift * self.clock.t
            + self.rng.normal(0, self.noise)
        )
        return Wrench(self.clock.t, v[:3], v[3:])


class FakeMaster(Master):
    """Scripted hand: guided motions along the monitor's axes, seen in the tracker frame."""

    def __init__(self, clock, rng, T_monitor_tracker, *, noise=5e-4, length=0.12, n=200):
        super().__init__("trakstar-fake")
        self.clock, self.rng = clock, rng
        self.T_tracker_monitor = np.linalg.inv(T_monitor_tracker)
        self.noise, self.length, self.n = noise, length, n
        self.p_monitor = np.zeros(3)
        self._path: list[np.ndarray] = []

    def now(self):
        return self.clock.t

    def guide(self, step):
        from i2snake.calibration.registration import MONITOR_AXES

        if step == "origin":
            self._path = [np.zeros(3)] * 10**6
            return
        d = MONITOR_AXES[step]
        # out along the axis, with a slight human wobble, then hold
        frac = np.minimum(1.4 * np.linspace(0, 1, self.n), 1.0)
        side = self.rng.normal(size=3)
        side -= (side @ d) * d
        side /= np.linalg.norm(side)
        wob = 0.002 * np.sin(np.pi * frac)[:, None] * side  # a 2 mm bow, none at the ends
        self._path = list(np.outer(frac * self.length, d) + wob)

    def step(self):
        self.clock.t += 0.01
        if self._path:
            self.p_monitor = self._path.pop(0)

    def _read(self):
        p = self.T_tracker_monitor[:3, :3] @ self.p_monitor + self.T_tracker_monitor[:3, 3]
        T = np.eye(4)
        T[:3, 3] = p + self.rng.normal(0, self.noise, 3)
        return MasterSample(self.clock.t, T)


class FakeStopMotors(JointActuators):
    """Motors whose encoders are off by ``offset`` and that stall against hard stops."""

    def __init__(self, clock, offsets, stops, *, gain=2.0):
        n = len(offsets)
        super().__init__(
            "fake-motors",
            tuple(f"m{i}" for i in range(n)),
            np.full(n, -2.0),
            np.full(n, 2.0),
            np.full(n, 1.0),
            DT,
        )
        self.clock = clock
        self.ground_truth_offset = np.asarray(offsets, float)
        self.stops = np.asarray(stops, float)  # true positions of the stops (signed)
        self.gain = gain  # A per rad of following error
        self._cmd = self.ground_truth_offset.copy()  # at true zero

    def now(self):
        return self.clock.t

    def _command(self, position):
        self._cmd = position.copy()

    def step(self):
        self.clock.t += DT

    def _true(self):
        target = self._cmd - self.ground_truth_offset
        return np.where(
            self.stops >= 0, np.minimum(target, self.stops), np.maximum(target, self.stops)
        ), target

    def _read(self):
        q, target = self._true()
        return JointState(
            self.clock.t, q + self.ground_truth_offset, np.zeros(self.dof), self.gain * (target - q)
        )
