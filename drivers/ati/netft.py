"""The ATI Net F/T box as a ``ForceSensor`` (RDT over UDP).

A receive thread keeps every valid record since the last block read in a bounded queue
(:data:`QUEUE_RECORDS`; beyond it the oldest are dropped and counted): ``read_block`` hands
them out, ``read`` the newest.  Each read first takes what waits in the socket itself (the
thread may be held off by the interpreter lock while fresh records wait).  Real-time
streaming (RDT 0x0002) carries one record per datagram, buffered streaming (0x0003,
``rdt_buffer`` > 1) several back to back.

Sequence gaps (``rdt_sequence`` jumps) are lost records, counted; a repeated or older record,
or a jump of more than ``MAX_GAP``, is dropped — until ``RESYNC_AFTER`` records in a row say
the box's counter really restarted, and the thread follows the new sequence (one bogus record
ahead must not make it drop every real one after it).  Malformed datagrams are dropped and
counted.

Record times: the box stamps nothing, but its records come at ``rdt_rate`` (ATI: elapsed time
= RDT sequence / RDT rate), so record ``n`` of the stream was taken at ``t₀ + n/rdt_rate``,
``t₀`` from the least-delayed arrival (:class:`~i2snake.drivers._net.StreamClock`).  The
records of a datagram, or of a burst the thread took late (the interpreter lock, a stalled
network), keep their times and spacing instead of sharing one receive time — late records
are old records, and a block of them is stale.  If the records prove another rate than
``rdt_rate`` (the least-delayed ones drift steadily away from their times, about 2 s to tell),
every read raises a ``DeviceFault`` that gives the rate measured.

A record is ``saturated`` when the box reports a non-zero status (the status word latches
errors, gauge saturation among them) or when any component reaches the sensor's rated range —
the admittance controller switches off on it.  :meth:`NetFtSensor.device_bias` sends RDT
command 0x0042 (the box's software bias); :meth:`~i2snake.backends.base.ForceSensor.set_bias`
is the host-side bias.
"""

from __future__ import annotations

import logging
import select
import socket
import threading
import time
from dataclasses import dataclass

import numpy as np
from i2snake.drivers._net import SequenceFollower, StreamClock, resolve_udp
from i2snake.drivers.ati import rdt

from i2snake.backends.base import DeviceFault, ForceSensor, Wrench, WrenchBlock
from i2snake.config.hardware import NetFt

log = logging.getLogger(__name__)

RECEIVE_TIMEOUT = 0.1  #: [s]
START_RETRIES = 10  #: UDP may drop the start request (as the ROS driver does)
MAX_GAP = 1 << 16  #: [records] a larger jump of rdt_sequence (9 s at 7 kHz) is not believed...
RESYNC_AFTER = 8  #: ...until this many records in a row confirm it (the box restarted)
QUEUE_RECORDS = 1024  #: records kept between block reads (0.15 s at 7 kHz)


@dataclass
class NetFtStats:
    """Counters (read any time)."""

    records: int = 0
    lost: int = 0
    out_of_order: int = 0
    malformed: int = 0
    foreign: int = 0
    status_errors: int = 0
    saturated: int = 0
    resyncs: int = 0  #: times the sequence was re-joined after RESYNC_AFTER rejected records
    dropped: int = 0  #: records no block read returned (the queue overflowed, or the bound)


