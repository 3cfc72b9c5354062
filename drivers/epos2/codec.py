"""EPOS2 / CiA 402 codec: CAN frames ↔ dataclasses, counts ↔ SI.  No bus, no threads.

Values are from the maxon EPOS firmware specification and the EPOS2 object dictionary as
collected in ``research/hardware_protocols.md`` §1 (COB-IDs §1.1, controlword/statusword §1.3,
modes §1.4, objects §1.5, homing §1.6, EMCY §1.7).
"""

from __future__ import annotations

import enum
import math
import struct
from dataclasses import dataclass

from i2snake.config.hardware import Epos2Axis
from i2snake.errors import I2SnakeError

# --- COB-IDs (CiA 301 predefined connection set) ------------------------------------------
COB_NMT = 0x000
COB_SYNC = 0x080
COB_EMCY = 0x080  # + node id
COB_TPDO = (0x180, 0x280, 0x380, 0x480)  # + node id
COB_RPDO = (0x200, 0x300, 0x400, 0x500)  # + node id
COB_SDO_TX = 0x580  # server → client, + node id
COB_SDO_RX = 0x600  # client → server, + node id
COB_HEARTBEAT = 0x700  # + node id

PDO_NOT_VALID = 0x8000_0000
RTR_NOT_ALLOWED = 0x4000_0000

#: The streaming PDOs: RxPDO1 carries the set-point, TxPDO1 the feedback (SYNC-triggered).
STREAM_RPDO = 1
STREAM_TPDO = 1
TRANSMISSION_SYNC = 1  #: send a TxPDO on every SYNC
TRANSMISSION_EVENT = 255  #: apply an RxPDO as soon as it arrives

# --- NMT ------------------------------------------------------------------------------------
NMT_START = 0x01
NMT_STOP = 0x02
NMT_PRE_OPERATIONAL = 0x80
NMT_RESET_NODE = 0x81
NMT_RESET_COMMUNICATION = 0x82
HEARTBEAT_STATES = {0x00: "BOOTUP", 0x04: "STOPPED", 0x05: "OPERATIONAL", 0x7F: "PRE-OPERATIONAL"}

# --- object indices ---------------------------------------------------------------------------
OD_IDENTITY = 0x1018  #: identity object; sub 4 = serial number (CiA 301)
OD_IDENTITY_SERIAL = 4
OD_ERROR_REGISTER = 0x1001
OD_CONSUMER_HEARTBEAT = 0x1016
OD_PRODUCER_HEARTBEAT = 0x1017
OD_POSITION_MODE_SETPOINT = 0x2062  #: Position Mode (-1) set value [qc]
OD_HOMING_CURRENT_THRESHOLD = 0x2080  #: [mA]
OD_HOME_POSITION = 0x2081  #: [qc]
OD_FOLLOWING_ERROR_ACTUAL = 0x20F4
OD_ENCODER = 0x2210  #: :1 pulse number per turn
OD_CONTROLWORD = 0x6040
OD_STATUSWORD = 0x6041
OD_MODES_OF_OPERATION = 0x6060
OD_MODES_DISPLAY = 0x6061
OD_POSITION_ACTUAL = 0x6064
OD_MAX_FOLLOWING_ERROR = 0x6065
OD_VELOCITY_ACTUAL = 0x606C  #: [rpm]
OD_CURRENT_ACTUAL = 0x6078  #: [mA], INT16
OD_TARGET_POSITION = 0x607A
OD_HOME_OFFSET = 0x607C
OD_SOFTWARE_LIMITS = 0x607D
OD_MAX_PROFILE_VELOCITY = 0x607F  #: [rpm]
OD_QUICK_STOP_DECELERATION = 0x6085  #: [rpm/s]
OD_HOMING_METHOD = 0x6098
OD_HOMING_SPEEDS = 0x6099  #: :1 switch search, :2 zero search [rpm]
OD_HOMING_ACCELERATION = 0x609A  #: [rpm/s]
OD_MOTOR_DATA = 0x6410  #: :1 continuous current limit [mA]
OD_SUPPORTED_DRIVE_MODES = 0x6502

#: (index, subindex, bits) mapped into the streaming PDOs
RPDO_MAPPING = ((OD_CONTROLWORD, 0, 16), (OD_POSITION_MODE_SETPOINT, 0, 32))
TPDO_MAPPING = ((OD_STATUSWORD, 0, 16), (OD_POSITION_ACTUAL, 0, 32), (OD_CURRENT_ACTUAL, 0, 16))

