"""KUKA FRI messages as protobuf wire bytes, encoded and decoded by hand (no generated code).

The real FRI client SDK exchanges nanopb-encoded protobuf (proto2) messages, one per UDP datagram
(``research/hardware_protocols.md`` §2.2).  This codec writes and reads the same wire format:
varints for integers and enums, little-endian fixed64 for doubles, length-delimited nested
messages, with the field tags of ``FRIMessages.pb.h``.

How faithful it is:

* Tags, types and enum values are those of the FRI 1.15 and 2.x field maps; repeated doubles are
  written **unpacked** (one tag + fixed64 per value, as the SDK's encoder does) and read packed
  or unpacked (as the SDK's decoder does).
* ``version=1`` writes ``monitorData.commandedJointPosition`` (tag 3) and ``endOfMessageData``
  (tag 15, with ``messageLength``); ``version=2`` writes neither.  Both decoders skip fields
  they do not know, so either side tolerates the other's extras.
* Not implemented (decoded as unknown and skipped): I/O values, requested/commanded
  transformations, Cartesian poses and wrenches, redundancy information, the 1.x checksum value.
  The KUKA controller also checks semantics this emulator does not (e.g. safety limits).
"""

from __future__ import annotations

import enum
import struct
from dataclasses import dataclass, field

from i2snake.errors import I2SnakeError

MONITOR_MESSAGE_ID = 0x245142  #: LBR monitoring message identifier
COMMAND_MESSAGE_ID = 0x34001  #: LBR command message identifier
MAX_MESSAGE_SIZE = 1500  #: FRI_MONITOR_MSG_MAX_SIZE / FRI_COMMAND_MSG_MAX_SIZE
DEFAULT_PORT = 30200
NANOSECONDS_PER_SECOND = 1_000_000_000

VARINT, FIXED64, LENGTH, FIXED32 = 0, 1, 2, 5


class SessionState(enum.IntEnum):
    """FRISessionState."""

    IDLE = 0
    MONITORING_WAIT = 1
    MONITORING_READY = 2
    COMMANDING_WAIT = 3
    COMMANDING_ACTIVE = 4


class ConnectionQuality(enum.IntEnum):
    """FRIConnectionQuality."""

    POOR = 0
    FAIR = 1
    GOOD = 2
    EXCELLENT = 3


class ClientCommandMode(enum.IntEnum):
    """ClientCommandMode (1.x names; 2.x calls POSITION JOINT_POSITION)."""

    NO_COMMAND_MODE = 0
    POSITION = 1
    WRENCH = 2
    TORQUE = 3


class MalformedMessage(I2SnakeError):
    """Bytes that are not a valid FRI message."""


@dataclass(frozen=True)
class MonitorMessage:
    """What the controller sends every ``send_period`` (the fields this stack uses).

    Joint values in [rad] and [N·m]; ``send_period`` in [ms] as on the wire.
    """

    sequence_counter: int
    reflected_sequence_counter: int = 0
    session_state: SessionState = SessionState.IDLE
    quality: ConnectionQuality = ConnectionQuality.POOR
    send_period: int = 1
    receive_multiplier: int = 1
    number_of_joints: int = 7
    safety_state: int = 0
    operation_mode: int = 0
    control_mode: int = 0
    drive_states: tuple[int, ...] = ()
    measured_position: tuple[float, ...] = ()
    measured_torque: tuple[float, ...] = ()
    commanded_position: tuple[float, ...] = ()  # FRI 1.x only
    commanded_torque: tuple[float, ...] = ()
    external_torque: tuple[float, ...] = ()
    timestamp_sec: int = 0
    timestamp_nanosec: int = 0
    ipo_position: tuple[float, ...] = ()
    client_command_mode: ClientCommandMode = ClientCommandMode.NO_COMMAND_MODE
    overlay_type: int = 0
    tracking_performance: float = 0.0

    @property
    def timestamp(self) -> float:
        """Controller time of the sample [s] (Unix time)."""
        return self.timestamp_sec + self.timestamp_nanosec / NANOSECONDS_PER_SECOND


@dataclass(frozen=True)
class CommandMessage:
    """What the client answers: its own counter, the reflected one and the joint command [rad]."""

    sequence_counter: int
    reflected_sequence_counter: int
    joint_position: tuple[float, ...] = ()
    joint_torque: tuple[float, ...] = field(default=())


# --- wire primitives ------------------------------------------------------------------------
def _varint(v: int) -> bytes:
    if v < 0:
        v += 1 << 64  # int32/enum negatives take 10 bytes
    out = bytearray()
    while True:
        b = v & 0x7F
        v >>= 7
        if v:
            out.append(b | 0x80)
        else:
            out.append(b)
            return bytes(out)


def _key(tag: int, wire: int) -> bytes:
    return _varint(tag << 3 | wire)


