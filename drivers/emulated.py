"""The whole platform's real drivers, pointed at emulators on this machine.

:func:`start_emulated_platform` starts an emulator of every device — EPOS2 drives on python-can
``virtual`` buses (one per configured bus, unique channel names), the FRI controller, the Net F/T
box and a PLUS-like OpenIGTLink server on 127.0.0.1 (free ports), a queue of pedal events — and
builds a :class:`~i2snake.backends.base.BackendSet` of the *real* drivers connected to them
(with ``force_sensor.kind: daq`` the DAQ driver on an emulated NI DAQ's gauge voltages instead
of the Net F/T box: :mod:`i2snake.drivers.ati.daq_emulator`),
configured from ``hardware.yaml`` exactly as on the robot except for the addresses.  So the
runtime can run "real" against emulated hardware (``i2snake teleop --backend real --emulate``).
"""

from __future__ import annotations

import dataclasses
import logging
import uuid
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from i2snake.backends.base import Backend, BackendSet, ForceSensor
from i2snake.config.hardware import CanBus, Epos2Group, Hardware, NiDaq, load_hardware
from i2snake.config.platform import Platform, load_platform

log = logging.getLogger(__name__)

#: emulated motors may run this much faster than the joint velocity limit
MOTOR_SPEED_MARGIN = 2.0


@dataclass
class Emulators:
    """The running emulators (for fault injection and inspection)."""

    can: dict[str, Any] = field(default_factory=dict)  #: bus name → Epos2Emulator
    channels: dict[str, str] = field(default_factory=dict)  #: bus name → virtual channel
    arm: Any = None  #: FriControllerEmulator
    #: NetFtEmulatorProcess (a NetFtEmulator in a child process), or with ``force_sensor.kind:
    #: daq`` a DaqVoltageEmulator (the NI DAQ's sampled gauges); both take ``set_wrench``
    force_sensor: Any = None
    master: Any = None  #: IgtlMasterEmulator
    pedals: Any = None  #: QueueEventSource

    def close(self) -> None:
        """Stop every emulator (idempotent)."""
        for e in (self.master, self.arm, self.force_sensor, *self.can.values()):
            if e is not None:
                try:
                    e.close()
                except Exception:
                    log.exception("closing emulator %r failed", e)


def emulated_serial(bus_name: str, node_id: int) -> int:
    """The identity serial number (0x1018:4) of the emulated EPOS2 ``node_id`` on ``bus_name``
    (stable across runs, so calibration files made on the emulators match them later)."""
    return 0x2213_0000 + (zlib.crc32(bus_name.encode()) & 0xFF) * 0x100 + node_id


def arm_limits(platform: Platform) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(lower, upper, velocity_limit) of the iiwa's 7 joints from the platform configuration
    (what :class:`~i2snake.drivers.fri.FriArm` and its emulator take)."""
    a = platform.arm
    lo = np.array([lo for lo, _ in a.joint_limits])
    hi = np.array([hi for _, hi in a.joint_limits])
    return lo, hi, np.array(a.velocity_limits)


def joint_limits(
    platform: Platform, group_name: str, group: Epos2Group
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(lower, upper, velocity_limit) of an EPOS2 group from the platform configuration."""
    n = len(group.axes)
    if group_name == "snake":
        s = platform.snake
        lo = np.array([s.roll_limits[0]] + [s.section_limits[0]] * 6)
        hi = np.array([s.roll_limits[1]] + [s.section_limits[1]] * 6)
        v = np.array([s.roll_velocity_limit] + [s.section_velocity_limit] * 6)
        if n != 7:
            from i2snake.errors import ConfigError

            raise ConfigError(
                "hardware", "snake.axes", f"expected 7 axes (roll + 3 sections × 2), got {n}"
            )
        return lo, hi, v
    ins = platform.instrument
    hinge = [ins.hinge_limits] * (n - 1) + [ins.grasper_limits]
    lo = np.array([h[0] for h in hinge])
    hi = np.array([h[1] for h in hinge])
    return lo, hi, np.full(n, ins.velocity_limit)


def build_epos2_groups(
    hw: Hardware,
    platform: Platform,
    buses: dict[str, CanBus],
    *,
    home: bool = False,
    max_age_scale: float = 1.0,
) -> dict[str, Any]:
    """Every configured EPOS2 group as an :class:`~i2snake.drivers.epos2.Epos2Axes` on ``buses``.

    The first group on each bus sends its SYNC (the others' feedback rides on it).
    ``max_age_scale`` multiplies the feedback staleness limit (5 cycles).
    """
    from i2snake.drivers.epos2 import Epos2Axes

    out: dict[str, Any] = {}
    synced: set[str] = set()
    try:
        for name, g in hw.groups().items():
            lo, hi, v = joint_limits(platform, name, g)
            out[name] = Epos2Axes(
                name,
                g,
                lo,
                hi,
                v,
                buses[g.bus],
                home=home,
                produce_sync=g.bus not in synced,
                max_age=5.0 / g.rate * max_age_scale,
            )
            synced.add(g.bus)
    except BaseException:
        for b in out.values():
            b.close()
        raise
    return out


