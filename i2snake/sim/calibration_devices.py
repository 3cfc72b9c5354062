"""The simulator's side of ``i2snake calibrate``: the devices the procedures need, and the truth.

:func:`make_sim_rig` builds a :class:`~i2snake.calibration.procedures.CalibrationRig` on a
:class:`~i2snake.sim.world.World`.  The procedures only see public backend roles; what the
simulator knows (the scene's transmission, the hidden bias, registration and encoder offsets)
is reachable only through the rig's ``ground_truth_*`` callables, which the CLI calls after
the fit.

The world is built with the **phantom disabled**: the sweeps bend every section to about a
third of its range and would hit the lumen walls (contact forces would bias the fit, as a
bench calibration before insertion does not have them).  The snake base stays where the
scene's placement holds it (3 cm outside the mouth).

Devices (all on the world's clock):

* :class:`SimSectionActuators` — the 7 snake DOFs as joint-space set-points [rad] (what the
  calibration core sweeps), sent to the capstan motors through the same motor map the
  teleoperation runtime uses (``world.capstan_map``).  So the identified backlash ``b`` and
  gain ``g`` are those of the model ``θ = g·p(u) + c`` with ``u`` = the section angle the
  runtime *asks for*, and the compensation is applied around that map (see
  :func:`i2snake.calibration.compensation.load_motor_compensation`).  A seized motor can be
  injected (``jam``): it holds its angle whatever it is commanded.
* :class:`SimTipPoseSensor` — the EM sensor on the tip: the pose of the ``snake_tip`` link in
  the ``snake_base`` link frame, from the world's link frames, with seeded Gaussian noise.
* :class:`SimHomingMotors` — the capstan motors with encoders that read ``φ + offset`` (a
  hidden offset per motor) and a motor-side hard stop per motor (a homing fixture) at a known
  true angle; pushing into it stalls the motor and raises its current.
* :class:`SimBiasedForceSensor` — the sim F/T sensor with a hidden bias and sensor noise; the
  known loads are applied as the sim sensor's manual wrench (which the world applies to the
  handle).
* :class:`ScriptedHand` — the surgeon's hand for the master registration: it holds at the
  monitor origin, then moves along each monitor axis, seen by the tracker through a hidden
  ``T_monitor_tracker``.

Conventions (the core's units, ``i2snake.calibration.deadband``): ``b`` is the total play on
the input side [rad of commanded section angle], ``g`` the joint angle per commanded angle.
The sim's transmission has a play ``P`` [m of tendon at the capstan] (backlash + elongation)
and a compliance [m/N]; with the motor map ``φ = M(q)`` and capstan radius ``R_c`` the play
is ``P/R_c`` rad of motor angle, i.e. ``b_true = (∂q/∂φ)·P/R_c`` (= ``P / actuation_radius``
for a section, ``P / roll_pulley_radius`` for the roll, with the diagonal map).  The gain
relative to the map the runtime uses is 1 when the sim's map is that map; compliance acts
through the tendon tension ``T = τ_q/(R_c·∂φ/∂q)`` and in free space only gravity loads the
joints, so it shows as a configuration-dependent offset (captured by ``c``), not as a gain.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from i2snake.backends.base import ForceSensor, JointActuators, JointState, Wrench
from i2snake.calibration.ft import standard_loads
from i2snake.calibration.payload import sensor_rotation
from i2snake.calibration.procedures import CalibrationRig, TendonSweepConfig
from i2snake.calibration.registration import MONITOR_AXES
from i2snake.calibration.sensors import PoseSensor, TipMeasurement
from i2snake.config.scene import MasterPoint, Scene, load_scene
from i2snake.errors import NameNotFound
from i2snake.model.chain import rpy_matrix
from i2snake.model.snake import ACTUATED

#: The sim's sweep: the compliance loop (tendon tension ↔ joint servo torque, through the
#: 5 ms tension filter) settles in ~100 ms, so each stair dwells 10 commands, not the core's 5
#: (with 5 the unsettled joint made the backlash look ~10 % smaller).
FULL_SWEEP = TendonSweepConfig(dwell=10)
#: ``--sweep short`` (tests, CI): two amplitudes, coarser and faster stairs.
SHORT_SWEEP = TendonSweepConfig(
    amplitude_fractions=(0.15,), step=0.06, dwell=10, speed_fraction=0.9
)
#: Sim-only truths that are not scene parameters (the scene schema is the simulator's).
DEFAULT_TRUE_T_MONITOR_TRACKER_RPY_XYZ = ((0.35, -0.25, 2.1), (0.12, -0.30, 0.55))
DEFAULT_TRUE_FT_BIAS = (0.8, -0.5, 1.6, 0.012, -0.02, 0.007)  # [N, N·m]
DEFAULT_FT_NOISE = (0.03, 0.0005)  # σ force [N], torque [N·m]
DEFAULT_TIP_NOISE = (1.0e-4, 1.0e-3)  # σ position [m], rotation [rad] (EM sensor, averaged)
DEFAULT_TRACKER_NOISE = 2.0e-4  # σ of the master's tracked position [m]
HOMING_STOP = 0.12  # |true hard-stop angle| of each motor [rad]
HOMING_OFFSET_RANGE = 0.05  # hidden encoder offsets drawn in ±this [rad]
STALL_CURRENT_PER_RAD = 5000.0  # [A/rad] pressing into the stop
HOMING_THRESHOLD = 50.0  # [A]: above the gravity load current of the sections (≈ 21 A)


def calibration_scene(scene: Scene | str | Path = "ent") -> Scene:
    """``scene`` with the phantom disabled (the calibration sweeps would hit its walls)."""
    sc = scene if isinstance(scene, Scene) else load_scene(scene)
    return dataclasses.replace(sc, phantom=dataclasses.replace(sc.phantom, enabled=False))


def _ticks(world, period: float) -> int:
    return max(1, round(period * world.rate))


class SimSectionActuators(JointActuators):
    """The 7 snake DOFs as section-angle set-points [rad], driven through the motor map.

    Args:
        world: The world.
        motors: The world's snake motor device.
        jam: DOF names whose motor is seized (holds its angle whatever it is commanded).
    """

    def __init__(self, world, motors: JointActuators, jam: Sequence[str] = ()) -> None:
        sm = world.snake_model
        super().__init__(
            "sim snake (section angles)",
            ACTUATED,
            sm.lower,
            sm.upper,
            sm.velocity_limit,
            motors.command_period,
        )
        self.device_id = str(getattr(motors, "device_id", None) or motors.name)
        self.world, self.motors, self.map = world, motors, world.capstan_map
        for n in jam:
            if n not in ACTUATED:
                raise NameNotFound("DOF", n, ACTUATED)
        self._jam = np.array([n in jam for n in ACTUATED])
        self._jam_phi = world.motor_position

    def now(self) -> float:
        return self.world.t

    def reset_command_history(self) -> None:
        super().reset_command_history()
        self.motors.reset_command_history()

    def _command(self, position: np.ndarray) -> None:
        phi = self.map.motors_from_sections(position)
        phi = np.where(self._jam, self._jam_phi, phi)
        self.motors.command(np.clip(phi, self.motors.lower, self.motors.upper))

    def _read(self) -> JointState:
        s = self.motors.read()
        q = self.map.sections_from_motors(s.position)
        h = 1e-6
        k = (self.map.motors_from_sections(q + h) - self.map.motors_from_sections(q - h)) / (2 * h)
        return JointState(s.t, q, s.velocity / k, s.effort)


class SimTipPoseSensor(PoseSensor):
    """The tip EM sensor: ``T_base_tip`` of the world's ``snake_tip`` in ``snake_base``."""

    def __init__(self, world, noise: tuple[float, float] = DEFAULT_TIP_NOISE) -> None:
        super().__init__("sim tip EM sensor")
        self.world = world
        self.noise = (float(noise[0]), float(noise[1]))

    def now(self) -> float:
        return self.world.t

    def _read(self) -> TipMeasurement:
        w = self.world
        T = np.linalg.inv(w.link_frame("snake_base").T) @ w.link_frame("snake_tip").T
        sp, sr = self.noise
        if sp > 0 or sr > 0:
            n = w.rng.normal(0.0, 1.0, 6)
            T = T.copy()
            T[:3, 3] += sp * n[:3]
            T[:3, :3] = T[:3, :3] @ _rotvec(sr * n[3:])
        return TipMeasurement(w.t, T)


