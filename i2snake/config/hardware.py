"""The real hardware's configuration: CAN buses and EPOS2 axes, FRI, F/T sensor, EM master, pedals.

``assets/config/hardware.yaml`` is the shipped example.  Everything is SI except where a device
counts in its own units (encoder lines, CAN node ids, key names): those are converted once, in
the driver's codec, through the named properties here (``counts_per_rad``).

Loaded by the same validating loader as the platform (:mod:`i2snake.config.schema`): unknown keys,
wrong types, out-of-range numbers and inconsistent ids are one-line
:class:`~i2snake.errors.ConfigError` naming the file and the key.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Literal

from i2snake.config.keys import UNKNOWN_KEY, find_key_code
from i2snake.config.schema import from_dict, load_file, param
from i2snake.resources import assets_dir

#: The EPOS2 counts four edges per encoder line (quadrature): position unit "qc".
QUADRATURE = 4

PEDAL_NAMES = ("global", "teleop", "nullspace")


@dataclass(frozen=True, kw_only=True)
class CanBus:
    """One CAN bus (a python-can channel)."""

    interface: str = param("socketcan", doc="python-can interface name (socketcan, pcan, virtual…)")
    channel: str = param("can0", doc="python-can channel")
    bitrate: int = param(1_000_000, gt=0, le=1_000_000, unit="bit/s")


@dataclass(frozen=True, kw_only=True)
class Epos2Axis:
    """One EPOS2-driven motor and how its position maps to a joint angle.

    joint angle [rad] = offset + sign · position [qc] / counts_per_rad
    """

    name: str = param(doc="joint name (the platform's actuated coordinate)")
    node_id: int = param(ge=1, le=127)
    encoder_lines: int = param(512, gt=0, doc="encoder pulses per motor turn, before ×4 quadrature")
    gear_ratio: float = param(1.0, gt=0.0, doc="motor turns per gearhead output turn")
    transmission: float = param(
        1.0, gt=0.0, doc="gearhead output turns per joint turn (capstan, pulley)"
    )
    sign: Literal[1, -1] = 1
    offset: float = param(0.0, unit="rad", doc="joint angle at 0 qc (after homing)")
    limits: tuple[float, float] | None = param(None, unit="rad", doc="narrower than the platform's")
    max_following_error: float = param(
        0.05, unit="rad", gt=0.0, doc="drive faults beyond this (0x6065)"
    )
    current_limit: float = param(0.5, unit="A", gt=0.0, doc="continuous current limit (0x6410:1)")

    @property
    def counts_per_rad(self) -> float:
        """Position counts (qc) per joint radian: 4 × lines × gear × transmission / 2π."""
        return (
            QUADRATURE * self.encoder_lines * self.gear_ratio * self.transmission / (2.0 * math.pi)
        )

    @property
    def motor_turns_per_rad(self) -> float:
        """Motor turns per joint radian (for rpm conversions)."""
        return self.gear_ratio * self.transmission / (2.0 * math.pi)

    def _problems(self) -> list[tuple[str, str]]:
        if self.limits is not None and self.limits[0] >= self.limits[1]:
            return [("limits", f"expected lower < upper, got {list(self.limits)}")]
        return []


@dataclass(frozen=True, kw_only=True)
class Epos2Group:
    """A group of EPOS2 axes commanded together (the snake, or one instrument) on one bus."""

    bus: str = param(doc="name of an entry of can_buses")
    master_id: int = param(ge=1, le=127, doc="node id of this driver's own heartbeat (0x700+id)")
    rate: float = param(100.0, unit="Hz", gt=0.0, le=1000.0, doc="SYNC / set-point rate")
    heartbeat_period: float = param(
        0.010, unit="s", gt=0.0, doc="drives' and master's producer time"
    )
    heartbeat_timeout: float = param(
        0.050, unit="s", gt=0.0, doc="consumer time: later = node lost"
    )
    master_timeout: float = param(
        0.200, unit="s", gt=0.0, doc="drives fault when the driver's heartbeat is older (0x1016)"
    )
    homing_method: Literal[0, -3, -4] = param(
        0, doc="0: none; -3/-4: current threshold +/- (hard stop)"
    )
    homing_current: float = param(0.3, unit="A", gt=0.0, doc="hard-stop current threshold (0x2080)")
    homing_speed: float = param(
        0.2, unit="rad/s", gt=0.0, doc="joint speed while searching the stop"
    )
    homing_offset: float = param(
        0.0, unit="rad", doc="joint travel from the hard stop to zero (0x607C)"
    )
    axes: tuple[Epos2Axis, ...] = param(doc="the drives, in command order")

    def _problems(self) -> list[tuple[str, str]]:
        ids = [a.node_id for a in self.axes]
        if len(set(ids)) != len(ids):
            return [("axes", f"expected unique node ids, got {ids}")]
        names = [a.name for a in self.axes]
        if len(set(names)) != len(names):
            return [("axes", f"expected unique axis names, got {names}")]
        if self.master_id in ids:
            return [("master_id", f"expected an id no drive uses, got {self.master_id}")]
        if self.heartbeat_timeout <= 1.5 * self.heartbeat_period:
            return [("heartbeat_timeout", "expected > 1.5 × heartbeat_period")]
        if self.master_timeout <= 1.5 * self.heartbeat_period:
            return [("master_timeout", "expected > 1.5 × heartbeat_period")]
        return []


@dataclass(frozen=True, kw_only=True)
class Fri:
    """The iiwa's Fast Robot Interface link (UDP)."""

    controller_host: str = param("172.31.1.147", doc="the KUKA controller (KONI)")
    controller_port: int | None = param(
        None,
        ge=0,
        le=65535,
        doc="UDP port the controller sends from (Sunrise FRIConfiguration.setPortOnController; "
        "null: the same as port, Sunrise's default and what KUKA's client SDK connects to); "
        "datagrams from any other port are dropped (0: any port of controller_host)",
    )
    port: int = param(30200, ge=0, le=65535, doc="UDP port the client listens on (0: any free)")
    bind_host: str = param("0.0.0.0", doc="local address to listen on")
    version: Literal[1, 2] = param(
        1, doc="FRI major version: 1 (Sunrise 1.x, FRI 1.15) or 2 (FRI 2.x)"
    )
    send_period: float = param(0.001, unit="s", gt=0.0, doc="the controller's sendPeriod")
    max_age: float = param(0.020, unit="s", gt=0.0, doc="older monitoring data is stale")

    @property
    def controller_source_port(self) -> int:
        """The port the controller's datagrams must come from (0: any)."""
        return self.port if self.controller_port is None else self.controller_port