def _uint(tag: int, v: int) -> bytes:
    return _key(tag, VARINT) + _varint(int(v))


def _double(tag: int, v: float) -> bytes:
    return _key(tag, FIXED64) + struct.pack("<d", float(v))


def _sub(tag: int, body: bytes) -> bytes:
    return _key(tag, LENGTH) + _varint(len(body)) + body


_DOUBLE_KEY = 1 << 3 | FIXED64  # field 1, fixed64: one byte (0x09)


def _joint_values(tag: int, values: tuple[float, ...]) -> bytes:
    n = len(values)
    body = struct.pack("<" + "Bd" * n, *[x for v in values for x in (_DOUBLE_KEY, float(v))])
    return _sub(tag, body)


def _read_varint(buf: bytes, i: int) -> tuple[int, int]:
    shift = v = 0
    while True:
        if i >= len(buf):
            raise MalformedMessage("truncated varint")
        b = buf[i]
        i += 1
        v |= (b & 0x7F) << shift
        if not b & 0x80:
            return v, i
        shift += 7
        if shift >= 70:
            raise MalformedMessage("varint longer than 10 bytes")


def parse(buf: bytes) -> dict[int, list[object]]:
    """Split one message into ``tag → [(wire type, value)]``, validating the framing."""
    fields: dict[int, list[object]] = {}
    i, n = 0, len(buf)
    while i < n:
        key, i = _read_varint(buf, i)
        tag, wire = key >> 3, key & 7
        if tag == 0:
            raise MalformedMessage("field tag 0")
        if wire == VARINT:
            v, i = _read_varint(buf, i)
            val: object = v
        elif wire == FIXED64:
            if i + 8 > n:
                raise MalformedMessage("truncated fixed64")
            val = buf[i : i + 8]
            i += 8
        elif wire == LENGTH:
            size, i = _read_varint(buf, i)
            if i + size > n:
                raise MalformedMessage("truncated length-delimited field")
            val = buf[i : i + size]
            i += size
        elif wire == FIXED32:
            if i + 4 > n:
                raise MalformedMessage("truncated fixed32")
            val = buf[i : i + 4]
            i += 4
        else:
            raise MalformedMessage(f"unsupported wire type {wire}")
        fields.setdefault(tag, []).append((wire, val))
    return fields


def _one(fields: dict, tag: int, default: object = None, wire: int = VARINT) -> object:
    vals = fields.get(tag)
    if not vals:
        return default
    w, v = vals[-1]
    if w != wire:
        raise MalformedMessage(f"field {tag} has wire type {w}, expected {wire}")
    return v


def _int(fields: dict, tag: int, default: int = 0, signed: bool = False) -> int:
    v = _one(fields, tag, default)
    if signed and v >= 1 << 63:
        v -= 1 << 64
    return int(v)


def _msg(fields: dict, tag: int) -> dict[int, list[object]]:
    raw = _one(fields, tag, None, LENGTH)
    return {} if raw is None else parse(raw)


def _doubles(fields: dict, tag: int) -> tuple[float, ...]:
    """A JointValues / CartesianVector submessage: repeated double, packed or not."""
    raw = _one(fields, tag, None, LENGTH)
    if raw is None:
        return ()
    n, rem = divmod(len(raw), 9)
    if rem == 0 and n and raw[::9] == bytes([_DOUBLE_KEY]) * n:  # unpacked, as the SDK writes
        return struct.unpack("<" + "xd" * n, raw)
    sub = parse(raw)
    out: list[float] = []
    for w, v in sub.get(1, []):
        if w == FIXED64:
            out.append(struct.unpack("<d", v)[0])
        elif w == LENGTH and len(v) % 8 == 0:
            out.extend(struct.unpack(f"<{len(v) // 8}d", v))
        else:
            raise MalformedMessage("joint values must be doubles")
    return tuple(out)


def _enum(cls: type[enum.IntEnum], v: int, what: str) -> enum.IntEnum:
    try:
        return cls(v)
    except ValueError:
        raise MalformedMessage(f"{what} {v} is not a {cls.__name__}") from None


# --- messages ------------------------------------------------------------------------------------
def _header(msg_id: int, seq: int, reflected: int) -> bytes:
    return _sub(1, _uint(1, msg_id) + _uint(2, seq & 0xFFFFFFFF) + _uint(3, reflected & 0xFFFFFFFF))


def _check_header(fields: dict, msg_id: int) -> tuple[int, int]:
    if 1 not in fields:
        raise MalformedMessage("missing header")
    h = _msg(fields, 1)
    got = _int(h, 1, -1)
    if got != msg_id:
        raise MalformedMessage(f"message identifier 0x{got:X}, expected 0x{msg_id:X}")
    return _int(h, 2), _int(h, 3)


