"""ATI Net F/T Raw Data Transfer (RDT) over UDP: request and record codec, counts ↔ SI.

From ``research/hardware_protocols.md`` §3.1: an 8-byte big-endian request (``0x1234``, command,
sample count) to UDP port 49152, answered by 36-byte big-endian records (RDT sequence, F/T
sequence, status, then Fx Fy Fz Tx Ty Tz in counts).  Force [N] = counts / counts_per_force,
torque [N·m] = counts / counts_per_torque (``cfgcpf`` / ``cfgcpt`` of the box).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np

from i2snake.errors import I2SnakeError

RDT_PORT = 49152
RDT_HEADER = 0x1234
CMD_STOP = 0x0000
CMD_START_REALTIME = 0x0002
CMD_START_BUFFERED = 0x0003
CMD_START_MULTI_UNIT = 0x0004
CMD_RESET_THRESHOLD_LATCH = 0x0041
CMD_SET_SOFTWARE_BIAS = 0x0042
COMMANDS = (
    CMD_STOP,
    CMD_START_REALTIME,
    CMD_START_BUFFERED,
    CMD_START_MULTI_UNIT,
    CMD_RESET_THRESHOLD_LATCH,
    CMD_SET_SOFTWARE_BIAS,
)

_REQUEST = struct.Struct(">HHI")
_RECORD = struct.Struct(">III6i")
REQUEST_SIZE = _REQUEST.size  # 8
RECORD_SIZE = _RECORD.size  # 36
INT32_MAX = 2**31 - 1


class MalformedPacket(I2SnakeError):
    """A datagram that is not an RDT request or record."""


@dataclass(frozen=True)
class Request:
    """An RDT request: ``command`` and ``sample_count`` (0 = stream forever)."""

    command: int
    sample_count: int = 0


@dataclass(frozen=True)
class Record:
    """One RDT record, values in counts."""

    rdt_sequence: int
    ft_sequence: int
    status: int
    counts: tuple[int, int, int, int, int, int]


def encode_request(r: Request) -> bytes:
    """8 bytes."""
    return _REQUEST.pack(RDT_HEADER, r.command, r.sample_count)


def decode_request(data: bytes) -> Request:
    """Decode a request; :class:`MalformedPacket` on a wrong size, header or command."""
    if len(data) != REQUEST_SIZE:
        raise MalformedPacket(f"RDT request must be {REQUEST_SIZE} bytes, got {len(data)}")
    header, cmd, count = _REQUEST.unpack(data)
    if header != RDT_HEADER or cmd not in COMMANDS:
        raise MalformedPacket(f"not an RDT request (header 0x{header:04X}, command 0x{cmd:04X})")
    return Request(cmd, count)


def encode_record(r: Record) -> bytes:
    """36 bytes."""
    return _RECORD.pack(
        r.rdt_sequence & 0xFFFFFFFF, r.ft_sequence & 0xFFFFFFFF, r.status, *r.counts
    )


def pack_record_into(
    buf: bytearray, offset: int, rdt_sequence: int, ft_sequence: int, status: int, counts: tuple
) -> None:
    """Write one record at ``offset`` of ``buf`` (a datagram of several, in buffered mode)."""
    _RECORD.pack_into(
        buf, offset, rdt_sequence & 0xFFFFFFFF, ft_sequence & 0xFFFFFFFF, status, *counts
    )


def iter_records(data: bytes):
    """The records of a datagram as ``(rdt_sequence, ft_sequence, status, fx, …, tz)`` tuples
    (the receive path: no objects per record); :class:`MalformedPacket` on a wrong size."""
    if not data or len(data) % RECORD_SIZE:
        raise MalformedPacket(
            f"RDT data must be a multiple of {RECORD_SIZE} bytes, got {len(data)}"
        )
    return _RECORD.iter_unpack(data)


def decode_records(data: bytes) -> list[Record]:
    """One or more back-to-back records (buffered mode); :class:`MalformedPacket` otherwise."""
    if not data or len(data) % RECORD_SIZE:
        raise MalformedPacket(
            f"RDT data must be a multiple of {RECORD_SIZE} bytes, got {len(data)}"
        )
    out = []
    for off in range(0, len(data), RECORD_SIZE):
        seq, ft_seq, status, *counts = _RECORD.unpack_from(data, off)
        out.append(Record(seq, ft_seq, status, tuple(counts)))
    return out


@dataclass(frozen=True)
class Scale:
    """Counts per unit of the box (``cfgcpf``, ``cfgcpt``)."""

    counts_per_force: float = 1_000_000.0
    counts_per_torque: float = 1_000_000.0

    def to_wrench(self, counts: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray]:
        """Counts → (force [N], torque [N·m])."""
        c = np.asarray(counts, dtype=float)
        return c[:3] / self.counts_per_force, c[3:] / self.counts_per_torque

    def to_counts(
        self, force: np.ndarray, torque: np.ndarray
    ) -> tuple[int, int, int, int, int, int]:
        """(force [N], torque [N·m]) → counts (saturated to INT32)."""
        v = np.concatenate(
            [np.asarray(force) * self.counts_per_force, np.asarray(torque) * self.counts_per_torque]
        )
        return tuple(int(max(-INT32_MAX, min(INT32_MAX, round(x)))) for x in v)  # type: ignore[return-value]