@dataclass(frozen=True, kw_only=True)
class NetFt:
    """An ATI Net F/T box streaming RDT over UDP."""

    host: str = param("192.168.1.1")
    port: int = param(49152, ge=0, le=65535)
    bind_host: str = param("0.0.0.0")
    counts_per_force: float = param(1_000_000.0, gt=0.0, unit="counts/N", doc="cfgcpf")
    counts_per_torque: float = param(1_000_000.0, gt=0.0, unit="counts/(N·m)", doc="cfgcpt")
    rated_force: tuple[float, float, float] = param((80.0, 80.0, 240.0), unit="N", gt=0.0)
    rated_torque: tuple[float, float, float] = param((4.0, 4.0, 4.0), unit="N·m", gt=0.0)
    max_age: float = param(0.010, unit="s", gt=0.0)
    calibration: str = param(
        "",
        doc="path of the transducer's ATI .cal file (XML): serial and rated range, relative "
        "to the hardware file's folder; empty: none",
    )
    rdt_rate: float = param(
        7000.0,
        unit="Hz",
        gt=0.0,
        le=100_000.0,
        doc="comrdtrate: the box's RDT record rate (the Net F/T: up to 7000); each record's "
        "time is derived from its sequence number at this rate",
    )
    rdt_buffer: int = param(
        1,
        ge=1,
        le=40,
        doc="comrdtbsiz: records per datagram; above 1 the driver asks for buffered streaming "
        "(RDT 0x0003; set the box's comrdtbsiz to the same)",
    )