def _rotvec(v: np.ndarray) -> np.ndarray:
    th = float(np.linalg.norm(v))
    if th < 1e-15:
        return np.eye(3)
    k = v / th
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(th) * K + (1 - math.cos(th)) * K @ K


class SimHomingMotors(JointActuators):
    """The capstan motors as the homing sees them: offset encoders and hard stops.

    The encoder reads ``φ_true + offset``; commands are in the encoder's frame.  Each motor
    has a hard stop at ``stops[i]`` (true angle; its sign is the side): the motor cannot pass
    it, and the current rises by :data:`STALL_CURRENT_PER_RAD` per radian commanded past it.
    """

    def __init__(
        self, world, motors: JointActuators, offsets: np.ndarray, stops: np.ndarray
    ) -> None:
        super().__init__(
            "sim snake motors (homing)",
            motors.joint_names,
            motors.lower + offsets,
            motors.upper + offsets,
            motors.velocity_limit,
            motors.command_period,
        )
        self.device_id = str(getattr(motors, "device_id", None) or motors.name)
        self.world, self.motors = world, motors
        self.ground_truth_offsets = np.asarray(offsets, dtype=float).copy()
        self.stops = np.asarray(stops, dtype=float).copy()
        self._press = np.zeros(self.dof)

    def now(self) -> float:
        return self.world.t

    def reset_command_history(self) -> None:
        super().reset_command_history()
        self.motors.reset_command_history()

    def _command(self, position: np.ndarray) -> None:
        phi = position - self.ground_truth_offsets
        side = np.sign(self.stops)
        self._press = np.maximum(0.0, (phi - self.stops) * side)
        phi = np.where(self._press > 0, self.stops, phi)
        self.motors.command(np.clip(phi, self.motors.lower, self.motors.upper))

    def _read(self) -> JointState:
        s = self.motors.read()
        cur = s.effort + STALL_CURRENT_PER_RAD * self._press * np.sign(self.stops)
        return JointState(s.t, s.position + self.ground_truth_offsets, s.velocity, cur)