def _end_of(body: bytes) -> bytes:
    # messageLength counts the message up to and including this field (SDK writes it last)
    size = len(body) + 4  # key, length, key, 1-byte varint
    while len(_varint(size)) + len(body) + 3 != size:
        size = len(_varint(size)) + len(body) + 3
    return body + _sub(15, _uint(1, size))


def encode_monitor(m: MonitorMessage, version: int = 1) -> bytes:
    """A monitoring message (controller → client)."""
    robot = _uint(1, m.number_of_joints) + _uint(2, m.safety_state)
    robot += b"".join(_uint(5, d) for d in m.drive_states)
    robot += _uint(6, m.operation_mode) + _uint(7, m.control_mode)
    mon = _joint_values(1, m.measured_position) + _joint_values(2, m.measured_torque)
    if version == 1 and m.commanded_position:
        mon += _joint_values(3, m.commanded_position)
    mon += _joint_values(4, m.commanded_torque) + _joint_values(5, m.external_torque)
    mon += _sub(15, _uint(1, m.timestamp_sec) + _uint(2, m.timestamp_nanosec))
    conn = (
        _uint(1, m.session_state)
        + _uint(2, m.quality)
        + _uint(3, m.send_period)
        + _uint(4, m.receive_multiplier)
    )
    body = _header(MONITOR_MESSAGE_ID, m.sequence_counter, m.reflected_sequence_counter)
    body += _sub(2, robot) + _sub(3, mon) + _sub(4, conn)
    if m.ipo_position or m.session_state >= SessionState.COMMANDING_WAIT:
        ipo = (
            _joint_values(1, m.ipo_position)
            + _uint(10, m.client_command_mode)
            + _uint(11, m.overlay_type)
        )
        ipo += _double(12, m.tracking_performance)
        body += _sub(5, ipo)
    return _end_of(body) if version == 1 else body


def decode_monitor(buf: bytes) -> MonitorMessage:
    """Decode a monitoring message; :class:`MalformedMessage` if it is not one."""
    if len(buf) > MAX_MESSAGE_SIZE:
        raise MalformedMessage(f"{len(buf)} bytes exceeds {MAX_MESSAGE_SIZE}")
    f = parse(bytes(buf))
    seq, reflected = _check_header(f, MONITOR_MESSAGE_ID)
    robot, mon, conn, ipo = _msg(f, 2), _msg(f, 3), _msg(f, 4), _msg(f, 5)
    if not conn:
        raise MalformedMessage("missing connection info")
    ts = _msg(mon, 15)
    tracking = _one(ipo, 12, None, FIXED64)
    return MonitorMessage(
        sequence_counter=seq,
        reflected_sequence_counter=reflected,
        session_state=_enum(SessionState, _int(conn, 1), "session state"),
        quality=_enum(ConnectionQuality, _int(conn, 2), "quality"),
        send_period=_int(conn, 3, 1),
        receive_multiplier=_int(conn, 4, 1),
        number_of_joints=_int(robot, 1, 7, signed=True),
        safety_state=_int(robot, 2),
        operation_mode=_int(robot, 6),
        control_mode=_int(robot, 7),
        drive_states=tuple(int(v) for w, v in robot.get(5, []) if w == VARINT),
        measured_position=_doubles(mon, 1),
        measured_torque=_doubles(mon, 2),
        commanded_position=_doubles(mon, 3),
        commanded_torque=_doubles(mon, 4),
        external_torque=_doubles(mon, 5),
        timestamp_sec=_int(ts, 1),
        timestamp_nanosec=_int(ts, 2),
        ipo_position=_doubles(ipo, 1),
        client_command_mode=_enum(ClientCommandMode, _int(ipo, 10), "client command mode"),
        overlay_type=_int(ipo, 11),
        tracking_performance=0.0 if tracking is None else struct.unpack("<d", tracking)[0],
    )


def encode_command(cmd: CommandMessage, version: int = 1) -> bytes:
    """A command message (client → controller)."""
    data = _joint_values(1, cmd.joint_position)
    if cmd.joint_torque:
        data += _joint_values(3, cmd.joint_torque)
    body = _header(COMMAND_MESSAGE_ID, cmd.sequence_counter, cmd.reflected_sequence_counter) + _sub(
        2, data
    )
    return _end_of(body) if version == 1 else body


def decode_command(buf: bytes) -> CommandMessage:
    """Decode a command message; :class:`MalformedMessage` if it is not one."""
    if len(buf) > MAX_MESSAGE_SIZE:
        raise MalformedMessage(f"{len(buf)} bytes exceeds {MAX_MESSAGE_SIZE}")
    f = parse(bytes(buf))
    seq, reflected = _check_header(f, COMMAND_MESSAGE_ID)
    data = _msg(f, 2)
    return CommandMessage(seq, reflected, _doubles(data, 1), _doubles(data, 3))