# --- modes of operation (0x6060) ------------------------------------------------------------
MODE_PROFILE_POSITION = 1
MODE_PROFILE_VELOCITY = 3
MODE_HOMING = 6
MODE_INTERPOLATED_POSITION = 7
MODE_POSITION = -1  #: maxon Position Mode: set value in 0x2062, no profile, no handshake
MODE_VELOCITY = -2
MODE_CURRENT = -3

HOMING_CURRENT_POSITIVE = -3  #: current threshold, positive speed (hard stop)
HOMING_CURRENT_NEGATIVE = -4  #: current threshold, negative speed (hard stop)

# --- controlword (0x6040) -------------------------------------------------------------------
CW_DISABLE_VOLTAGE = 0x0000
CW_QUICK_STOP = 0x0002
CW_SHUTDOWN = 0x0006
CW_SWITCH_ON = 0x0007
CW_ENABLE_OPERATION = 0x000F
CW_FAULT_RESET = 0x0080  #: acts on the rising edge of bit 7
CW_HOMING_START = 0x001F  #: enable operation + bit 4 (homing operation start)
CW_BIT_HALT = 0x0100

# --- statusword (0x6041) --------------------------------------------------------------------
SW_READY_TO_SWITCH_ON = 1 << 0
SW_SWITCHED_ON = 1 << 1
SW_OPERATION_ENABLED = 1 << 2
SW_FAULT = 1 << 3
SW_VOLTAGE_ENABLED = 1 << 4
SW_QUICK_STOP = 1 << 5
SW_SWITCH_ON_DISABLED = 1 << 6
SW_OFFSET_CURRENT_MEASURED = 1 << 8  #: maxon-specific
SW_REMOTE = 1 << 9
SW_TARGET_REACHED = 1 << 10
SW_INTERNAL_LIMIT = 1 << 11
SW_HOMING_ATTAINED = 1 << 12  #: in homing mode
SW_HOMING_ERROR = 1 << 13  #: in homing mode
SW_FOLLOWING_ERROR = 1 << 13  #: in position modes
SW_HOMED = 1 << 15  #: position referenced to home


class State402(enum.Enum):
    """CiA 402 power states (EPOS Refresh / Measure-init read as SWITCHED_ON)."""

    NOT_READY_TO_SWITCH_ON = "NOT READY TO SWITCH ON"
    SWITCH_ON_DISABLED = "SWITCH ON DISABLED"
    READY_TO_SWITCH_ON = "READY TO SWITCH ON"
    SWITCHED_ON = "SWITCHED ON"
    OPERATION_ENABLED = "OPERATION ENABLED"
    QUICK_STOP_ACTIVE = "QUICK STOP ACTIVE"
    FAULT_REACTION_ACTIVE = "FAULT REACTION ACTIVE"
    FAULT = "FAULT"


#: (mask, value, state) — CiA 402 table, checked in order
_STATE_PATTERNS = (
    (0x4F, 0x00, State402.NOT_READY_TO_SWITCH_ON),
    (0x4F, 0x40, State402.SWITCH_ON_DISABLED),
    (0x6F, 0x21, State402.READY_TO_SWITCH_ON),
    (0x6F, 0x23, State402.SWITCHED_ON),
    (0x6F, 0x27, State402.OPERATION_ENABLED),
    (0x6F, 0x07, State402.QUICK_STOP_ACTIVE),
    (0x4F, 0x0F, State402.FAULT_REACTION_ACTIVE),
    (0x4F, 0x08, State402.FAULT),
)

#: The EPOS statusword (low 7 bits) of each state as the emulator reports it.
STATUSWORD_OF_STATE = {
    State402.NOT_READY_TO_SWITCH_ON: 0x0000,
    State402.SWITCH_ON_DISABLED: 0x0040,
    State402.READY_TO_SWITCH_ON: 0x0021,
    State402.SWITCHED_ON: 0x0023,
    State402.OPERATION_ENABLED: 0x0037,
    State402.QUICK_STOP_ACTIVE: 0x0017,
    State402.FAULT_REACTION_ACTIVE: 0x001F,
    State402.FAULT: 0x0008,
}


def decode_state(statusword: int) -> State402:
    """The CiA 402 state a statusword reports."""
    for mask, value, state in _STATE_PATTERNS:
        if statusword & mask == value:
            return state
    return State402.NOT_READY_TO_SWITCH_ON


