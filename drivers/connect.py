"""The whole platform's real drivers at the addresses of ``hardware.yaml`` — the robot.

:func:`connect_platform` opens every device of a hardware file, as configured (CAN buses,
the KUKA controller, the F/T box, PLUS Server, the pedal device), and returns them as the
:class:`~i2snake.backends.base.BackendSet` the runtime drives (``i2snake teleop --backend
real --hardware FILE``).  It is :func:`i2snake.drivers.emulated.start_emulated_platform`
without the emulators and without any address replaced.

The devices are opened in an order that moves nothing until everything answers: the sensors
first (master, pedals, F/T), then the arm's FRI session (which only monitors until the
runtime commands it), the drives last (enabled in Position Mode at their own positions).  A
device that does not answer is one :class:`~i2snake.errors.I2SnakeError` naming it and its
address, within the drivers' start-up timeouts, and whatever was open is closed again: drives
disabled, the FRI session left.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

from i2snake.drivers._optional import MissingDependency

from i2snake.backends.base import Backend, BackendSet
from i2snake.config.hardware import CanBus, Fri, Hardware
from i2snake.config.platform import Platform
from i2snake.errors import ConfigError, I2SnakeError

log = logging.getLogger(__name__)

#: how long the KUKA controller has to bring its FRI session to COMMANDING_ACTIVE [s]
FRI_SESSION_TIMEOUT = 5.0


def one_line(exc: BaseException) -> str:
    """An exception's message on one line (its type's name if it has none)."""
    return " ".join(str(exc).split()) or type(exc).__name__


def open_device(what: str, where: str, build: Callable[[], Any], quiet: str = "") -> Any:
    """``build()``, or a one-line :class:`I2SnakeError` naming the device and its address.

    ``quiet``: a library logger silenced meanwhile (canopen logs every SDO timeout while the
    drives are probed; the error says it once)."""
    lg = logging.getLogger(quiet) if quiet else None
    level = lg.level if lg is not None else 0
    if lg is not None:
        lg.setLevel(logging.CRITICAL)
    try:
        return build()
    except MissingDependency as exc:  # a package to install, not a device that did not answer
        raise MissingDependency(f"{what}: {exc}") from None
    except I2SnakeError as exc:
        raise I2SnakeError(f"{what} at {where} did not answer: {one_line(exc)}") from None
    except Exception as exc:  # python-can, sockets: not our error types
        raise I2SnakeError(f"{what} at {where} cannot be reached: {one_line(exc)}") from None
    finally:
        if lg is not None:
            lg.setLevel(level)


def fri_controller(cfg: Fri) -> str:
    """Where the FRI client takes the controller's datagrams from, for messages."""
    return f"{cfg.controller_host}:{cfg.controller_source_port or 'any port'}"


def can_where(bus: CanBus) -> str:
    """A CAN bus as an error names it: ``CAN socketcan:can0``."""
    return f"CAN {bus.interface}:{bus.channel}"


def connect_platform(
    platform: Platform,
    hw: Hardware,
    *,
    instruments: bool = False,
    pedal_source: object | None = None,
    session_timeout: float = FRI_SESSION_TIMEOUT,
) -> tuple[BackendSet, Callable[[], None]]:
    """Open the real drivers of every device in ``hw``, at its addresses.

    Args:
        platform: The platform configuration (joint and velocity limits of every axis).
        hw: The hardware configuration, used as it is.
        instruments: Open the instruments' EPOS2 groups too (default: the snake only, with
            the buses it uses).
        pedal_source: The pedals' event source (default: the evdev device
            ``pedals.device``); a test or a lab's own pedal box passes its own.
        session_timeout: How long the KUKA controller has to start commanding [s].

    Returns:
        ``(backends, stop)``: the devices, and a function that safely stops them — drives
        disabled first, then the arm's session, then the sensors (idempotent).
    """
    from i2snake.drivers.emulated import arm_limits, build_epos2_groups
    from i2snake.drivers.fri import FriArm
    from i2snake.drivers.igtl import IgtlMaster
    from i2snake.drivers.pedals import EvdevPedals

    from i2snake.backends._checks import warm_up

    warm_up()  # the drivers' compiled checks, before any thread starts (as the emulated path)
    if not instruments:
        hw = hw.snake_only()
    opened: list[Backend] = []
    stopped = False

    def stop() -> None:
        nonlocal stopped
        if stopped:
            return
        stopped = True
        for b in reversed(opened):  # the drives were opened last: they stop first
            try:
                b.close()
            except Exception as exc:  # one device failing to close must not keep others on
                log.error("%s: close failed: %s", b.name, one_line(exc))

    ft_cal = check_before_connecting(hw, pedal_source=pedal_source)  # before any device opens
    try:
        m = hw.master
        master = open_device(
            f"master ({m.pose_device})",
            f"OpenIGTLink {m.host}:{m.port}",
            lambda: IgtlMaster("master", m),
        )
        opened.append(master)
        pedals = open_device(
            "pedals",
            hw.pedals.device or "(no pedals.device)",
            lambda: EvdevPedals("pedals", hw.pedals, pedal_source),
        )
        opened.append(pedals)
        ft = _force_sensor(hw, ft_cal)
        opened.append(ft)

        lo, hi, vel = arm_limits(platform)
        a = hw.arm
        arm = open_device(
            "iiwa (FRI)",
            f"{a.bind_host}:{a.port}, controller {fri_controller(a)}",
            lambda: FriArm("iiwa", a, lo, hi, vel),
        )
        opened.append(arm)
        open_device(
            "iiwa (FRI)",
            f"controller {fri_controller(a)} → {a.bind_host}:{a.port}",
            lambda: arm.wait_for_session(timeout=session_timeout),
        )
        buses = hw.can_buses
        where = ", ".join(can_where(b) for b in buses.values())
        groups = open_device(
            "EPOS2 drives", where, lambda: build_epos2_groups(hw, platform, buses), quiet="canopen"
        )
        opened += list(groups.values())
    except BaseException:
        stop()
        raise
    bs = BackendSet(
        snake=groups["snake"],
        arm=arm,
        force_sensor=ft,
        master=master,
        pedals=pedals,
        instruments=[groups[n] for n in hw.instruments],
        extra={"hardware": hw},
    )
    return bs, stop


