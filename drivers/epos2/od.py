"""The EPOS2 object dictionary, written from the protocol facts (not from a vendor EDS).

Only the objects this driver and its emulator use, with the types, access rights and defaults
of the EPOS2 (``research/hardware_protocols.md`` §1.2, §1.5).  Both sides build it: the driver's
``RemoteNode`` (so SDO values are typed) and the emulator's ``LocalNode`` (so it answers SDOs).
"""

from __future__ import annotations

from typing import Any

from i2snake.drivers._optional import require
from i2snake.drivers.epos2 import codec as c

# CiA 301 data type codes
BOOLEAN, INTEGER8, INTEGER16, INTEGER32 = 0x1, 0x2, 0x3, 0x4
UNSIGNED8, UNSIGNED16, UNSIGNED32 = 0x5, 0x6, 0x7

DEVICE_TYPE_SERVO_402 = 0x0002_0192  #: CiA 402 servo drive
VENDOR_MAXON = 0x0000_00FB
#: bits of 0x6502 (CiA 402): pp, pv, hm, ip, plus maxon's position/velocity/current modes
SUPPORTED_DRIVE_MODES = (
    (1 << 0) | (1 << 2) | (1 << 5) | (1 << 6) | (1 << 16) | (1 << 17) | (1 << 18)
)


def _var(
    od_mod: Any,
    name: str,
    index: int,
    sub: int,
    dtype: int,
    access: str,
    default: int | None,
    pdo: bool = False,
) -> Any:
    v = od_mod.ODVariable(name, index, sub)
    v.data_type, v.access_type, v.default, v.pdo_mappable = dtype, access, default, pdo
    return v