class SimBiasedForceSensor(ForceSensor):
    """The sim F/T sensor with a hidden bias and sensor noise (raw reading = load + bias)."""

    def __init__(self, world, inner, bias: Sequence[float], noise: tuple[float, float]) -> None:
        super().__init__("sim F/T sensor")
        self.device_id = str(getattr(inner, "device_id", None) or inner.name)
        self.world, self.inner = world, inner
        self.ground_truth_bias = np.asarray(bias, dtype=float).reshape(6).copy()
        self.noise_std = np.array([noise[0]] * 3 + [noise[1]] * 3, dtype=float)

    def now(self) -> float:
        return self.world.t

    def apply_load(self, wrench: np.ndarray | None) -> None:
        """Put a known wrench on the handle (``None``: remove it)."""
        self.inner.set_manual(None if wrench is None else np.asarray(wrench, dtype=float))

    def _read(self) -> Wrench:
        w = self.inner.read()  # the inner sensor has no bias: the applied load
        v = w.vector + self.ground_truth_bias + self.noise_std * self.world.rng.normal(0, 1, 6)
        return Wrench(w.t, v[:3], v[3:])


class ScriptedHand:
    """The surgeon's hand during ``calibrate master``: guided motions along the monitor axes.

    ``guide("origin")`` holds the master at the monitor origin; ``guide("+x")`` etc. start a
    straight stroke of ``length`` along that monitor axis over ``duration`` seconds, then hold.
    The tracker sees the hand through the hidden ``ground_truth_T_monitor_tracker``.
    """

    def __init__(
        self,
        world,
        master,
        T_monitor_tracker: np.ndarray,
        *,
        length: float = 0.10,
        duration: float = 1.2,
        noise: float = DEFAULT_TRACKER_NOISE,
    ) -> None:
        self.world, self.master = world, master
        self.ground_truth_T_monitor_tracker = np.asarray(T_monitor_tracker, dtype=float).copy()
        self.length, self.duration, self.noise = float(length), float(duration), float(noise)
        self._axis = np.zeros(3)
        self._t0 = world.t
        world.add_step_hook(self._move)
        self._move(world)

    def __call__(self, step: str) -> None:
        self._axis = np.zeros(3) if step == "origin" else MONITOR_AXES[step].copy()
        self._t0 = self.world.t
        self._move(self.world)

    def _move(self, world) -> None:
        s = min(1.0, max(0.0, (world.t - self._t0) / self.duration))
        s = 0.5 - 0.5 * math.cos(math.pi * s)  # smooth start and stop
        p_monitor = self.length * s * self._axis
        T = np.linalg.inv(self.ground_truth_T_monitor_tracker)
        p = T[:3, :3] @ p_monitor + T[:3, 3] + self.noise * world.rng.normal(0.0, 1.0, 3)
        self.master.manual = MasterPoint(t=world.t, xyz=tuple(float(x) for x in p))


