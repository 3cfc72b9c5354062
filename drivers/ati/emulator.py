"""A loopback emulator of an ATI Net F/T box (RDT server on 127.0.0.1).

It answers RDT requests like the box: start streaming (records at ``rate`` until
``sample_count`` records or a stop), stop, software bias (0x0042: the current load reads zero).
Real-time streaming (0x0002) sends each record in its own datagram; buffered streaming
(0x0003) sends ``buffer`` records back to back in one (the box's ``comrdtbsiz``, 1–40), so
8 kHz of records is 1 kHz of datagrams at ``buffer=8``.  Records are paced on the monotonic
clock by their count — ``k/rate`` after the stream started — so the long-run rate is exact; a
late wake-up sends what is due at once (in real-time mode each record still in its own
datagram), and a backlog of more than :data:`MAX_BACKLOG` is skipped (counted in
:attr:`NetFtEmulator.skipped`: its sequence numbers go by, records lost to the client).
The load is set with :meth:`NetFtEmulator.set_wrench` (records made after the call carry
it); faults: :meth:`~NetFtEmulator.drop` (records lost on the wire),
:meth:`~NetFtEmulator.stall` (nothing sent for a while, then the backlog at once),
:meth:`~NetFtEmulator.set_status` (a non-zero status word), :meth:`~NetFtEmulator.send_raw`.
"""

from __future__ import annotations

import math
import select
import socket
import threading
import time

import numpy as np
from i2snake.drivers.ati import rdt

from i2snake.errors import InvalidInput

MAX_BUFFER = 40  #: records per datagram at most (the box's comrdtbsiz range)
MAX_BACKLOG = 0.1  #: [s] of records an emulator that fell behind still sends (the rest: skipped)


