"""CAN bus load of the EPOS2 streaming scheme (pure arithmetic, no bus needed).

Per control cycle each bus carries one SYNC (0 data bytes), and per axis one RxPDO
(controlword + position set-point 0x2062: 6 bytes) and one TxPDO (statusword + position actual +
current actual: 8 bytes).  Heartbeats (1 byte) come from every drive and from the driver itself.

A CAN 2.0A data frame with ``n`` data bytes is ``47 + 8n`` bits (SOF 1, identifier 11, RTR 1,
IDE 1, r0 1, DLC 4, data 8n, CRC 15, CRC delimiter 1, ACK 2, EOF 7, intermission 3).  Bit
stuffing covers the ``34 + 8n`` bits from SOF to the end of the CRC; in the worst case one stuff
bit follows every four bits after the first: ``⌊(34 + 8n − 1) / 4⌋`` (Davis et al., "Controller
Area Network (CAN) schedulability analysis: refuted, revisited and revised", Real-Time Systems
35, 2007).  So 8 bytes: 111 + 24 = 135 bits; 6 bytes: 95 + 20 = 115; 1 byte: 55 + 10 = 65;
0 bytes: 47 + 8 = 55.
"""

from __future__ import annotations

from dataclasses import dataclass

RPDO_BYTES = 6  #: controlword (2) + position mode set-point 0x2062 (4)
TPDO_BYTES = 8  #: statusword (2) + position actual 0x6064 (4) + current actual 0x6078 (2)
SYNC_BYTES = 0
HEARTBEAT_BYTES = 1


def frame_bits(n_bytes: int, *, worst_case_stuffing: bool = True) -> int:
    """Bits on the wire of one CAN 2.0A frame with ``n_bytes`` data bytes (with intermission)."""
    if not 0 <= n_bytes <= 8:
        raise ValueError(f"a classic CAN frame carries 0–8 data bytes, got {n_bytes}")
    bits = 47 + 8 * n_bytes
    if worst_case_stuffing:
        bits += (34 + 8 * n_bytes - 1) // 4
    return bits


@dataclass(frozen=True)
class BusLoad:
    """The load of one bus.

    Attributes:
        name: Bus name.
        axes: Number of drives on it.
        rate: Cycle rate [Hz].
        bitrate: [bit/s].
        frames_per_cycle: SYNC + RxPDOs + TxPDOs.
        bits_per_cycle: Their worst-case bits.
        heartbeat_bits_per_s: Heartbeats of the drives and of the driver(s) [bit/s].
        load: Fraction of the bit rate used (0..1).
        cycle_time: Time the bus is busy per cycle [s].
        max_rate: Highest cycle rate at 100 % load [Hz].
    """

    name: str
    axes: int
    rate: float
    bitrate: float
    frames_per_cycle: int
    bits_per_cycle: int
    heartbeat_bits_per_s: float
    load: float
    cycle_time: float
    max_rate: float


def bus_load(
    name: str,
    axes: int,
    *,
    rate: float = 100.0,
    bitrate: float = 1_000_000.0,
    heartbeat_period: float = 0.010,
    masters: int = 1,
) -> BusLoad:
    """Worst-case load of one bus carrying ``axes`` EPOS2 drives streamed at ``rate``.

    Args:
        name: Bus name (for the report).
        axes: Drives on the bus.
        rate: Set-point / SYNC rate [Hz].
        bitrate: Bus bit rate [bit/s].
        heartbeat_period: Producer heartbeat period of drives and driver [s] (0: none).
        masters: Driver heartbeats on the bus (one per axis group).
    """
    rpdo, tpdo, sync = frame_bits(RPDO_BYTES), frame_bits(TPDO_BYTES), frame_bits(SYNC_BYTES)
    per_cycle = sync + axes * (rpdo + tpdo)
    hb = (
        0.0
        if heartbeat_period <= 0
        else (axes + masters) * frame_bits(HEARTBEAT_BYTES) / heartbeat_period
    )
    load = (per_cycle * rate + hb) / bitrate
    return BusLoad(
        name=name,
        axes=axes,
        rate=rate,
        bitrate=bitrate,
        frames_per_cycle=1 + 2 * axes,
        bits_per_cycle=per_cycle,
        heartbeat_bits_per_s=hb,
        load=load,
        cycle_time=per_cycle / bitrate,
        max_rate=max(0.0, (bitrate - hb) / per_cycle),  # 0: the heartbeats alone fill it
    )


def hardware_bus_loads(hw) -> list[BusLoad]:
    """The load of each bus of a hardware file (:class:`~i2snake.config.hardware.Hardware`),
    as its groups use it.

    On a bus, the first group (``snake``, then the instruments in the file's order) sends the
    SYNC at its ``rate``, and every drive on the bus answers each SYNC with its TxPDO; each
    group sends its drives' RxPDOs at its own ``rate``, and each drive and each group's driver
    its heartbeat at the group's ``heartbeat_period``.  A bus no group uses carries nothing.
    ``rate`` and ``bits_per_cycle`` are per SYNC cycle (a group at another rate adds its share
    of RxPDOs); ``max_rate`` is the SYNC rate at 100 % load with every group's rate scaled
    with it, the heartbeats unchanged.
    """
    rpdo, tpdo, sync = frame_bits(RPDO_BYTES), frame_bits(TPDO_BYTES), frame_bits(SYNC_BYTES)
    out = []
    for bus_name, bus in hw.can_buses.items():
        groups = [g for g in hw.groups().values() if g.bus == bus_name]
        axes = sum(len(g.axes) for g in groups)
        if not groups:
            out.append(BusLoad(bus_name, 0, 0.0, float(bus.bitrate), 0, 0, 0.0, 0.0, 0.0, 0.0))
            continue
        rate = groups[0].rate  # the SYNC producer's
        cyclic = sync * rate + sum(len(g.axes) * (tpdo * rate + rpdo * g.rate) for g in groups)
        hb = sum(
            (len(g.axes) + 1) * frame_bits(HEARTBEAT_BYTES) / g.heartbeat_period for g in groups
        )
        per_cycle = cyclic / rate
        out.append(
            BusLoad(
                name=bus_name,
                axes=axes,
                rate=rate,
                bitrate=float(bus.bitrate),
                frames_per_cycle=1 + axes + round(sum(len(g.axes) * g.rate for g in groups) / rate),
                bits_per_cycle=round(per_cycle),
                heartbeat_bits_per_s=hb,
                load=(cyclic + hb) / bus.bitrate,
                cycle_time=per_cycle / bus.bitrate,
                max_rate=max(0.0, (bus.bitrate - hb) / per_cycle),
            )
        )
    return out