def true_tendons(world, section: SimSectionActuators) -> dict[str, tuple[float, float]]:
    """The scene's transmission in the calibration core's units: DOF → (b [rad], g).

    ``b = (∂q/∂φ)·P/R_c`` with the play ``P`` = backlash + elongation [m] at the capstan,
    ``R_c`` the capstan radius and ``∂q/∂φ`` of the sim's true motor map at the straight
    snake; ``g`` = the true map's ``∂q/∂φ`` over the one the runtime uses (``section.map``).
    The tendons' stretch under load (the scene's compliance) is not in them: it is no
    deadband, and a fit takes it as more play and less gain (``calibrate tendons --help``).
    """
    tr = world.transmission
    play_motor = np.asarray(tr.ground_truth_play, dtype=float) / tr.capstan_radius
    h = 1e-6
    q0 = np.zeros(7)

    def dq_dphi(m) -> np.ndarray:
        phi0 = m.motors_from_sections(q0)
        out = np.empty(7)
        for i in range(7):
            d = np.zeros(7)
            d[i] = h
            out[i] = (m.sections_from_motors(phi0 + d)[i] - m.sections_from_motors(phi0 - d)[i]) / (
                2 * h
            )
        return out

    true_map = dq_dphi(tr.cmap)
    used = dq_dphi(section.map)
    return {
        n: (float(true_map[i] * play_motor[i]), float(true_map[i] / used[i]))
        for i, n in enumerate(ACTUATED)
    }