@dataclass(frozen=True, kw_only=True)
class NiDaq:
    """An ATI DAQ transducer read through NI-DAQmx, converted with the ATI .cal matrix."""

    channels: str = param("Dev1/ai0:5", doc="NI-DAQmx physical channels of the 6 gauges")
    terminal: Literal["RSE", "NRSE", "DIFF"] = "RSE"
    calibration: str = param(
        "", doc="path of the ATI .cal file (XML), relative to the hardware file's folder"
    )
    rate: float = param(
        8000.0,
        unit="Hz",
        gt=0.0,
        doc="sample clock per gauge (paper: 8 kHz; 6 × 8 kS/s is the USB-6009's aggregate)",
    )
    voltage_range: float = param(10.0, unit="V", gt=0.0)
    max_age: float = param(0.010, unit="s", gt=0.0)


@dataclass(frozen=True, kw_only=True)
class ForceSensorConfig:
    """Which F/T path is used, and its settings."""

    kind: Literal["netft", "daq"] = "netft"
    netft: NetFt = field(default_factory=NetFt)
    daq: NiDaq = field(default_factory=NiDaq)


@dataclass(frozen=True, kw_only=True)
class Igtl:
    """The EM-tracked master as streamed by PLUS Server over OpenIGTLink."""

    host: str = param("127.0.0.1")
    port: int = param(18944, ge=0, le=65535)
    pose_device: str = param("MasterToTracker", doc="TRANSFORM name of the master's body sensor")
    jaw_device: str = param("JawToTracker", doc="TRANSFORM name of the sensor on the gripper jaw")
    grip_closed: float = param(
        0.0, unit="rad", doc="relative sensor rotation when the grip is closed"
    )
    max_age: float = param(0.050, unit="s", gt=0.0)

    def _problems(self) -> list[tuple[str, str]]:
        for key in ("pose_device", "jaw_device"):
            name = getattr(self, key)
            if not 0 < len(name.encode()) <= 20:
                return [(key, f"expected 1–20 bytes (OpenIGTLink device name), got {name!r}")]
        if self.pose_device == self.jaw_device:
            return [("jaw_device", "expected a name different from pose_device")]
        return []


@dataclass(frozen=True, kw_only=True)
class IgtlTip:
    """The EM sensor on the snake tip, as streamed by PLUS Server over OpenIGTLink.

    Used by ``i2snake calibrate tendons --backend real``: the TRANSFORM ``device`` must be the
    tip sensor's pose in the snake base frame (PLUS names it ``<Sensor>To<Reference>``, with a
    reference sensor fixed to the snake base), translation in mm.
    """

    host: str = param("127.0.0.1")
    port: int = param(18944, ge=0, le=65535)
    device: str = param("TipToSnakeBase", doc="TRANSFORM name of the tip sensor's pose")
    max_age: float = param(0.050, unit="s", gt=0.0)

    def _problems(self) -> list[tuple[str, str]]:
        if not 0 < len(self.device.encode()) <= 20:
            return [
                ("device", f"expected 1–20 bytes (OpenIGTLink device name), got {self.device!r}")
            ]
        return []


@dataclass(frozen=True, kw_only=True)
class PedalsConfig:
    """USB foot pedals seen as an input device (evdev key events)."""

    device: str = param(
        "",
        doc="/dev/input/eventN, or a device name to look for; empty: none (the simulator and "
        "the emulators only: the robot's teleop refuses to start without its pedals)",
    )
    grab: bool = param(True, doc="take the device exclusively (no keys typed into other windows)")
    #: pedal name → key name (linux/input-event-codes.h)
    keys: dict[str, str] = field(
        default_factory=lambda: {"global": "KEY_A", "teleop": "KEY_B", "nullspace": "KEY_C"}
    )

    def _problems(self) -> list[tuple[str, str]]:
        if sorted(self.keys) != sorted(PEDAL_NAMES):
            return [
                (
                    "keys",
                    f"expected exactly the pedals {', '.join(PEDAL_NAMES)}, "
                    f"got {sorted(self.keys)}",
                )
            ]
        if len(set(self.keys.values())) != len(self.keys):
            return [("keys", "expected a different key for each pedal")]
        for pedal, name in self.keys.items():  # when the file loads, not when the device opens
            if find_key_code(name) is None:
                return [(f"keys.{pedal}", UNKNOWN_KEY.format(name))]
        return []