class NetFtEmulator:
    """Net F/T on ``(host, port)`` (port 0: any free one; see :attr:`address`).

    Args:
        counts_per_force, counts_per_torque: The box's scaling.
        rate: Record rate while streaming [Hz] (the real box: up to 7000).
        buffer: Records per datagram in buffered streaming (``comrdtbsiz``, 1–40).
        host, port: Where to listen.
        seed: Seed of the measurement noise.
        noise: Standard deviation of the noise [N] (torque noise is a tenth) .

    Attributes:
        sent: Records sent.  datagrams: Datagrams sent.  skipped: Records skipped because the
        emulator fell more than :data:`MAX_BACKLOG` behind.
    """

    def __init__(
        self,
        *,
        counts_per_force: float = 1_000_000.0,
        counts_per_torque: float = 1_000_000.0,
        rate: float = 1000.0,
        buffer: int = 1,
        host: str = "127.0.0.1",
        port: int = 0,
        seed: int = 0,
        noise: float = 0.0,
    ) -> None:
        if not (math.isfinite(rate) and rate > 0):
            raise InvalidInput(f"Net F/T emulator: rate must be > 0 Hz, got {rate!r}")
        if not (isinstance(buffer, int) and 1 <= buffer <= MAX_BUFFER):
            raise InvalidInput(f"Net F/T emulator: buffer must be 1..{MAX_BUFFER}, got {buffer!r}")
        self.scale = rdt.Scale(counts_per_force, counts_per_torque)
        self.rate = float(rate)
        self.buffer = buffer
        self.noise = float(noise)
        self._rng = np.random.default_rng(seed)
        self.force = np.zeros(3)
        self.torque = np.zeros(3)
        self.bias = np.zeros(6)
        self.status = 0
        self.seq = 0
        self.ft_seq = 0
        self.sent = 0
        self.datagrams = 0
        self.skipped = 0
        self.requests = 0
        self.malformed = 0
        self._skip = 0
        self._client: tuple[str, int] | None = None
        self._remaining = 0
        self._per_datagram = 1
        self._t0 = 0.0  # when the stream started (monotonic) [s]
        self._due_sent = 0  # records of this stream sent or skipped
        self._counts: tuple[int, ...] | None = None  # the load's counts (no noise), cached
        self._stalled_until = 0.0
        self._lock = threading.Lock()
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((host, port))
        self.sock.setblocking(False)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="netft-emulator", daemon=True)
        self._thread.start()

    @property
    def address(self) -> tuple[str, int]:
        """(host, port) the emulated box listens on."""
        return self.sock.getsockname()

    def set_wrench(self, force: np.ndarray, torque: np.ndarray) -> None:
        """The load on the sensor [N], [N·m]."""
        with self._lock:
            self.force, self.torque = (
                np.asarray(force, float).copy(),
                np.asarray(torque, float).copy(),
            )
            self._counts = None

    def set_status(self, status: int) -> None:
        """The status word the box reports (0 = healthy)."""
        self.status = int(status)

    def drop(self, n: int) -> None:
        """Lose the next ``n`` records on the wire: made (their sequence numbers and time go
        by) but not sent; in buffered streaming whole datagrams (``n`` rounded up)."""
        self._skip += int(n)

    def stall(self, seconds: float) -> None:
        """Send nothing for ``seconds`` [s], then what came due meanwhile at once (a box or
        network that stalled: the records were taken on time, they arrive late)."""
        self._stalled_until = time.monotonic() + float(seconds)

    def send_raw(self, data: bytes) -> None:
        """Send arbitrary bytes to the streaming client."""
        if self._client is not None:
            self.sock.sendto(data, self._client)

    def close(self) -> None:
        """Stop.  Idempotent."""
        if self._stop.is_set():
            return
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.sock.close()

    def __enter__(self) -> NetFtEmulator:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _handle(self, data: bytes, addr: tuple[str, int]) -> None:
        try:
            req = rdt.decode_request(data)
        except rdt.MalformedPacket:
            self.malformed += 1
            return
        self.requests += 1
        if req.command in (rdt.CMD_START_REALTIME, rdt.CMD_START_BUFFERED):
            self._client, self._remaining = addr, req.sample_count or -1
            self._per_datagram = self.buffer if req.command == rdt.CMD_START_BUFFERED else 1
            self._t0, self._due_sent = time.monotonic(), 0
        elif req.command == rdt.CMD_STOP:
            self._client = None
        elif req.command == rdt.CMD_SET_SOFTWARE_BIAS:
            with self._lock:
                self.bias = np.concatenate([self.force, self.torque])
                self._counts = None

    def _records(self, n: int) -> bytes:
        """The next ``n`` records, back to back."""
        with self._lock:
            if self.noise or self._counts is None:
                v = np.concatenate([self.force, self.torque]) - self.bias
            counts = self._counts
            if counts is None and not self.noise:
                counts = self._counts = self.scale.to_counts(v[:3], v[3:])
        rows = None
        if self.noise:
            noisy = v + self._rng.normal(0.0, self.noise, (n, 6)) * np.array(
                [1, 1, 1, 0.1, 0.1, 0.1]
            )
            rows = [self.scale.to_counts(r[:3], r[3:]) for r in noisy]
        out = bytearray(n * rdt.RECORD_SIZE)
        for i in range(n):
            self.seq = (self.seq + 1) & 0xFFFFFFFF
            self.ft_seq += 1
            c = rows[i] if rows is not None else counts
            rdt.pack_record_into(out, i * rdt.RECORD_SIZE, self.seq, self.ft_seq, self.status, c)
        return bytes(out)

    def _send(self, n: int) -> None:
        """Send ``n`` due records (fewer if the requested count ends first)."""
        if self._remaining >= 0:
            n = min(n, self._remaining)
        if n <= 0:
            return
        per = self._per_datagram
        client = self._client
        k = 0
        while k < n and client is not None:
            m = min(per, n - k)
            data = self._records(m)
            k += m
            if self._skip > 0:  # lost on the wire
                self._skip = max(self._skip - m, 0)
                continue
            try:
                self.sock.sendto(data, client)
                self.datagrams += 1
            except OSError:
                pass  # (UDP: a full buffer or a gone client loses the datagram, as on a wire)
        self.sent += k
        if self._remaining > 0:
            self._remaining -= k

    def _run(self) -> None:
        period = 1.0 / self.rate
        while not self._stop.is_set():
            timeout = 0.01
            now = time.monotonic()
            if now < self._stalled_until:
                timeout = self._stalled_until - now
            elif self._client is not None and self._remaining != 0:
                due = math.floor((now - self._t0) * self.rate) - self._due_sent
                backlog = round(MAX_BACKLOG * self.rate)
                if due > backlog:  # far behind: what is older than the backlog is lost
                    skip = due - backlog
                    self.skipped += skip
                    self._due_sent += skip
                    self.seq = (self.seq + skip) & 0xFFFFFFFF
                    self.ft_seq += skip
                    due = backlog
                per = self._per_datagram
                if due >= per:
                    n = due - due % per
                    self._send(n)
                    self._due_sent += n
                    due -= n
                t_next = self._t0 + (self._due_sent + per) * period  # the next datagram full
                timeout = max(0.0, t_next - time.monotonic())
            try:
                ready, _, _ = select.select([self.sock], [], [], timeout)
            except (OSError, ValueError):
                return
            while ready:
                try:
                    data, addr = self.sock.recvfrom(2048)
                except (BlockingIOError, InterruptedError):
                    break
                except OSError:
                    return
                self._handle(data, addr)
