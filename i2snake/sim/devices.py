"""Simulated devices behind the same backend base classes as the real drivers.

Every class here implements only the private hooks of :mod:`i2snake.backends.base`; the
shared checks (shape, NaN, limits, speed, staleness, closed) are the base classes' own, so a
controller cannot tell these from the real devices.  Their clock is the world's sim time.

* :class:`SimSnakeMotors` — the 7 capstan motors [rad], currents [A] (the joints move
  through the simulated tendons: backlash, elongation, compliance).
* :class:`SimInstrument` — one instrument's 5 hinges + grasper [rad], torques [N·m].
* :class:`SimArm` — the iiwa at 1 kHz, measured positions and torques; the session is
  ``COMMANDING_ACTIVE`` with quality ``EXCELLENT``.
* :class:`SimForceSensor` — the wrench applied to the handle (scripted, or keys in the GUI).
* :class:`SimMaster`, :class:`SimPedals` — scripted or replayed (keyboard in the GUI).
* :class:`SimCamera` — tip camera frames at the scene's fps.
"""

from __future__ import annotations

import itertools
import math
from typing import TYPE_CHECKING

import numpy as np

from i2snake.backends.base import (
    Arm,
    ArmSession,
    ArmState,
    BackendSet,
    Camera,
    CameraFrame,
    ForceSensor,
    JointActuators,
    JointState,
    LinkQuality,
    Master,
    MasterSample,
    Pedal,
    Pedals,
    PedalState,
    Wrench,
)
from i2snake.config.scene import MasterPoint, PedalPoint, WrenchPoint
from i2snake.model.chain import rpy_matrix
from i2snake.model.iiwa import ARM_JOINTS
from i2snake.model.snake import ACTUATED
from i2snake.sim.assembly import INSTRUMENT_JOINTS

if TYPE_CHECKING:
    from i2snake.sim.world import World


class SimSnakeMotors(JointActuators):
    """The 7 snake motors: command and read capstan angles [rad]; effort = current [A]."""

    def __init__(self, world: World, command_rate: float) -> None:
        super().__init__(
            "sim snake motors",
            tuple(f"motor_{n}" for n in ACTUATED),
            world.motor_lower,
            world.motor_upper,
            world.motor_velocity_limit,
            1.0 / command_rate,
        )
        self.world = world
        self._last_phi = world.motor_position
        self._last_t = world.t

    def now(self) -> float:
        return self.world.t

    def _command(self, position: np.ndarray) -> None:
        self.world.set_motor_command(position)

    def _read(self) -> JointState:
        w = self.world
        phi, t = w.motor_position, w.t
        dt = t - self._last_t
        vel = (phi - self._last_phi) / dt if dt > 0 else np.zeros(7)
        self._last_phi, self._last_t = phi, t
        return JointState(t, phi, vel, w.transmission.motor_current.copy())

    def _close(self) -> None:
        if not self.world._closed:  # safe stop: hold where the motors are
            self.world.set_motor_command(self.world.motor_position)


class SimInstrument(JointActuators):
    """One instrument: 5 hinges + grasper [rad]; effort = joint torque [N·m]."""

    def __init__(self, world: World, name: str, command_rate: float) -> None:
        vel = np.full(len(INSTRUMENT_JOINTS), world.platform.instrument.velocity_limit)
        super().__init__(
            f"sim {name}",
            tuple(f"{name}_{j}" for j in INSTRUMENT_JOINTS),
            world.instrument_lower,
            world.instrument_upper,
            vel,
            1.0 / command_rate,
        )
        self.world = world
        self.instrument = name

    def now(self) -> float:
        return self.world.t

    def _command(self, position: np.ndarray) -> None:
        self.world.set_instrument_command(self.instrument, position)

    def _read(self) -> JointState:
        q, v, tau = self.world.instrument_state(self.instrument)
        return JointState(self.world.t, q, v, tau)

    def _close(self) -> None:
        if not self.world._closed:
            self.world.set_instrument_command(
                self.instrument, self.world.instrument_state(self.instrument)[0]
            )