def make_sim_rig(
    scene: Scene | str | Path = "ent",
    command: str = "tendons",
    *,
    sweep: str = "full",
    jam: Sequence[str] = (),
    seed: int | None = None,
) -> CalibrationRig:
    """A :class:`CalibrationRig` on a new headless world of ``scene`` (phantom disabled).

    Args:
        scene: Scene name, path or :class:`Scene`.
        command: ``tendons``, ``ft``, ``master``, ``home`` or ``payload`` (which snake device
            to present: section angles for the sweep, offset encoders with hard stops for
            homing; for ``payload`` the arm and the biased F/T sensor).
        sweep: ``full`` (the core's default sweep) or ``short`` (:data:`SHORT_SWEEP`).
        jam: DOFs whose motor is seized (fault injection for the tendon sweep).
        seed: Overrides the scene's seed (all sim noise and hidden values derive from it).
    """
    from i2snake.sim.world import World

    world = World(calibration_scene(scene), seed=seed)
    try:
        dev = world.backends()
        rng = np.random.default_rng(world.seed + 7)
        snake_ticks = _ticks(world, dev.snake.command_period)

        def advance_snake() -> None:
            world.step(snake_ticks)

        rig = CalibrationRig(close=world.close, advance=advance_snake)
        rig.snake_model = world.snake_model
        if command == "home":
            offsets = rng.uniform(-HOMING_OFFSET_RANGE, HOMING_OFFSET_RANGE, 7)
            stops = np.array([HOMING_STOP if i % 2 == 0 else -HOMING_STOP for i in range(7)])
            motors = SimHomingMotors(world, dev.snake, offsets, stops)
            rig.snake = motors
            rig.homing_stops = {n: float(s) for n, s in zip(motors.joint_names, stops, strict=True)}
            rig.homing_threshold = HOMING_THRESHOLD
            rig.ground_truth_homing_offsets = lambda: dict(
                zip(motors.joint_names, motors.ground_truth_offsets.tolist(), strict=True)
            )
        else:
            section = SimSectionActuators(world, dev.snake, jam)
            rig.snake = section
            rig.pose_sensor = SimTipPoseSensor(world)
            rig.tendon_config = SHORT_SWEEP if sweep == "short" else FULL_SWEEP
            rig.ground_truth_tendons = lambda: true_tendons(world, section)
            rig.ground_truth_stretch = lambda: dict(
                zip(ACTUATED, world.transmission.ground_truth_compliance.tolist(), strict=True)
            )
        if command == "ft":
            ft = SimBiasedForceSensor(
                world, dev.force_sensor, DEFAULT_TRUE_FT_BIAS, DEFAULT_FT_NOISE
            )
            rig.force_sensor = ft
            rig.apply_load = ft.apply_load
            rig.known_loads = standard_loads()
            rig.advance = lambda: world.step(1)  # one F/T sample per physics step (1 kHz)
            rig.ground_truth_ft_bias = lambda: ft.ground_truth_bias.copy()
        if command == "payload":  # the platform's mount.payload hangs on the sensor
            ft = SimBiasedForceSensor(
                world, dev.force_sensor, DEFAULT_TRUE_FT_BIAS, DEFAULT_FT_NOISE
            )
            rig.force_sensor = ft
            rig.arm = dev.arm
            rig.sensor_rotation = sensor_rotation(world.platform, world.scene.placement)
            rig.gravity = tuple(world.scene.physics.gravity)
            arm_ticks = _ticks(world, dev.arm.command_period)
            rig.advance = lambda: world.step(arm_ticks)
            pl = world.platform.mount.payload
            rig.ground_truth_payload = lambda: (float(pl.mass), np.array(pl.com, dtype=float))
            rig.ground_truth_ft_bias = lambda: ft.ground_truth_bias.copy()
        if command == "master":
            rpy, xyz = DEFAULT_TRUE_T_MONITOR_TRACKER_RPY_XYZ
            T = np.eye(4)
            T[:3, :3], T[:3, 3] = rpy_matrix(rpy), xyz
            hand = ScriptedHand(world, dev.master, T)
            rig.master = dev.master
            rig.guide = hand
            m_ticks = _ticks(world, 1.0 / dev.master.rate)
            rig.advance = lambda: world.step(m_ticks)
            rig.ground_truth_T_monitor_tracker = lambda: hand.ground_truth_T_monitor_tracker.copy()
        return rig
    except BaseException:
        world.close()
        raise
