"""Simulated devices behind the same backend base classes as the real drivers.

Every class here implements only the private hooks of :mod:`i2snake.backends.base`; the
shared checks (shape, NaN, limits, speed, staleness, closed) are the base classes' own, so a
controller cannot tell these from the real devices.  Their clock is the world's sim time.

* :class:`SimSnakeMotors` — the 7 capstan motors [rad], currents [A] (the joints move
  through the simulated tendons: backlash, elongation, compliance).
* :class:`SimInstrument` — one instrument's 5 hinges + grasper [rad], torques [N·m].
* :class:`SimArm` — the iiwa at 1 kHz, measured positions and torques; the session is
  ``COMMANDING_ACTIVE`` with quality ``EXCELLENT``.
* :class:`SimForceSensor` — the wrench applied to the handle (scripted, or keys in the GUI),
  sampled at the scene's F/T rate (8 kHz) inside each physics step.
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
    Wrench,
    WrenchBlock,
)
from i2snake.calibration.files import SIM_MASTER_NAME
from i2snake.calibration.payload import gravity_wrench
from i2snake.config.scene import MasterPoint, PedalPoint, WrenchPoint
from i2snake.model.chain import rpy_matrix
from i2snake.model.iiwa import ARM_JOINTS
from i2snake.model.snake import ACTUATED
from i2snake.sim._ft import make_samples, sample_keys
from i2snake.sim.assembly import INSTRUMENT_JOINTS

if TYPE_CHECKING:
    from i2snake.sim.world import World
    from i2snake.teleop.scripts import WrenchScript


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
    """The iiwa, position-controlled at 1 kHz with KUKA's velocity limits.

    Like the robot's controller with collision detection in its safety configuration, it
    stops when the external torque at a joint (:meth:`World.arm_external_torque`: the hand on
    the handle and every contact of the platform) exceeds the platform's
    ``arm.collision_torque``: it holds where it is, leaves ``COMMANDING_ACTIVE``, and refuses
    every later command with the reason (the robot needs its operator to acknowledge the
    stop; the simulated one stays stopped for the rest of the run).
    """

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
        limit = a.collision_torque
        self._collision = None if limit is None else np.array(limit, dtype=float)
        self.stopped = ""  #: why the controller stopped the arm ("" while it commands)
        self._external = np.zeros(7)
        self._external_t = -1.0
        if self._collision is not None:  # the controller watches every step, commanded or not
            world.add_step_hook(self._watch)

    def now(self) -> float:
        return self.world.t

    def _watch(self, world: World) -> None:
        """Before each physics step: the last step's contacts (what its servo just bore)."""
        if not self.stopped:
            self.external_torque()

    def external_torque(self) -> np.ndarray:
        """The external torque at the joints now [N·m] (computed once per physics step; with
        the collision stop on, by the world's step hook, outside the caller's time)."""
        if self._external_t != self.world.t:
            self._external, link = self.world.arm_external_torque()
            self._external_t = self.world.t
            self._check_collision(link)
        return self._external

    def _check_collision(self, link: str) -> None:
        if self._collision is None or self.stopped:
            return
        over = np.abs(self._external) - self._collision
        if not (over > 0.0).any():
            return
        i = int(np.argmax(over))
        self.stopped = (
            f"{self.name}: collision stop: external torque {self._external[i]:.1f} N·m at "
            f"{ARM_JOINTS[i]}, beyond arm.collision_torque {self._collision[i]:g} N·m"
            + (f" (largest contact on {link})" if link else " (the hand on the handle)")
        )
        self.world.set_arm_command(self.world.arm_state()[0])  # it holds where it is

    def command(self, position: np.ndarray) -> None:
        if self.stopped:
            raise DeviceFault(self.stopped)
        super().command(position)

    def _command(self, position: np.ndarray) -> None:
        self.world.set_arm_command(position)

    def _session(self) -> ArmSession:
        return ArmSession.MONITORING_READY if self.stopped else ArmSession.COMMANDING_ACTIVE

    def _link_state(self) -> tuple[float, ArmSession, LinkQuality]:
        return self.world.t, self._session(), LinkQuality.EXCELLENT

    def _read(self) -> ArmState:
        q, v, tau = self.world.arm_state()
        ext = self.external_torque().copy()
        return ArmState(
            self.world.t,
            q,
            v,
            tau,
            session=self._session(),
            quality=LinkQuality.EXCELLENT,
            external_torque=ext,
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


#: samples the simulated F/T sensor keeps between block reads (128 ms at 8 kHz); older ones
#: are dropped (and counted) as a driver's queue would drop them
SIM_FT_QUEUE = 1024
_NO_NOISE = np.zeros((0, 6))


class SimForceSensor(ForceSensor):
    """The wrench applied to the handle (sensor frame), from a script or the GUI keys.

    The platform's ``mount.payload`` (what hangs on the sensor) weighs on every sample, at
    the sensor's true orientation when the samples are made (none by default).

    The sensor samples at ``rate`` (the scene's 8 kHz): the samples of a physics step are at
    the sub-step times ``k/rate`` inside it, each the applied wrench at its own time — the
    GUI's manual wrench if one is set, else a wrench CSV's key points (:meth:`set_source`,
    interpolated), else the scene's key points (held) — plus Gaussian noise of the scene's
    ``noise`` (force; torque ×0.01 m) from the world's seeded RNG.  :meth:`read` is the newest
    sample; :meth:`read_block` every sample since the previous block read (up to
    :data:`SIM_FT_QUEUE`).  Samples are made when a read asks for them, for every sub-step
    time since the last one made, so they are the same whenever and however often the sensor
    is read (a manual change first makes the samples up to now with the old wrench).  The
    handle body gets the applied wrench at the start of each step.
    """

    def __init__(self, world: World, script: list[WrenchPoint], noise: float, rate: float) -> None:
        super().__init__("sim F/T sensor")
        self.world = world
        self.script = list(script)
        self.noise = float(noise)
        self.rate = float(rate)
        self.manual: np.ndarray | None = None  # set by the GUI keys
        self._keys = (
            np.array([p.t for p in self.script], dtype=float),
            np.array([p.force + p.torque for p in self.script], dtype=float).reshape(-1, 6),
            False,  # held
        )
        self._noise_scale = np.array([self.noise] * 3 + [0.01 * self.noise] * 3)
        # what hangs on the sensor weighs on every sample (the platform's mount.payload)
        payload = world.platform.mount.payload
        self._mass, self._com = float(payload.mass), np.array(payload.com, dtype=float)
        self._gravity = np.array(world.scene.physics.gravity, dtype=float)
        # the samples made: the newest up to 2 × SIM_FT_QUEUE in a buffer (the newest queue's
        # worth moved to its front when it fills), how many the next block read returns, and
        # how many it reports as dropped
        self._next_k = self._index(world.t)  # sample index k (time k/rate) to make next
        self._buf_t = np.empty(2 * SIM_FT_QUEUE)
        self._buf_w = np.empty((2 * SIM_FT_QUEUE, 6))
        self._end = 0
        self._pending = 0
        self._dropped = 0
        self._hooked = False
        if self.script:
            self._hook()
        # load the compiled sampling now, not in a control tick (numba's cache: a few ms)
        key_t, key_w, _ = self._keys
        make_samples(0, 1.0, False, np.zeros(6), key_t, key_w, False, _NO_NOISE, *self._warm)

    _warm = (np.empty(1), np.empty((1, 6)))

    def now(self) -> float:
        return self.world.t

    def _index(self, t: float) -> int:
        """Index of the newest sample at or before ``t`` [s]."""
        return math.floor(t * self.rate + 1e-9)

    def _hook(self) -> None:
        if not self._hooked:
            self.world.add_step_hook(self._apply)
            self._hooked = True

    def applied(self, t: float) -> np.ndarray:
        """The wrench applied at time ``t`` [N, N·m] (sensor frame)."""
        if self.manual is not None:
            return self.manual.copy()
        out = np.empty((1, 6))
        key_t, key_w, interpolate = self._keys
        sample_keys(np.array([float(t)]), key_t, key_w, interpolate, out)
        return out[0]

    def _apply(self, world: World) -> None:
        world.set_handle_wrench(self.applied(world.t))

    def set_manual(self, wrench: np.ndarray | None) -> None:
        """GUI: override the script with a wrench (None: back to the script)."""
        self._make()  # the samples up to now carry the wrench they were taken under
        self.manual = None if wrench is None else np.array(wrench, dtype=float).reshape(6)
        # the world keeps its own copy (set_handle_wrench copies): no copy of ours on the way
        self.world.set_handle_wrench(
            self.manual if self.manual is not None else self.applied(self.world.t)
        )

    def set_source(self, script: WrenchScript | None) -> None:
        """Apply a wrench CSV's key points (``script.t`` [s], ``script.wrench`` n×6 [N, N·m];
        linear between them, held outside, as :meth:`WrenchScript.at`) instead of the scene's
        (None: back to them); each sample takes its value at its own time."""
        self._make()
        if script is None:
            p = self.script
            self._keys = (
                np.array([q.t for q in p], dtype=float),
                np.array([q.force + q.torque for q in p], dtype=float).reshape(-1, 6),
                False,
            )
            return
        # (contiguous copies: one compiled signature for every source)
        t = np.ascontiguousarray(script.t, dtype=float).reshape(-1)
        w = np.ascontiguousarray(script.wrench, dtype=float).reshape(t.shape[0], 6)
        self._keys = (t, w, True)
        self._hook()

    def _make(self) -> None:
        """Make the samples at every sub-step time up to the world's time."""
        n = self._index(self.world.t) - self._next_k + 1
        if n <= 0:
            return
        Q = SIM_FT_QUEUE
        if n > Q:  # (not read for a while) only the newest fit; the rest were never kept
            self._dropped += n - Q
            self._next_k += n - Q
            n = Q
        if self._end + n > 2 * Q:  # keep the newest queue's worth, at the front
            keep = min(self._end, Q)
            self._buf_t[:keep] = self._buf_t[self._end - keep : self._end]
            self._buf_w[:keep] = self._buf_w[self._end - keep : self._end]
            self._end = keep
        e = self._end
        noise = _NO_NOISE
        if self.noise > 0:
            noise = self.world.rng.normal(0.0, 1.0, (n, 6)) * self._noise_scale
        manual = self.manual
        key_t, key_w, interpolate = self._keys
        make_samples(
            self._next_k,
            self.rate,
            manual is not None,
            manual if manual is not None else self._noise_scale,
            key_t,
            key_w,
            interpolate,
            noise,
            self._buf_t[e : e + n],
            self._buf_w[e : e + n],
        )
        if self._mass > 0.0:  # the payload's weight at the sensor's orientation now
            R = self.world.ground_truth_T_world("ft_sensor")[:3, :3]
            self._buf_w[e : e + n] += gravity_wrench(R, self._mass, self._com, self._gravity)
        self._end = e + n
        self._next_k += n
        over = self._pending + n - Q
        if over > 0:
            self._dropped += over
        self._pending = min(self._pending + n, Q)

    def _read(self) -> Wrench:
        self._make()
        w = self._buf_w[self._end - 1].copy()
        # (the base class's read subtracts the bias into a new array)
        return Wrench(float(self._buf_t[self._end - 1]), w[:3], w[3:])

    def _read_block(self, max_samples: int) -> WrenchBlock:
        self._make()
        n = min(self._pending, max_samples)
        a, b = self._end - n, self._end
        dropped = self._dropped + self._pending - n
        self._pending = self._dropped = 0
        return WrenchBlock(  # (copies: the buffer is reused)
            self._buf_t[a:b].copy(), self._buf_w[a:b].copy(), np.zeros(n, bool), dropped=dropped
        )


class SimMaster(Master):
    """The hand-held master, from key points (linear interpolation; rotations by their
    roll-pitch-yaw) or from the GUI keyboard."""

    def __init__(self, world: World, script: list[MasterPoint], rate: float) -> None:
        super().__init__(SIM_MASTER_NAME)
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