class SimArm(Arm):
    """The iiwa, position-controlled at 1 kHz with KUKA's velocity limits."""

    def __init__(self, world: World, command_rate: float) -> None:
        a = world.platform.arm
        super().__init__(
            "sim iiwa",
            ARM_JOINTS,
            np.array([lo for lo, _ in a.joint_limits]),
            np.array([hi for _, hi in a.joint_limits]),
            np.array(a.velocity_limits),
            1.0 / command_rate,
        )
        self.world = world

    def now(self) -> float:
        return self.world.t

    def _command(self, position: np.ndarray) -> None:
        self.world.set_arm_command(position)

    def _link_state(self) -> tuple[float, ArmSession, LinkQuality]:
        return self.world.t, ArmSession.COMMANDING_ACTIVE, LinkQuality.EXCELLENT

    def _read(self) -> ArmState:
        q, v, tau = self.world.arm_state()
        return ArmState(
            self.world.t,
            q,
            v,
            tau,
            session=ArmSession.COMMANDING_ACTIVE,
            quality=LinkQuality.EXCELLENT,
        )

    def _close(self) -> None:
        if not self.world._closed:
            self.world.set_arm_command(self.world.arm_state()[0])


def _hold(points: list, t: float):
    """The last key point at or before ``t`` (None before the first)."""
    out = None
    for p in points:
        if p.t <= t + 1e-12:
            out = p
        else:
            break
    return out


class SimForceSensor(ForceSensor):
    """The wrench applied to the handle (sensor frame), from a script or the GUI keys.

    The same wrench is applied to the handle body in the simulation.  Gaussian noise of the
    scene's ``noise`` (force; torque ×0.01 m) is drawn from the world's seeded RNG.
    """

    def __init__(self, world: World, script: list[WrenchPoint], noise: float, rate: float) -> None:
        super().__init__("sim F/T sensor")
        self.world = world
        self.script = list(script)
        self.noise = float(noise)
        self.rate = float(rate)
        self.manual: np.ndarray | None = None  # set by the GUI keys
        if self.script:
            world.add_step_hook(self._apply)

    def now(self) -> float:
        return self.world.t

    def applied(self, t: float) -> np.ndarray:
        """The wrench applied at time ``t`` [N, N·m] (sensor frame)."""
        if self.manual is not None:
            return self.manual.copy()
        p = _hold(self.script, t)
        return np.zeros(6) if p is None else np.array(p.force + p.torque, dtype=float)

    def _apply(self, world: World) -> None:
        world.set_handle_wrench(self.applied(world.t))

    def set_manual(self, wrench: np.ndarray | None) -> None:
        """GUI: override the script with a wrench (None: back to the script)."""
        self.manual = None if wrench is None else np.asarray(wrench, dtype=float).reshape(6)
        # the world keeps its own copy (set_handle_wrench copies): no copy of ours on the way
        self.world.set_handle_wrench(
            self.manual if self.manual is not None else self.applied(self.world.t)
        )

    def _read(self) -> Wrench:
        t = math.floor(self.world.t * self.rate + 1e-9) / self.rate
        # (the base class's read subtracts the bias into a new array: no copy needed here)
        w = self.manual if self.manual is not None else self.applied(t)
        if self.noise > 0:
            w = w + self.world.rng.normal(0.0, 1.0, 6) * np.array(
                [self.noise] * 3 + [0.01 * self.noise] * 3
            )
        return Wrench(t, w[:3], w[3:])