@dataclass(frozen=True, kw_only=True)
class Hardware:
    """The whole ``hardware.yaml``."""

    can_buses: dict[str, CanBus]  #: bus name → python-can channel
    snake: Epos2Group
    instruments: dict[str, Epos2Group] = field(default_factory=dict)
    arm: Fri = field(default_factory=Fri)
    force_sensor: ForceSensorConfig = field(default_factory=ForceSensorConfig)
    master: Igtl = field(default_factory=Igtl)
    tip_sensor: IgtlTip = field(default_factory=IgtlTip)
    pedals: PedalsConfig = field(default_factory=PedalsConfig)

    def groups(self) -> dict[str, Epos2Group]:
        """Every EPOS2 group by name: ``snake`` then the instruments."""
        return {"snake": self.snake, **self.instruments}

    def snake_only(self) -> Hardware:
        """This hardware without the instruments' groups, and with only the snake's bus."""
        return replace(
            self, instruments={}, can_buses={self.snake.bus: self.can_buses[self.snake.bus]}
        )

    def _problems(self) -> list[tuple[str, str]]:
        per_bus: dict[str, list[int]] = {}
        for gname, g in self.groups().items():
            key = "snake" if gname == "snake" else f"instruments.{gname}"
            if g.bus not in self.can_buses:
                return [
                    (
                        f"{key}.bus",
                        f"expected one of {', '.join(sorted(self.can_buses))}, got {g.bus!r}",
                    )
                ]
            ids = per_bus.setdefault(g.bus, [])
            for i in [a.node_id for a in g.axes] + [g.master_id]:
                if i in ids:
                    return [(key, f"node id {i} is used twice on bus {g.bus!r}")]
                ids.append(i)
        if len(self.snake.axes) != 7:
            n = len(self.snake.axes)
            return [("snake.axes", f"expected 7 axes (roll + 3 sections × 2), got {n}")]
        return []


def default_hardware_config() -> Path:
    """The shipped example: ``assets/config/hardware.yaml``."""
    return assets_dir() / "config" / "hardware.yaml"


def load_hardware(path: str | Path | None = None) -> Hardware:
    """Load and validate a hardware YAML; ``None`` loads the shipped example.

    Raises:
        ConfigError: naming the file, the key and what was expected.
    """
    path = Path(path) if path is not None else default_hardware_config()
    return _paths_from(load_file(Hardware, path), path.parent)


def _paths_from(hw: Hardware, folder: Path) -> Hardware:
    """``hw`` with its relative file paths (the ATI ``.cal`` files) taken from ``folder``, the
    hardware file's own, as a scenario's scripts are from the scenario's: a file beside it
    was looked for in the working folder ("FT1234.cal: file not found" from anywhere else)."""
    import dataclasses

    def resolved(cal: str) -> str:
        return str(folder / cal) if cal and not Path(cal).is_absolute() else cal

    fs = hw.force_sensor
    fs = dataclasses.replace(
        fs,
        netft=dataclasses.replace(fs.netft, calibration=resolved(fs.netft.calibration)),
        daq=dataclasses.replace(fs.daq, calibration=resolved(fs.daq.calibration)),
    )
    return dataclasses.replace(hw, force_sensor=fs)


def hardware_from_dict(data: dict, source: str = "<dict>") -> Hardware:
    """Build the hardware configuration from a mapping shaped like the YAML file."""
    return from_dict(Hardware, data, source=source)