def _emulated_daq(cfg: NiDaq) -> tuple[Any, ForceSensor]:
    """The DAQ path on an emulated NI DAQ: the transducer of ``daq.calibration`` (the shipped
    synthetic Mini40 where the file names none), sampled at ``daq.rate``, read by the real
    :class:`~i2snake.drivers.ati.DaqForceSensor` (without noise, as the Net F/T emulator here)."""
    from i2snake.drivers.ati import DaqForceSensor, load_calibration
    from i2snake.drivers.ati.daq_emulator import DaqVoltageEmulator
    from i2snake.drivers.connect import load_cal_file

    from i2snake.resources import synthetic_ft_calibration

    if cfg.calibration:
        cal = load_cal_file(cfg.calibration, "force_sensor.daq.calibration", "hardware file")
    else:
        cal = load_calibration(synthetic_ft_calibration())
    src = DaqVoltageEmulator(cal, rate=cfg.rate, voltage_range=cfg.voltage_range)
    return src, DaqForceSensor("ft_sensor", cal, src, cfg)


def start_emulated_platform(
    platform: Platform | None = None,
    hardware: Hardware | None = None,
    *,
    arm_q0: np.ndarray | None = None,
    snake_q0: np.ndarray | None = None,
    fri_loss: float = 0.0,
    seed: int = 0,
    wait_for_commanding: bool = True,
    timing_margin: float = 4.0,
) -> tuple[BackendSet, Callable[[], None]]:
    """Start emulators of every device and the real drivers connected to them.

    Args:
        platform: Platform configuration (default: the shipped one).
        hardware: Hardware configuration (default: ``assets/config/hardware.yaml``).
        arm_q0: Initial iiwa joints [rad] (default: the ENT placement's ``arm_home``).
        snake_q0: Initial joint angles of the snake group's axes [rad] (7, in the drives'
            joint units: ``counts_per_rad`` holds the capstan ratio), where the emulated motors
            are at power-on (default: 0).
        fri_loss: Fraction of FRI monitoring messages the emulated link drops.
        seed: Seed of every emulator RNG.
        wait_for_commanding: Return once the FRI session is ``COMMANDING_ACTIVE``.
        timing_margin: Heartbeat consumer times (``heartbeat_timeout``, ``master_timeout``) and
            the staleness limits (``max_age``) of the arm, F/T sensor, master and EPOS2
            feedback, and the FRI emulator's allowance for answers in flight when it measures
            the link quality (``latency_slack``, 20 cycles) and the cycles it averages over
            (``window``, 200) are multiplied by this.  Every emulator but the Net F/T box, and
            every driver, runs in this one Python process, whose ~30 threads share one
            interpreter lock: on a loaded machine a thread can be late by tens of ms, which
            real drives are not.  (The Net F/T emulator runs in a child process: its records
            carry no time stamp, so the driver would take its lateness for old data.)  The
            heartbeat-fault tests use the configured times on one bus
            (``tests/drivers/test_epos2.py``); 1.0 here keeps them exactly.

    Returns:
        ``(backends, stop)``: the :class:`BackendSet` (``backends.extra["emulators"]`` is the
        :class:`Emulators`) and a function that safely stops the drivers, then the emulators
        (idempotent).
    """
    from i2snake.drivers.ati import NetFtSensor
    from i2snake.drivers.ati.emulator_process import NetFtEmulatorProcess
    from i2snake.drivers.epos2 import Epos2Emulator, MotorModel
    from i2snake.drivers.epos2.codec import AxisScale
    from i2snake.drivers.fri import FriArm, FriControllerEmulator, controller_socket
    from i2snake.drivers.igtl import IgtlMaster, IgtlMasterEmulator
    from i2snake.drivers.pedals import EvdevPedals, QueueEventSource

    from i2snake.backends._checks import warm_up

    # the drivers' shared checks (numba) load before any thread starts: loading them in a first
    # read() held every thread of this process for up to a second (the F/T records, which
    # carry their own times, were then stale)
    warm_up()
    platform = platform or load_platform()
    hw = hardware or load_hardware()
    if timing_margin != 1.0:

        def relaxed(g: Epos2Group) -> Epos2Group:
            return dataclasses.replace(
                g,
                heartbeat_timeout=g.heartbeat_timeout * timing_margin,
                master_timeout=g.master_timeout * timing_margin,
            )

        fs = hw.force_sensor
        hw = dataclasses.replace(
            hw,
            snake=relaxed(hw.snake),
            instruments={k: relaxed(v) for k, v in hw.instruments.items()},
            arm=dataclasses.replace(hw.arm, max_age=hw.arm.max_age * timing_margin),
            force_sensor=dataclasses.replace(
                fs,
                netft=dataclasses.replace(fs.netft, max_age=fs.netft.max_age * timing_margin),
                daq=dataclasses.replace(fs.daq, max_age=fs.daq.max_age * timing_margin),
            ),
            master=dataclasses.replace(hw.master, max_age=hw.master.max_age * timing_margin),
        )
    emus = Emulators()
    backends: list[Backend] = []
    stopped = False

    def stop() -> None:
        nonlocal stopped
        if stopped:
            return
        stopped = True
        if emus.master is not None:  # stop streaming first, so no send races the client's close
            emus.master.close()
        for b in backends:  # motors first: safe stop
            b.close()
        emus.close()

    try:
        buses: dict[str, CanBus] = {}
        for bus_name in hw.can_buses:
            channel = f"i2snake-{bus_name}-{uuid.uuid4().hex[:12]}"
            emus.channels[bus_name] = channel
            buses[bus_name] = CanBus(interface="virtual", channel=channel)
            motors = {}
            for gname, g in hw.groups().items():
                if g.bus != bus_name:
                    continue
                _, _, v = joint_limits(platform, gname, g)
                q0 = np.zeros(len(g.axes))
                if gname == "snake" and snake_q0 is not None:
                    q0 = np.asarray(snake_q0, dtype=float).reshape(len(g.axes))
                for a, vmax, qa in zip(g.axes, v, q0, strict=True):
                    motors[a.node_id] = MotorModel(
                        max_speed=MOTOR_SPEED_MARGIN * vmax * a.counts_per_rad,
                        start=float(AxisScale.of(a).to_counts(float(qa))),
                    )
            emus.can[bus_name] = Epos2Emulator(
                channel,
                sorted(motors),
                motors=motors,
                serials={n: emulated_serial(bus_name, n) for n in motors},
            )
        groups = build_epos2_groups(hw, platform, buses, max_age_scale=timing_margin)
        backends += list(groups.values())

        lo, hi, vel = arm_limits(platform)
        if arm_q0 is None:
            from i2snake.config.placement import load_placement

            arm_q0 = np.array(load_placement("ent").arm_home)
        ctl = controller_socket()  # the client takes datagrams from its port alone, as on a robot
        try:
            fri_cfg = dataclasses.replace(
                hw.arm,
                controller_host="127.0.0.1",
                controller_port=ctl.getsockname()[1],
                port=0,
                bind_host="127.0.0.1",
            )
            arm = FriArm("iiwa", fri_cfg, lo, hi, vel)
        except BaseException:
            ctl.close()
            raise
        backends.insert(len(groups), arm)
        emus.arm = FriControllerEmulator(
            arm.address,
            arm_q0,
            vel,
            version=hw.arm.version,
            send_period=hw.arm.send_period,
            loss=fri_loss,
            seed=seed,
            # answers still in flight when the quality is measured: 20 cycles, and the cycles
            # it is averaged over: 200 (0.2 s), both × the margin (a burst of late answers
            # while the interpreter is busy is diluted over 0.8 s instead of 0.2 s)
            latency_slack=round(20 * timing_margin),
            window=round(200 * timing_margin),
            sock=ctl,
        )

        if hw.force_sensor.kind == "daq":  # the paper's Mini40 on a USB-6009
            emus.force_sensor, ft = _emulated_daq(hw.force_sensor.daq)
        else:
            nf = hw.force_sensor.netft
            # in its own process: its records carry no time, so a late one is an old one, and
            # a thread here is held off by the interpreter lock as no real box is
            emus.force_sensor = NetFtEmulatorProcess(
                counts_per_force=nf.counts_per_force,
                counts_per_torque=nf.counts_per_torque,
                rate=nf.rdt_rate,
                buffer=nf.rdt_buffer,
                seed=seed,
            )
            host, port = emus.force_sensor.address
            ft = NetFtSensor(
                "ft_sensor", dataclasses.replace(nf, host=host, port=port, bind_host="127.0.0.1")
            )
        backends.append(ft)

        m = hw.master
        emus.master = IgtlMasterEmulator(m.pose_device, m.jaw_device)
        master = IgtlMaster(
            "master", dataclasses.replace(m, host="127.0.0.1", port=emus.master.port)
        )
        backends.append(master)

        emus.pedals = QueueEventSource()
        pedals = EvdevPedals("pedals", hw.pedals, emus.pedals)
        backends.append(pedals)

        if wait_for_commanding:
            arm.wait_for_session(timeout=5.0)
    except BaseException:
        stop()
        raise
    instruments = [groups[n] for n in hw.instruments]
    bs = BackendSet(
        snake=groups["snake"],
        arm=arm,
        force_sensor=ft,
        master=master,
        pedals=pedals,
        instruments=instruments,
        extra={"emulators": emus, "hardware": hw},
    )
    return bs, stop