class SimMaster(Master):
    """The hand-held master, from key points (linear interpolation; rotations by their
    roll-pitch-yaw) or from the GUI keyboard."""

    def __init__(self, world: World, script: list[MasterPoint], rate: float) -> None:
        super().__init__("sim master")
        self.world = world
        self.script = list(script)
        self.rate = float(rate)
        self.manual: MasterPoint | None = None

    def now(self) -> float:
        return self.world.t

    def sample_at(self, t: float) -> MasterPoint:
        """The interpolated key point at ``t``."""
        if self.manual is not None:
            return self.manual
        pts = self.script
        if not pts:
            return MasterPoint(t=t)
        if t <= pts[0].t:
            return pts[0]
        for a, b in itertools.pairwise(pts):
            if a.t <= t <= b.t:
                u = 0.0 if b.t == a.t else (t - a.t) / (b.t - a.t)

                def lerp(x: tuple, y: tuple, u: float = u) -> tuple:
                    return tuple(float(xi + u * (yi - xi)) for xi, yi in zip(x, y, strict=True))

                return MasterPoint(
                    t=t,
                    xyz=lerp(a.xyz, b.xyz),
                    rpy=lerp(a.rpy, b.rpy),
                    grip=a.grip + u * (b.grip - a.grip),
                )
        return pts[-1]

    def _read(self) -> MasterSample:
        t = math.floor(self.world.t * self.rate + 1e-9) / self.rate
        p = self.sample_at(t)
        T = np.eye(4)
        T[:3, :3] = rpy_matrix(p.rpy)
        T[:3, 3] = p.xyz
        return MasterSample(t, T, float(p.grip))


class SimPedals(Pedals):
    """The three pedals, from a script or the GUI keyboard."""

    def __init__(self, world: World, script: list[PedalPoint]) -> None:
        super().__init__("sim pedals")
        self.world = world
        self.script = list(script)
        self.manual: frozenset[Pedal] | None = None

    def now(self) -> float:
        return self.world.t

    def _read(self) -> PedalState:
        if self.manual is not None:
            return PedalState(self.world.t, self.manual)
        p = _hold(self.script, self.world.t)
        held = frozenset() if p is None else frozenset(Pedal(h) for h in p.held)
        return PedalState(self.world.t, held)


class SimCamera(Camera):
    """Tip camera frames: the newest frame streamed by the world, or one rendered on demand
    when none is newer than one frame period."""

    def __init__(self, world: World) -> None:
        cam = world.platform.snake.camera
        super().__init__("sim tip camera", cam.width, cam.height)
        self.world = world
        self.period = 1.0 / world.scene.camera.fps

    def now(self) -> float:
        return self.world.t

    def _read(self) -> CameraFrame:
        tc = self.world.tip_camera
        if tc.latest is None or self.world.t - tc.latest[0] >= self.period - 1e-12:
            tc.capture()
        t, rgb, depth = tc.latest  # type: ignore[misc]
        return CameraFrame(t, rgb, depth)


def _load_master_replay(path: str) -> list[MasterPoint]:
    from i2snake.config.schema import from_dict, load_yaml

    data = load_yaml(path)
    if not isinstance(data, list):
        from i2snake.errors import ConfigError

        raise ConfigError(path, "", "expected a list of master key points {t, xyz, rpy, grip}")
    return [from_dict(MasterPoint, d, source=path, key=f"[{i}]") for i, d in enumerate(data)]


def make_backends(world: World) -> BackendSet:
    """All sim devices of ``world`` as a :class:`BackendSet`."""
    d = world.scene.devices
    master_script = _load_master_replay(d.master.replay) if d.master.replay else d.master.script
    return BackendSet(
        snake=SimSnakeMotors(world, d.snake.command_rate),
        arm=SimArm(world, d.arm.command_rate),
        force_sensor=SimForceSensor(
            world, d.force_sensor.script, d.force_sensor.noise, d.force_sensor.rate
        ),
        master=SimMaster(world, master_script, d.master.rate),
        pedals=SimPedals(world, d.pedals.script),
        instruments=[
            SimInstrument(world, n, d.instruments.command_rate) for n in world.instrument_names
        ],
        camera=SimCamera(world),
    )
