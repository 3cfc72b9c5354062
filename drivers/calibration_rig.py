"""The real drivers' side of ``i2snake calibrate --backend real`` (with or without ``--emulate``).

:func:`make_real_rig` builds a :class:`~i2snake.calibration.procedures.CalibrationRig` of the
*real* drivers — the snake's EPOS2 group (CANopen), the tip EM sensor and the master from PLUS
Server (OpenIGTLink), the ATI Net F/T (RDT over UDP) or, with ``force_sensor.kind: daq``, the
paper's ATI transducer on an NI DAQ (NI-DAQmx) — so the calibration procedures run on
hardware exactly as they run in the simulator.  Only the devices the command needs are opened.

Without ``emulate`` the drivers reach the addresses of ``hardware.yaml``; a device that does not
answer is a one-line :class:`~i2snake.errors.I2SnakeError` naming it and its address, within
the drivers' start-up timeouts (≈ 2 s), before anything moves.

With ``emulate`` every device is an emulator on this machine (python-can ``virtual`` bus,
127.0.0.1) holding a **hidden ground truth**, reachable only through the rig's
``ground_truth_*`` callables (the CLI reads them after the fit):

* ``tendons`` — the EPOS2 emulator's motor positions drive a simulated snake:
  :class:`~i2snake.sim.transmission.TendonTransmission` with the scene's play (backlash +
  elongation) and a hidden per-DOF gain in its motor → section map, then the snake model's
  forward kinematics; the tip pose (with EM-sensor noise) is streamed as the PLUS TRANSFORM
  ``tip_sensor.device`` in mm (:class:`EmulatedSnakeTip`).
* ``home`` — hidden encoder offsets (the drives' zero at power-on is not the straight snake)
  and a mechanical stop per motor at ``homing_direction · snake.homing_offset``; the emulated
  drive's current rises when it is pressed into the stop.
* ``ft`` — a hidden bias loaded on the Net F/T emulator (or the NI DAQ's,
  :class:`~i2snake.drivers.ati.daq_emulator.DaqVoltageEmulator`, its noise as gauge volts),
  with sensor noise.
* ``payload`` — the ``ft`` emulator with a hidden payload (:data:`EMULATED_PAYLOAD`) whose
  weight it reads at the pose of a KUKA controller emulator, through which the wrist turns.
* ``master`` — a hidden tracker → monitor transform; the emulator performs the guided motions
  (:class:`EmulatedHand`) when the procedure asks for them.

Units: the EPOS2 positions are section angles (``counts_per_rad`` holds the capstan ratio, see
:mod:`i2snake.runtime.emulated_session`), so the sweep commands the drives directly.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import threading
import time
import uuid
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
from i2snake.drivers.connect import can_where as _can_where
from i2snake.drivers.connect import one_line as _one_line
from i2snake.drivers.connect import open_device as _open

from i2snake.calibration.procedures import CalibrationRig, PayloadConfig, TendonSweepConfig
from i2snake.config.hardware import CanBus, Hardware, load_hardware
from i2snake.errors import I2SnakeError, InvalidInput
from i2snake.resources import synthetic_ft_calibration

log = logging.getLogger(__name__)

#: The sweep on the drives: the emulated/real motor settles in a few ms and the tip stream is
#: ≥ 100 Hz, so 5 commands per stair (50 ms at 100 Hz) settle, as the core's default assumes.
REAL_FULL_SWEEP = TendonSweepConfig(dwell=5)
#: ``--sweep short`` (tests, CI): one amplitude, coarse and fast stairs.
REAL_SHORT_SWEEP = TendonSweepConfig(
    amplitude_fractions=(0.15,), step=0.06, dwell=4, speed_fraction=0.9
)
#: Emulation only: hidden gains (joint angle per commanded angle) drawn in this range.
EMULATED_GAIN_RANGE = (0.90, 0.98)
#: Emulation only: hidden encoder offsets drawn in ±this [rad].
EMULATED_HOMING_OFFSET_RANGE = 0.05
#: Emulation only: the tip EM sensor's noise, σ position [m], rotation [rad] (as the sim's).
EMULATED_TIP_NOISE = (1.0e-4, 1.0e-3)
EMULATED_TIP_RATE = 200.0  #: [Hz] PLUS streams the tip at this rate in emulation
EMULATED_FT_NOISE = 0.03  #: σ of the force noise [N] (torque: a tenth, N·m)
EMULATED_FT_BIAS = (0.8, -0.5, 1.6, 0.012, -0.02, 0.007)  #: [N, N·m]
#: Emulation only: the payload on the sensor, (mass [kg], centre of mass [m], sensor frame)
EMULATED_PAYLOAD = (1.3, (0.005, -0.002, 0.085))
#: Emulation only: hidden T_monitor_tracker as (rpy, xyz) [rad, m].
EMULATED_T_MONITOR_TRACKER = ((0.35, -0.25, 2.1), (0.12, -0.30, 0.55))
EMULATED_TRACKER_NOISE = 2.0e-4  #: σ of the master's tracked position [m]
#: Emulation: heartbeat consumer and staleness times × this (one Python process runs every
#: emulator and driver; see :func:`i2snake.drivers.emulated.start_emulated_platform`).  At 4
#: a quiet full test run failed `calibrate payload --emulate` on one stall of the process:
#: "ft_sensor: newest data is 40.6 ms old (limit 40.0 ms)"; the emulated teleoperation
#: tests run at 8 for the same reason.
TIMING_MARGIN = 8.0
FT_TICK = 0.001  #: [s] one Net F/T record per read
MASTER_TICK = 0.01  #: [s] PLUS streams at 100 Hz
#: Homing: which way ``snake.homing_method`` runs into the stop (EPOS2 −3: positive, −4: negative).
HOMING_DIRECTION = {-3: 1.0, -4: -1.0}


def _rpy_T(rpy: tuple[float, ...], xyz: tuple[float, ...]) -> np.ndarray:
    from i2snake.model.chain import rpy_matrix

    T = np.eye(4)
    T[:3, :3], T[:3, 3] = rpy_matrix(rpy), xyz
    return T


class EmulatedSnakeTip:
    """The hidden snake behind the emulated EPOS2 drives, seen by the tip EM sensor.

    Each call reads the emulated motors, advances a
    :class:`~i2snake.sim.transmission.TendonTransmission` (the scene's play, and a motor →
    section map ``q = g ⊙ φ / k`` with the hidden gains ``g`` and the drives' capstan ratios
    ``k``) and returns the tip pose in the snake base frame from the snake model's forward
    kinematics, with seeded EM-sensor noise.  Called from the OpenIGTLink emulator's thread.

    In the calibration core's units (commanded section angle ``u``):
    backlash ``b = P / (R_c · k)`` (play ``P`` [m] at the capstan of radius ``R_c``), gain ``g``.
    The sections carry no load here, so the tendons do not stretch (the scene's compliance
    has no tension to act on): the play and the gains are the whole truth.
    """

    def __init__(
        self,
        emulator: Any,
        group: Any,
        platform: Any,
        transmission: Any,
        gains: np.ndarray,
        rng: np.random.Generator,
        noise: tuple[float, float] = EMULATED_TIP_NOISE,
    ) -> None:
        from i2snake.drivers.epos2.codec import AxisScale

        from i2snake.model.snake import SnakeModel
        from i2snake.sim.transmission import CapstanMap, TendonTransmission

        self.emulator, self.rng, self.noise = emulator, rng, noise
        self.ids = [a.node_id for a in group.axes]
        self.names = [a.name for a in group.axes]
        self.scales = [AxisScale.of(a) for a in group.axes]
        self.k = np.array([a.transmission for a in group.axes], dtype=float)
        g = np.asarray(gains, dtype=float).reshape(7).copy()
        k = self.k
        true_map = CapstanMap(
            lambda q: np.asarray(q, dtype=float) * k / g,
            lambda phi: np.asarray(phi, dtype=float) * g / k,
            lambda phi: np.diag(g / k),
        )
        self.capstan_radius = platform.snake.tendons.capstan_radius
        self._gains = g
        self._trans = TendonTransmission(platform.snake, transmission, true_map, self._phi())
        self._model = SnakeModel(platform.snake)  # its own pinocchio data: another thread
        self._lock = threading.Lock()

    def _phi(self) -> np.ndarray:
        q = [s.to_rad(self.emulator.drive(n).x) for n, s in zip(self.ids, self.scales, strict=True)]
        return self.k * np.array(q)

    def __call__(self) -> np.ndarray:
        with self._lock:
            q = self._trans.update(self._phi(), None, 0.0)
            T = self._model.frame_pose(q, "tip").copy()
            n = self.rng.normal(0.0, 1.0, 6)
        T[:3, 3] += self.noise[0] * n[:3]
        T[:3, :3] = T[:3, :3] @ pin.exp3(self.noise[1] * n[3:])
        return T

    def ground_truth(self) -> dict[str, tuple[float, float]]:
        """DOF → (backlash [rad of commanded angle], gain)."""
        b = self._trans.ground_truth_play / (self.capstan_radius * self.k)
        return {
            n: (float(bi), float(gi)) for n, bi, gi in zip(self.names, b, self._gains, strict=True)
        }


class EmulatedHand:
    """The surgeon's hand in emulation: ``guide(step)`` starts the guided motion ``step``.

    ``"origin"`` holds the master at the monitor origin; ``"+x"`` etc. a straight stroke of
    ``length`` along that monitor axis over ``duration`` seconds of wall time, then a hold.
    :meth:`pose` (the OpenIGTLink emulator's source) gives the tracked pose through the hidden
    ``T_monitor_tracker``.
    """

    def __init__(
        self,
        T_monitor_tracker: np.ndarray,
        rng: np.random.Generator,
        *,
        length: float = 0.10,
        duration: float = 1.2,
        noise: float = EMULATED_TRACKER_NOISE,
        settle: float = 0.1,
    ) -> None:
        self.settle = float(settle)
        self.ground_truth_T_monitor_tracker = np.asarray(T_monitor_tracker, dtype=float).copy()
        self.rng, self.length, self.duration, self.noise = rng, length, duration, noise
        self._motion = (np.zeros(3), time.monotonic())
        self._lock = threading.Lock()

    def __call__(self, step: str) -> None:
        from i2snake.calibration.registration import MONITOR_AXES

        axis = np.zeros(3) if step == "origin" else np.asarray(MONITOR_AXES[step], dtype=float)
        # back at the start point, held while the surgeon presses the key (the prompt): the
        # tracker stream shows the start before the stroke (else its first samples would
        # still be the previous stroke's end, ~10 cm off this one's line)
        self._motion = (np.zeros(3), time.monotonic())
        time.sleep(self.settle)
        self._motion = (axis, time.monotonic())

    def pose(self) -> tuple[np.ndarray, float]:
        axis, t0 = self._motion
        s = min(1.0, max(0.0, (time.monotonic() - t0) / self.duration))
        s = 0.5 - 0.5 * math.cos(math.pi * s)
        T_tracker_monitor = np.linalg.inv(self.ground_truth_T_monitor_tracker)
        with self._lock:
            n = self.rng.normal(0.0, 1.0, 3)
        T = T_tracker_monitor.copy()  # the hand held square to the monitor
        T[:3, 3] = T_tracker_monitor[:3, :3] @ (self.length * s * axis) + T_tracker_monitor[:3, 3]
        T[:3, 3] += self.noise * n
        return T, 0.0


def _ticker(period: float) -> Callable[[], None]:
    from i2snake.runtime.clock import WallClock

    clock: list[Any] = []

    def advance() -> None:
        if not clock:
            clock.append(WallClock(tick=period))
        clock[0].wait_next()

    return advance


def _relaxed(hw: Hardware, margin: float) -> Hardware:
    g = hw.snake
    fs = hw.force_sensor
    return dataclasses.replace(
        hw,
        snake=dataclasses.replace(
            g,
            heartbeat_timeout=g.heartbeat_timeout * margin,
            master_timeout=g.master_timeout * margin,
        ),
        force_sensor=dataclasses.replace(
            fs,
            netft=dataclasses.replace(fs.netft, max_age=fs.netft.max_age * margin),
            daq=dataclasses.replace(fs.daq, max_age=fs.daq.max_age * margin),
        ),
        master=dataclasses.replace(hw.master, max_age=hw.master.max_age * margin),
        arm=dataclasses.replace(hw.arm, max_age=hw.arm.max_age * margin),
        tip_sensor=dataclasses.replace(hw.tip_sensor, max_age=hw.tip_sensor.max_age * margin),
    )


def homing_stops(hw: Hardware) -> dict[str, float]:
    """Axis → the hard stop's joint angle [rad]: ``snake.homing_offset`` in the direction of
    ``snake.homing_method`` (−3 positive, −4 negative)."""
    g = hw.snake
    if g.homing_method not in HOMING_DIRECTION or not g.homing_offset > 0:
        raise I2SnakeError(
            "hardware: snake.homing_method must be -3 or -4 (current threshold into the hard "
            f"stop) and snake.homing_offset > 0 (joint travel from the stop to zero), got "
            f"{g.homing_method} and {g.homing_offset:g} rad"
        )
    stop = HOMING_DIRECTION[g.homing_method] * g.homing_offset
    return {a.name: stop for a in g.axes}


def make_real_rig(
    scene: Any = "ent",
    command: str = "tendons",
    *,
    hardware: Hardware | str | Path | None = None,
    emulate: bool = False,
    sweep: str = "full",
    cal_file: str | Path | None = None,
    seed: int = 0,
    timing_margin: float = TIMING_MARGIN,
) -> CalibrationRig:
    """A :class:`CalibrationRig` on the real drivers (see the module docstring).

    Args:
        scene: Scene name, path or :class:`~i2snake.config.scene.Scene` (its platform; in
            emulation also the hidden transmission's play).
        command: ``tendons``, ``ft``, ``master`` or ``home``.
        hardware: Hardware configuration or its YAML (default: the shipped one).
        emulate: Emulators on this machine instead of the configured addresses.
        sweep: ``full`` (:data:`REAL_FULL_SWEEP`) or ``short`` (:data:`REAL_SHORT_SWEEP`).
        cal_file: ATI ``.cal`` of the F/T transducer (overrides
            ``force_sensor.netft.calibration``, or ``daq.calibration``; in emulation default:
            the shipped synthetic one).
        seed: Seed of every hidden value and emulator noise (emulation).
        timing_margin: Emulation: heartbeat and staleness times × this.

    Raises:
        I2SnakeError: a device did not answer (names it and its address); a bad configuration.
    """
    from i2snake.config.scene import Scene, load_scene

    if command not in ("tendons", "ft", "master", "home", "payload"):
        raise InvalidInput(f"unknown calibration {command!r}")
    if sweep not in ("full", "short"):
        raise InvalidInput(f"sweep must be 'full' or 'short', got {sweep!r}")
    sc = scene if isinstance(scene, Scene) else load_scene(scene)
    platform = sc.load_platform()
    hw = hardware if isinstance(hardware, Hardware) else load_hardware(hardware)
    if emulate:
        hw = _relaxed(hw, timing_margin)
    from i2snake.backends._checks import warm_up

    warm_up()  # the drivers' shared checks, before their threads start (loading them stalls)
    rng = np.random.default_rng(seed + 11)
    # close order: the OpenIGTLink emulators (so no send races a client's close), the drivers
    # (motors: safe stop), the other emulators
    closers: list[Callable[[], None]] = []
    emulators: list[Any] = []
    streams: list[Any] = []
    closed = False

    def close() -> None:
        nonlocal closed
        if closed:
            return
        closed = True
        for f in [e.close for e in streams] + closers + [e.close for e in emulators]:
            try:
                f()
            except Exception as exc:  # keep closing the others
                log.warning("closing a calibration device failed: %s", _one_line(exc))

    rig = CalibrationRig(close=close)
    rig.extra["emulators"] = {}
    rig.extra["hardware"] = hw
    try:
        if command in ("tendons", "home"):
            margin = timing_margin if emulate else 1.0
            _snake(
                rig,
                hw,
                platform,
                sc,
                command,
                emulate,
                rng,
                closers,
                emulators,
                streams,
                sweep,
                margin,
            )
        elif command == "ft":
            _ft(rig, hw, emulate, cal_file, seed, rng, closers, emulators)
        elif command == "payload":
            _ft(rig, hw, emulate, cal_file, seed, rng, closers, emulators)
            _arm(rig, hw, platform, sc.placement, emulate, closers, emulators)
        else:
            _master(rig, hw, emulate, rng, closers, streams)
    except BaseException:
        close()
        raise
    return rig


def _snake(
    rig, hw, platform, sc, command, emulate, rng, closers, emulators, streams, sweep, margin
):
    from i2snake.drivers.emulated import (
        MOTOR_SPEED_MARGIN,
        build_epos2_groups,
        emulated_serial,
        joint_limits,
    )

    g = hw.snake
    only_snake = hw.snake_only()
    bus = hw.can_buses[g.bus]
    _, _, vmax = joint_limits(platform, "snake", g)
    offsets = np.zeros(len(g.axes))
    stops = homing_stops(hw) if command == "home" else {}
    if emulate:
        from i2snake.drivers.epos2 import Epos2Emulator, MotorModel
        from i2snake.drivers.epos2.codec import AxisScale

        bus = CanBus(interface="virtual", channel=f"i2snake-calib-{uuid.uuid4().hex[:12]}")
        if command == "home":
            offsets = rng.uniform(-EMULATED_HOMING_OFFSET_RANGE, EMULATED_HOMING_OFFSET_RANGE, 7)
        motors = {}
        for a, v, off in zip(g.axes, vmax, offsets, strict=True):
            s = AxisScale.of(a)
            hard = (-2.0e9, 2.0e9)
            if a.name in stops:  # the stop's true angle, seen by an encoder that reads +offset
                x = float(s.to_counts(off + stops[a.name]))
                hard = (x, 2.0e9) if stops[a.name] * a.sign < 0 else (-2.0e9, x)
            motors[a.node_id] = MotorModel(
                max_speed=MOTOR_SPEED_MARGIN * v * a.counts_per_rad,
                start=float(s.to_counts(off)),  # the straight snake, on the offset encoder
                hard_stops=hard,
            )
        ids = sorted(motors)
        emu = Epos2Emulator(
            bus.channel, ids, motors=motors, serials={n: emulated_serial(g.bus, n) for n in ids}
        )
        emulators.append(emu)
        rig.extra["emulators"]["snake"] = emu
    groups = _open(
        f"snake drives (EPOS2 nodes {[a.node_id for a in g.axes]})",
        _can_where(bus),
        lambda: build_epos2_groups(
            only_snake,
            platform,
            {g.bus: bus},
            max_age_scale=margin,
        ),
        quiet="canopen",
    )
    snake = groups["snake"]
    closers.append(snake.close)
    rig.snake = snake
    rig.advance = _ticker(1.0 / g.rate)
    from i2snake.model.snake import SnakeModel

    rig.snake_model = SnakeModel(platform.snake)
    if command == "home":
        rig.homing_stops = stops
        rig.homing_threshold = g.homing_current
        rig.homing_speed = g.homing_speed
        if emulate:
            truth = dict(zip([a.name for a in g.axes], offsets.tolist(), strict=True))
            rig.ground_truth_homing_offsets = lambda: dict(truth)
        return
    rig.tendon_config = REAL_SHORT_SWEEP if sweep == "short" else REAL_FULL_SWEEP
    tip_cfg = hw.tip_sensor
    if emulate:
        from i2snake.drivers.igtl import IgtlTransformEmulator

        gains = rng.uniform(*EMULATED_GAIN_RANGE, 7)
        tip = EmulatedSnakeTip(
            rig.extra["emulators"]["snake"], g, platform, sc.transmission, gains, rng
        )
        temu = IgtlTransformEmulator({tip_cfg.device: tip}, rate=EMULATED_TIP_RATE)
        streams.append(temu)
        rig.extra["emulators"]["tip"] = temu
        tip_cfg = dataclasses.replace(tip_cfg, host="127.0.0.1", port=temu.port)
        rig.ground_truth_tendons = tip.ground_truth
    from i2snake.drivers.igtl import IgtlTipSensor

    sensor = _open(
        f"tip EM sensor ({tip_cfg.device})",
        f"OpenIGTLink {tip_cfg.host}:{tip_cfg.port}",
        lambda: IgtlTipSensor(tip_cfg),
    )
    closers.append(sensor.close)
    rig.pose_sensor = sensor


def _ft_daq(rig, hw, emulate, cal_file, seed, closers, emulators) -> None:
    """The paper's path: the ATI transducer's gauges on an NI DAQ (on the robot NI-DAQmx; in
    emulation :class:`~i2snake.drivers.ati.daq_emulator.DaqVoltageEmulator`, the bias and
    noise of the Net F/T emulator's, the noise as gauge volts)."""
    from i2snake.drivers.ati import DaqForceSensor, load_calibration
    from i2snake.drivers.ati.daq_emulator import DaqVoltageEmulator

    d = hw.force_sensor.daq
    cal = str(cal_file) if cal_file else d.calibration
    if emulate and not cal:
        cal = str(synthetic_ft_calibration())
    if not cal:
        raise I2SnakeError(
            "force_sensor.daq.calibration: the DAQ path needs the transducer's ATI .cal file "
            "(or give it with --cal)"
        )
    info = load_calibration(cal)  # ConfigError (one line) on a bad file, before any I/O
    rig.extra["ft_calibration"] = info
    src = None
    if emulate:
        # gauge noise whose largest force component's σ is the Net F/T emulator's
        per_volt = np.linalg.norm(info.matrix[:3], axis=1).max()
        src = DaqVoltageEmulator(
            info,
            rate=d.rate,
            voltage_range=d.voltage_range,
            noise=EMULATED_FT_NOISE / per_volt,
            seed=seed,
        )
        bias = np.array(EMULATED_FT_BIAS)
        src.set_wrench(bias[:3], bias[3:])
        emulators.append(src)
        rig.extra["emulators"]["force_sensor"] = src
        rig.ground_truth_ft_bias = lambda: bias.copy()
    sensor = _open(
        "F/T sensor (NI DAQ)",
        "the emulated NI DAQ" if emulate else d.channels,
        lambda: DaqForceSensor("ft_sensor", info, src, d),
    )
    closers.append(sensor.close)
    rig.force_sensor = sensor
    rig.cal_file = cal
    rig.advance = _ticker(FT_TICK)


def _ft(rig, hw, emulate, cal_file, seed, rng, closers, emulators) -> None:
    if hw.force_sensor.kind == "daq":
        _ft_daq(rig, hw, emulate, cal_file, seed, closers, emulators)
        return
    from i2snake.drivers.ati import NetFtEmulator, NetFtSensor, load_calibration

    nf = hw.force_sensor.netft
    cal = str(cal_file) if cal_file else nf.calibration
    if emulate and not cal:
        cal = str(synthetic_ft_calibration())
    if cal:
        info = load_calibration(cal)  # ConfigError (one line) on a bad file, before any I/O
        rated = np.concatenate([nf.rated_force, nf.rated_torque])
        if not np.allclose(info.max, rated, rtol=0.01):
            log.warning(
                "the .cal's rated range %s differs from hardware force_sensor.netft rated "
                "%s (saturation is detected at the hardware file's)",
                info.max.tolist(),
                rated.tolist(),
            )
        rig.extra["ft_calibration"] = info
    nf = dataclasses.replace(nf, calibration=cal)
    if emulate:
        emu = NetFtEmulator(
            counts_per_force=nf.counts_per_force,
            counts_per_torque=nf.counts_per_torque,
            rate=nf.rdt_rate,
            buffer=nf.rdt_buffer,
            seed=seed,
            noise=EMULATED_FT_NOISE,
        )
        bias = np.array(EMULATED_FT_BIAS)
        emu.set_wrench(bias[:3], bias[3:])
        emulators.append(emu)
        rig.extra["emulators"]["force_sensor"] = emu
        host, port = emu.address
        nf = dataclasses.replace(nf, host=host, port=port, bind_host="127.0.0.1")
        rig.ground_truth_ft_bias = lambda: bias.copy()
    sensor = _open(
        "F/T sensor (ATI Net F/T)",
        f"{nf.host}:{nf.port}",
        lambda: NetFtSensor("ft_sensor", nf),
    )
    closers.append(sensor.close)
    rig.force_sensor = sensor
    rig.cal_file = cal
    rig.advance = _ticker(FT_TICK)


def _arm(rig, hw, platform, placement, emulate, closers, emulators) -> None:
    """The iiwa through FRI (after the F/T sensor: nothing moves before both answer); in
    emulation a KUKA controller emulator, and a hidden payload whose weight the Net F/T
    emulator reads at the emulated arm's pose."""
    from i2snake.drivers.connect import FRI_SESSION_TIMEOUT, fri_controller
    from i2snake.drivers.emulated import arm_limits
    from i2snake.drivers.fri import FriArm, FriControllerEmulator, controller_socket

    from i2snake.calibration.payload import sensor_rotation, weigher

    lo, hi, vel = arm_limits(platform)
    a = hw.arm
    ctl = None
    if emulate:
        ctl = controller_socket()  # the client takes datagrams from its port alone
        a = dataclasses.replace(
            a,
            controller_host="127.0.0.1",
            controller_port=ctl.getsockname()[1],
            port=0,
            bind_host="127.0.0.1",
        )
    try:
        arm = _open(
            "iiwa (FRI)",
            f"{a.bind_host}:{a.port}, controller {fri_controller(a)}",
            lambda: FriArm("iiwa", a, lo, hi, vel),
        )
    except BaseException:
        if ctl is not None:  # (else the emulator closes it)
            ctl.close()
        raise
    closers.insert(0, arm.close)  # the arm stops before the sensor closes
    if emulate:
        try:
            emu = FriControllerEmulator(
                arm.address,
                np.array(placement.arm_home),
                vel,
                version=a.version,
                send_period=a.send_period,
                latency_slack=round(20 * TIMING_MARGIN),
                window=round(200 * TIMING_MARGIN),
                sock=ctl,
            )
        except BaseException:
            ctl.close()  # (the arm is closed with the rig)
            raise
        emulators.insert(0, emu)
        rig.extra["emulators"]["arm"] = emu
        ft_emu = rig.extra["emulators"]["force_sensor"]
        bias = np.array(EMULATED_FT_BIAS)
        mass, com = EMULATED_PAYLOAD
        weight = weigher(platform, placement, mass, com, rig.gravity)
        done = threading.Event()

        def weigh() -> None:  # what hangs on the emulated sensor, at the emulated arm's pose
            while not done.is_set():
                w = bias + weight(emu.q.copy())
                ft_emu.set_wrench(w[:3], w[3:])
                time.sleep(0.002)

        th = threading.Thread(target=weigh, name="payload weight", daemon=True)
        th.start()
        closers.append(lambda: (done.set(), th.join()))
        rig.ground_truth_payload = lambda: (mass, np.array(com))
        # the emulated joints settle in a few of their 10 ms time constants: shorter waits
        rig.payload_config = PayloadConfig(settle=300, speed_fraction=0.3)
    _open(
        "iiwa (FRI)",
        f"controller {fri_controller(a)} → {a.bind_host}:{a.port}",
        lambda: arm.wait_for_session(timeout=FRI_SESSION_TIMEOUT),
    )
    rig.arm = arm
    rig.sensor_rotation = sensor_rotation(platform, placement)
    rig.advance = _ticker(a.send_period)


def _master(rig, hw, emulate, rng, closers, streams) -> None:
    from i2snake.drivers.igtl import IgtlMaster, IgtlMasterEmulator

    m = hw.master
    if emulate:
        hand = EmulatedHand(_rpy_T(*EMULATED_T_MONITOR_TRACKER), rng)
        emu = IgtlMasterEmulator(m.pose_device, m.jaw_device, source=hand.pose)
        streams.append(emu)
        rig.extra["emulators"]["master"] = emu
        m = dataclasses.replace(m, host="127.0.0.1", port=emu.port)
        rig.guide = hand
        rig.ground_truth_T_monitor_tracker = lambda: hand.ground_truth_T_monitor_tracker.copy()
    master = _open(
        f"master ({m.pose_device})",
        f"OpenIGTLink {m.host}:{m.port}",
        lambda: IgtlMaster("master", m),
    )
    closers.append(master.close)
    rig.master = master
    rig.advance = _ticker(MASTER_TICK)