def build_object_dictionary(node_id: int, serial: int | None = None) -> Any:
    """A ``canopen.ObjectDictionary`` of one EPOS2 at ``node_id`` (identity serial number
    0x1018:4 = ``serial``, default the node id; only the emulator's answers use it)."""
    canopen = require("canopen")
    odm = canopen.objectdictionary
    od = odm.ObjectDictionary()
    od.node_id = node_id

    def var(name, index, dtype, access, default=None, pdo=False):
        od.add_object(_var(odm, name, index, 0, dtype, access, default, pdo))

    def rec(name, index, members):
        r = odm.ODRecord(name, index)
        for sub, (mname, dtype, access, default, *pdo) in members.items():
            r.add_member(_var(odm, mname, index, sub, dtype, access, default, bool(pdo and pdo[0])))
        od.add_object(r)

    # communication profile (CiA 301)
    var("Device type", 0x1000, UNSIGNED32, "ro", DEVICE_TYPE_SERVO_402)
    var("Error register", c.OD_ERROR_REGISTER, UNSIGNED8, "ro", 0, True)
    var("COB-ID SYNC", 0x1005, UNSIGNED32, "rw", c.COB_SYNC)
    rec(
        "Store parameters",
        0x1010,
        {
            0: ("Highest sub-index", UNSIGNED8, "ro", 1),
            1: ("Save all parameters", UNSIGNED32, "rw", 1),
        },
    )
    var("COB-ID EMCY", 0x1014, UNSIGNED32, "rw", c.COB_EMCY + node_id)
    rec(
        "Consumer heartbeat time",
        c.OD_CONSUMER_HEARTBEAT,
        {
            0: ("Number of entries", UNSIGNED8, "ro", 2),
            1: ("Consumer heartbeat time 1", UNSIGNED32, "rw", 0),
            2: ("Consumer heartbeat time 2", UNSIGNED32, "rw", 0),
        },
    )
    var("Producer heartbeat time", c.OD_PRODUCER_HEARTBEAT, UNSIGNED16, "rw", 0)
    rec(
        "Identity",
        0x1018,
        {
            0: ("Number of entries", UNSIGNED8, "ro", 4),
            1: ("Vendor-ID", UNSIGNED32, "ro", VENDOR_MAXON),
            2: ("Product code", UNSIGNED32, "ro", 0x0000_0000),
            3: ("Revision number", UNSIGNED32, "ro", 0x2122_0000),
            4: ("Serial number", UNSIGNED32, "ro", node_id if serial is None else serial),
        },
    )
    # PDOs: EPOS2 defaults (RxPDO1..4 valid, event-driven; TxPDO1 valid, 2..4 disabled)
    rpdo_default_maps = (
        (c.OD_CONTROLWORD,),
        (c.OD_CONTROLWORD, c.OD_MODES_OF_OPERATION),
        (c.OD_CONTROLWORD, c.OD_TARGET_POSITION),
        (c.OD_CONTROLWORD, 0x60FF),
    )
    tpdo_default_maps = (
        (c.OD_STATUSWORD,),
        (c.OD_STATUSWORD, c.OD_MODES_DISPLAY),
        (c.OD_STATUSWORD, c.OD_POSITION_ACTUAL),
        (c.OD_STATUSWORD, c.OD_VELOCITY_ACTUAL),
    )
    bits = {
        c.OD_CONTROLWORD: 16,
        c.OD_STATUSWORD: 16,
        c.OD_MODES_OF_OPERATION: 8,
        c.OD_MODES_DISPLAY: 8,
    }
    for n in range(4):
        rec(
            f"Receive PDO {n + 1} parameter",
            0x1400 + n,
            {
                0: ("Highest sub-index", UNSIGNED8, "ro", 2),
                1: ("COB-ID", UNSIGNED32, "rw", c.COB_RPDO[n] + node_id),
                2: ("Transmission type", UNSIGNED8, "rw", c.TRANSMISSION_EVENT),
            },
        )
        entries = {0: ("Number of mapped objects", UNSIGNED8, "rw", len(rpdo_default_maps[n]))}
        for k in range(8):
            idx = rpdo_default_maps[n][k] if k < len(rpdo_default_maps[n]) else 0
            entries[k + 1] = (
                f"Mapping {k + 1}",
                UNSIGNED32,
                "rw",
                c.mapping_entry(idx, 0, bits.get(idx, 32)) if idx else 0,
            )
        rec(f"Receive PDO {n + 1} mapping", 0x1600 + n, entries)
        cob = c.COB_TPDO[n] + node_id | c.RTR_NOT_ALLOWED | (0 if n == 0 else c.PDO_NOT_VALID)
        rec(
            f"Transmit PDO {n + 1} parameter",
            0x1800 + n,
            {
                0: ("Highest sub-index", UNSIGNED8, "ro", 3),
                1: ("COB-ID", UNSIGNED32, "rw", cob),
                2: ("Transmission type", UNSIGNED8, "rw", c.TRANSMISSION_EVENT),
                3: ("Inhibit time", UNSIGNED16, "rw", 10),
            },
        )
        entries = {0: ("Number of mapped objects", UNSIGNED8, "rw", len(tpdo_default_maps[n]))}
        for k in range(8):
            idx = tpdo_default_maps[n][k] if k < len(tpdo_default_maps[n]) else 0
            entries[k + 1] = (
                f"Mapping {k + 1}",
                UNSIGNED32,
                "rw",
                c.mapping_entry(idx, 0, bits.get(idx, 32)) if idx else 0,
            )
        rec(f"Transmit PDO {n + 1} mapping", 0x1A00 + n, entries)

    # manufacturer objects (maxon)
    var("Position mode setting value", c.OD_POSITION_MODE_SETPOINT, INTEGER32, "rw", 0, True)
    var("Current threshold for homing mode", c.OD_HOMING_CURRENT_THRESHOLD, UNSIGNED16, "rw", 500)
    var("Home position", c.OD_HOME_POSITION, INTEGER32, "rw", 0)
    var("Following error actual value", c.OD_FOLLOWING_ERROR_ACTUAL, INTEGER16, "ro", 0, True)
    rec(
        "Encoder 1",
        c.OD_ENCODER,
        {
            0: ("Number of entries", UNSIGNED8, "ro", 2),
            1: ("Pulse number", UNSIGNED32, "rw", 500),
            2: ("Position sensor type", UNSIGNED16, "rw", 1),
        },
    )
    # device profile (CiA 402)
    var("Controlword", c.OD_CONTROLWORD, UNSIGNED16, "rw", 0, True)
    var("Statusword", c.OD_STATUSWORD, UNSIGNED16, "ro", None, True)
    var(
        "Modes of operation", c.OD_MODES_OF_OPERATION, INTEGER8, "rw", c.MODE_PROFILE_POSITION, True
    )
    var("Modes of operation display", c.OD_MODES_DISPLAY, INTEGER8, "ro", None, True)
    var("Position demand value", 0x6062, INTEGER32, "ro", None, True)
    var("Position actual value", c.OD_POSITION_ACTUAL, INTEGER32, "ro", None, True)
    var("Max following error", c.OD_MAX_FOLLOWING_ERROR, UNSIGNED32, "rw", 2000)
    var("Velocity actual value", c.OD_VELOCITY_ACTUAL, INTEGER32, "ro", None, True)
    var("Current actual value", c.OD_CURRENT_ACTUAL, INTEGER16, "ro", None, True)
    var("Target position", c.OD_TARGET_POSITION, INTEGER32, "rw", 0, True)
    var("Home offset", c.OD_HOME_OFFSET, INTEGER32, "rw", 0)
    rec(
        "Software position limit",
        c.OD_SOFTWARE_LIMITS,
        {
            0: ("Number of entries", UNSIGNED8, "ro", 2),
            1: ("Min position limit", INTEGER32, "rw", -(2**31)),
            2: ("Max position limit", INTEGER32, "rw", 2**31 - 1),
        },
    )
    var("Max profile velocity", c.OD_MAX_PROFILE_VELOCITY, UNSIGNED32, "rw", 25000)
    var("Target velocity", 0x60FF, INTEGER32, "rw", 0, True)
    var("Quick stop deceleration", c.OD_QUICK_STOP_DECELERATION, UNSIGNED32, "rw", 10000)
    var("Homing method", c.OD_HOMING_METHOD, INTEGER8, "rw", 7)
    rec(
        "Homing speeds",
        c.OD_HOMING_SPEEDS,
        {
            0: ("Number of entries", UNSIGNED8, "ro", 2),
            1: ("Speed for switch search", UNSIGNED32, "rw", 100),
            2: ("Speed for zero search", UNSIGNED32, "rw", 10),
        },
    )
    var("Homing acceleration", c.OD_HOMING_ACCELERATION, UNSIGNED32, "rw", 1000)
    rec(
        "Motor data",
        c.OD_MOTOR_DATA,
        {
            0: ("Number of entries", UNSIGNED8, "ro", 4),
            1: ("Continuous current limit", UNSIGNED16, "rw", 10000),
            2: ("Output current limit", UNSIGNED16, "rw", 25000),
            3: ("Pole pair number", UNSIGNED8, "rw", 1),
            4: ("Max motor speed", UNSIGNED32, "rw", 25000),
        },
    )
    var(
        "Supported drive modes", c.OD_SUPPORTED_DRIVE_MODES, UNSIGNED32, "ro", SUPPORTED_DRIVE_MODES
    )
    return od