def check_before_connecting(
    hw: Hardware, *, pedal_source: object | None = None, source: str = "hardware file"
) -> Any:
    """What :func:`connect_platform` would refuse ``hw`` for once devices had opened, as a
    one-line :class:`~i2snake.errors.ConfigError` naming ``source`` (the file) and the key:
    no ``pedals.device`` (without a ``pedal_source``); with ``force_sensor.kind: daq``, no
    ``daq.calibration``; the F/T sensor's ``.cal`` file (``daq.`` or ``netft.calibration``)
    not there, or not an ATI calibration.  Returns the DAQ path's calibration (``None`` on
    the Net F/T path, whose driver reads its own)."""
    if not hw.pedals.device and pedal_source is None:
        raise ConfigError(
            source,
            "pedals.device",
            "empty, but the robot's three modes are chosen with the foot pedals: give their "
            "/dev/input/eventN or the device's name (`python -m evdev.evtest` lists them)",
        )
    if hw.force_sensor.kind == "netft" and hw.force_sensor.netft.calibration:
        # (the driver reads it as it opens: "F/T sensor … did not answer: X.cal: file not
        # found", the box blamed for a missing file)
        load_cal_file(hw.force_sensor.netft.calibration, "force_sensor.netft.calibration", source)
    return _daq_calibration(hw, source)


def load_cal_file(path: str, key: str, source: str) -> Any:
    """The ATI calibration at ``path`` (the ``key`` of ``source``), or a one-line error."""
    from pathlib import Path

    from i2snake.drivers.ati import load_calibration

    if not Path(path).is_file():
        raise ConfigError(
            source,
            key,
            f"{path}: no such file (a relative path is taken from the hardware file's folder)",
        )
    return load_calibration(path)  # a ConfigError naming the file and element if it is bad


def _daq_calibration(hw: Hardware, source: str = "hardware file") -> Any:
    """The DAQ path's ``.cal`` (``None`` on the Net F/T path); a ConfigError if it has none."""
    if hw.force_sensor.kind != "daq":
        return None
    d = hw.force_sensor.daq
    if not d.calibration:
        raise ConfigError(
            source,
            "force_sensor.daq.calibration",
            "empty, but the DAQ path converts the gauges with the transducer's ATI .cal file",
        )
    return load_cal_file(d.calibration, "force_sensor.daq.calibration", source)


def _force_sensor(hw: Hardware, daq_calibration: Any = None) -> Any:
    """The handle's F/T sensor of ``force_sensor.kind``: the Net F/T box or the NI DAQ."""
    fs = hw.force_sensor
    if fs.kind == "netft":
        from i2snake.drivers.ati import NetFtSensor

        nf = fs.netft
        return open_device(
            "F/T sensor (ATI Net F/T)",
            f"{nf.host}:{nf.port}",
            lambda: NetFtSensor("ft_sensor", nf),
        )
    from i2snake.drivers.ati import DaqForceSensor

    d = fs.daq
    cal = daq_calibration or _daq_calibration(hw)
    return open_device(
        "F/T sensor (NI DAQ)", d.channels, lambda: DaqForceSensor("ft_sensor", cal, cfg=d)
    )