class Command402(enum.Enum):
    """Device-control commands decoded from a controlword (CiA 402 table)."""

    DISABLE_VOLTAGE = "disable voltage"
    QUICK_STOP = "quick stop"
    SHUTDOWN = "shutdown"
    SWITCH_ON = "switch on"
    ENABLE_OPERATION = "enable operation"
    FAULT_RESET = "fault reset"


def decode_command(controlword: int, previous: int = 0) -> Command402:
    """The device-control command of ``controlword`` (``previous`` for the fault-reset edge)."""
    if controlword & 0x80 and not previous & 0x80:
        return Command402.FAULT_RESET
    if controlword & 0x02 == 0:
        return Command402.DISABLE_VOLTAGE
    if controlword & 0x06 == 0x02:
        return Command402.QUICK_STOP
    if controlword & 0x0F == 0x06 or controlword & 0x07 == 0x06:
        return Command402.SHUTDOWN
    if controlword & 0x0F == 0x07:
        return Command402.SWITCH_ON
    return Command402.ENABLE_OPERATION


# --- EMCY -----------------------------------------------------------------------------------
EMCY_ERRORS = {
    0x0000: "no error",
    0x1000: "generic error",
    0x2310: "over-current",
    0x3210: "over-voltage",
    0x3220: "under-voltage",
    0x4210: "over-temperature",
    0x5113: "logic supply voltage too low",
    0x5114: "output stage supply voltage too low",
    0x6100: "internal software error",
    0x6320: "software parameter error",
    0x7320: "position sensor error",
    0x8110: "CAN overrun (objects lost)",
    0x8111: "CAN overrun",
    0x8120: "CAN passive mode",
    0x8130: "heartbeat / life guard error",
    0x8150: "CAN transmit COB-ID collision",
    0x81FD: "CAN bus off",
    0x81FE: "CAN Rx queue overflow",
    0x81FF: "CAN Tx queue overflow",
    0x8210: "CAN PDO length error",
    0x8611: "following error",
    0xFF01: "Hall sensor error",
    0xFF02: "index processing error",
    0xFF03: "encoder resolution error",
    0xFF04: "Hall sensor not found",
    0xFF06: "negative limit switch error",
    0xFF07: "positive limit switch error",
    0xFF08: "Hall angle detection error",
    0xFF09: "software position limit error",
    0xFF0A: "position sensor breach",
    0xFF0B: "system overloaded",
    0xFF0C: "interpolated position mode error",
    0xFF0D: "auto tuning identification error",
    0xFF0F: "gear scaling factor error",
    0xFF10: "controller gain error",
    0xFF11: "main sensor direction error",
    0xFF12: "auxiliary sensor direction error",
}

EMCY_FOLLOWING_ERROR = 0x8611
EMCY_HEARTBEAT = 0x8130
EMCY_OVER_CURRENT = 0x2310


class MalformedFrame(I2SnakeError):
    """A CAN frame whose length or content does not fit its COB-ID."""


def emcy_name(code: int) -> str:
    """The EPOS2 name of an EMCY error code (``unknown error 0x....`` otherwise)."""
    return EMCY_ERRORS.get(code, f"unknown error 0x{code:04X}")


@dataclass(frozen=True)
class Emcy:
    """An emergency frame: error code, error register (0x1001) and the manufacturer bytes."""

    code: int
    register: int
    data: bytes = b"\0" * 5

    @property
    def name(self) -> str:
        """Human name of the error."""
        return emcy_name(self.code)

    @property
    def is_reset(self) -> bool:
        """True for an "error reset / no error" frame (code 0x00xx)."""
        return self.code & 0xFF00 == 0


def encode_emcy(e: Emcy) -> bytes:
    """The 8 data bytes of an EMCY frame."""
    return struct.pack("<HB5s", e.code, e.register, e.data)


def decode_emcy(data: bytes) -> Emcy:
    """Decode an EMCY frame; raise :class:`MalformedFrame` unless it has 8 bytes."""
    if len(data) != 8:
        raise MalformedFrame(f"EMCY must have 8 data bytes, got {len(data)}")
    code, register, rest = struct.unpack("<HB5s", bytes(data))
    return Emcy(code, register, rest)