class NetFtSensor(ForceSensor):
    """ATI Net F/T over RDT.

    Args:
        name: Device name.
        cfg: Address, counts per unit, rated range, staleness limit, record rate and records
            per datagram.
        sock: An already bound UDP socket (injected transport).
        start_timeout: Wait this long for the first record [s].
    """

    def __init__(
        self,
        name: str,
        cfg: NetFt,
        *,
        sock: socket.socket | None = None,
        start_timeout: float = 2.0,
    ) -> None:
        super().__init__(name, max_age=cfg.max_age)
        self.cfg = cfg
        #: the transducer's ATI .cal (``cfg.calibration``), if configured: its serial is the
        #: device id written into calibration files
        self.calibration = None
        if cfg.calibration:
            from i2snake.drivers.ati.cal import load_calibration

            self.calibration = load_calibration(cfg.calibration)
            self.device_id = f"ATI {self.calibration.serial or cfg.calibration}"
        self.scale = rdt.Scale(cfg.counts_per_force, cfg.counts_per_torque)
        self.rated = np.concatenate([cfg.rated_force, cfg.rated_torque])
        self._per_unit = np.array([cfg.counts_per_force] * 3 + [cfg.counts_per_torque] * 3)
        self.stats = NetFtStats()
        self._lock = threading.Lock()
        # the queue: a ring of the last QUEUE_RECORDS records (time [s], counts, status)
        self._q_t = np.empty(QUEUE_RECORDS)
        self._q_counts = np.empty((QUEUE_RECORDS, 6))
        self._q_status = np.zeros(QUEUE_RECORDS, dtype=np.int64)
        self._written = 0  # records written in all (the ring's head)
        self._pending = 0  # of them, not yet handed out by a block read
        self._overflow = 0  # pending records the ring overwrote since the last block read
        self._lost_seen = 0  # stats.lost at the last block read
        # record times: n counted from the stream's first record
        self._clock = StreamClock(name, cfg.rdt_rate, "netft.rdt_rate")
        self._n = -1  # the newest accepted record's n (-1: no stream yet)
        self._got = threading.Event()
        self.device = resolve_udp(name, cfg.host, cfg.port)  # datagrams come from an address
        self.sock = sock or socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        if sock is None:
            try:
                self.sock.bind((cfg.bind_host, 0))
            except OSError as exc:
                self.sock.close()
                raise DeviceFault(f"{name}: cannot bind {cfg.bind_host}: {exc}") from exc
        self.sock.setblocking(False)
        self._rx_lock = threading.Lock()  # one reader of the socket at a time, in order
        self._sequence = SequenceFollower(self.stats, MAX_GAP, RESYNC_AFTER)
        self._running = True
        self._thread = threading.Thread(target=self._run, name=f"{name}-rdt", daemon=True)
        self._thread.start()
        start = rdt.CMD_START_BUFFERED if cfg.rdt_buffer > 1 else rdt.CMD_START_REALTIME
        for _ in range(START_RETRIES):
            self._send(rdt.Request(start, 0))
            if self._got.wait(start_timeout / START_RETRIES):
                break
        else:
            self._close()
            self._closed = True
            raise DeviceFault(
                f"{name}: no RDT data from {cfg.host}:{cfg.port} within {start_timeout:g} s"
            )

    def now(self) -> float:
        """Monotonic host time [s]."""
        return time.monotonic()

    def device_bias(self) -> None:
        """Bias the box itself (RDT 0x0042): its current load reads zero from now on."""
        self._ensure_open()
        self._send(rdt.Request(rdt.CMD_SET_SOFTWARE_BIAS, 0))

    def _send(self, r: rdt.Request) -> None:
        self.sock.sendto(rdt.encode_request(r), self.device)

    def _saturated(self, wrench: np.ndarray, status: np.ndarray) -> np.ndarray:
        """Per record: a non-zero status word or a component at or beyond the rated range."""
        return (status != 0) | np.any(np.abs(wrench) >= self.rated, axis=-1)

    def _check_clock(self) -> None:
        if self._clock.fault is not None:
            raise DeviceFault(self._clock.fault)

    def _read(self) -> Wrench:
        self._receive()
        self._check_clock()
        with self._lock:
            if self._written == 0:
                raise DeviceFault(f"{self.name}: no record yet")
            i = (self._written - 1) % QUEUE_RECORDS
            t, w, status = (
                float(self._q_t[i]),
                self._q_counts[i] / self._per_unit,
                self._q_status[i],
            )
        return Wrench(t, w[:3], w[3:], saturated=bool(self._saturated(w, status)))

    def _read_block(self, max_samples: int) -> WrenchBlock:
        self._receive()
        self._check_clock()
        with self._lock:
            n = min(self._pending, max_samples)
            i = (self._written - n + np.arange(n)) % QUEUE_RECORDS
            t, counts, status = self._q_t[i], self._q_counts[i], self._q_status[i]
            dropped = self._overflow + self._pending - n
            self.stats.dropped += dropped
            self._pending = self._overflow = 0
            lost, self._lost_seen = self.stats.lost - self._lost_seen, self.stats.lost
        w = counts / self._per_unit
        return WrenchBlock(t, w, self._saturated(w, status), dropped=dropped, lost=lost)

    def _close(self) -> None:
        try:
            self._send(rdt.Request(rdt.CMD_STOP, 0))
        except OSError:
            pass
        self._running = False
        self._thread.join(timeout=2 * RECEIVE_TIMEOUT + 0.5)
        self.sock.close()

    def _run(self) -> None:
        while self._running:
            try:
                ready, _, _ = select.select([self.sock], [], [], RECEIVE_TIMEOUT)
            except (OSError, ValueError):
                return
            if ready and not self._receive():
                return

    def _receive(self) -> bool:
        """Take every datagram waiting in the socket (False: the socket is closed).

        The receive thread calls it when datagrams wait, and every read does too: a thread
        the interpreter lock holds off leaves records waiting, fresh ones among them, that
        the reader takes itself rather than call them stale.
        """
        with self._rx_lock:
            while True:
                try:
                    data, addr = self.sock.recvfrom(65536)
                except (BlockingIOError, InterruptedError):
                    return True
                except OSError:
                    return False
                self._datagram(data, addr, time.monotonic())

    def _datagram(self, data: bytes, addr: tuple, t_recv: float) -> None:
        if addr != self.device:
            self.stats.foreign += 1
            return
        try:
            records = rdt.iter_records(data)
        except rdt.MalformedPacket as exc:
            self.stats.malformed += 1
            log.debug("%s: %s", self.name, exc)
            return
        sequence = self._sequence
        accepted = []
        for seq, _ft_seq, status, *counts in records:
            resyncs = self.stats.resyncs
            gap = sequence.accept(seq)
            if not gap:
                continue
            if self._n < 0 or self.stats.resyncs != resyncs:  # a new stream: a new origin
                if accepted:
                    self._store(accepted, t_recv)
                    accepted = []
                self._n = 0
                self._clock.restart()
            else:
                self._n += gap
            accepted.append((self._n, status, counts))
        if accepted:
            self._store(accepted, t_recv)
            self._got.set()

    def _store(self, accepted: list, t_recv: float) -> None:
        """Time and queue a datagram's accepted records ``(n, status, counts)``."""
        clock = self._clock
        clock.arrival(accepted[-1][0], t_recv)
        with self._lock:
            for n, status, counts in accepted:
                i = self._written % QUEUE_RECORDS
                self._q_t[i] = clock.time(n)
                self._q_counts[i] = counts
                self._q_status[i] = status
                self._written += 1
                if self._pending == QUEUE_RECORDS:
                    self._overflow += 1
                else:
                    self._pending += 1
                self.stats.records += 1
                if status:
                    self.stats.status_errors += 1