def decode_heartbeat(data: bytes) -> int:
    """The NMT state byte of a heartbeat / boot-up frame."""
    if len(data) != 1 or data[0] & 0x7F not in HEARTBEAT_STATES:
        raise MalformedFrame(
            f"heartbeat must be 1 byte with a known state, got {bytes(data).hex()}"
        )
    return data[0] & 0x7F


# --- streaming PDOs -------------------------------------------------------------------------
_RPDO = struct.Struct("<Hi")
_TPDO = struct.Struct("<Hih")


@dataclass(frozen=True)
class SetPoint:
    """RxPDO1: controlword and Position Mode set value [qc]."""

    controlword: int
    position: int


@dataclass(frozen=True)
class Feedback:
    """TxPDO1: statusword, position actual [qc] and current actual [mA]."""

    statusword: int
    position: int
    current: int


def encode_setpoint(s: SetPoint) -> bytes:
    """Pack RxPDO1 (6 bytes)."""
    return _RPDO.pack(s.controlword & 0xFFFF, clamp_int32(s.position))


def decode_setpoint(data: bytes) -> SetPoint:
    """Unpack RxPDO1; :class:`MalformedFrame` if it is not 6 bytes."""
    if len(data) != _RPDO.size:
        raise MalformedFrame(f"set-point PDO must have {_RPDO.size} bytes, got {len(data)}")
    return SetPoint(*_RPDO.unpack(bytes(data)))


def encode_feedback(f: Feedback) -> bytes:
    """Pack TxPDO1 (8 bytes)."""
    return _TPDO.pack(
        f.statusword & 0xFFFF, clamp_int32(f.position), max(-32768, min(32767, f.current))
    )


def decode_feedback(data: bytes) -> Feedback:
    """Unpack TxPDO1; :class:`MalformedFrame` if it is not 8 bytes."""
    if len(data) != _TPDO.size:
        raise MalformedFrame(f"feedback PDO must have {_TPDO.size} bytes, got {len(data)}")
    return Feedback(*_TPDO.unpack(bytes(data)))


def clamp_int32(v: int) -> int:
    """Saturate to the INT32 range of EPOS positions."""
    return max(-(2**31), min(2**31 - 1, int(v)))


def mapping_entry(index: int, subindex: int, bits: int) -> int:
    """The UNSIGNED32 value of a PDO mapping entry (0x16xx / 0x1Axx)."""
    return (index << 16) | (subindex << 8) | bits


# --- units at the edge ----------------------------------------------------------------------
MILLIAMPS_PER_AMP = 1000.0
SECONDS_PER_MINUTE = 60.0


@dataclass(frozen=True)
class AxisScale:
    """Joint [rad] ↔ drive units [qc, rpm] of one axis.

    ``joint = offset + sign · qc / counts_per_rad``.
    """

    counts_per_rad: float
    sign: int = 1
    offset: float = 0.0
    motor_turns_per_rad: float = 1.0

    @classmethod
    def of(cls, axis: Epos2Axis) -> AxisScale:
        """The scale of a configured axis."""
        return cls(axis.counts_per_rad, axis.sign, axis.offset, axis.motor_turns_per_rad)

    def to_counts(self, q: float) -> int:
        """Joint angle [rad] → position [qc] (rounded)."""
        return clamp_int32(round(self.sign * (q - self.offset) * self.counts_per_rad))

    def to_rad(self, counts: int) -> float:
        """Position [qc] → joint angle [rad]."""
        return self.offset + self.sign * counts / self.counts_per_rad

    def span_counts(self, dq: float) -> int:
        """A joint distance [rad] as a (positive) number of qc."""
        return math.ceil(abs(dq) * self.counts_per_rad)

    def to_rpm(self, speed: float) -> int:
        """Joint speed [rad/s] → motor speed [rpm] (positive)."""
        return max(1, round(abs(speed) * self.motor_turns_per_rad * SECONDS_PER_MINUTE))

    def rpm_to_rad_per_s(self, rpm: float) -> float:
        """Motor speed [rpm] → joint speed [rad/s] (with the axis sign)."""
        return self.sign * rpm / SECONDS_PER_MINUTE / self.motor_turns_per_rad


def amps(milliamps: float) -> float:
    """[mA] → [A]."""
    return milliamps / MILLIAMPS_PER_AMP


def milliamps(a: float) -> int:
    """[A] → [mA] (rounded)."""
    return round(a * MILLIAMPS_PER_AMP)
