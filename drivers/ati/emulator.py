"""A loopback emulator of an ATI Net F/T box (RDT server on 127.0.0.1).

It answers RDT requests like the box: start streaming (records at ``rate`` until ``sample_count``
or a stop), stop, software bias (0x0042: the current load reads zero).  The load is set with
:meth:`NetFtEmulator.set_wrench`; faults: :meth:`~NetFtEmulator.drop` (skip sequence numbers),
:meth:`~NetFtEmulator.set_status` (a non-zero status word), :meth:`~NetFtEmulator.send_raw`.
"""

from __future__ import annotations

import socket
import threading
import time

import numpy as np
from i2snake.drivers.ati import rdt


class NetFtEmulator:
    """Net F/T on ``(host, port)`` (port 0: any free one; see :attr:`address`).

    Args:
        counts_per_force, counts_per_torque: The box's scaling.
        rate: Record rate while streaming [Hz] (the real box: up to 7000).
        host, port: Where to listen.
        seed: Seed of the measurement noise.
        noise: Standard deviation of the noise [N] (torque noise is a tenth) .
    """

    def __init__(
        self,
        *,
        counts_per_force: float = 1_000_000.0,
        counts_per_torque: float = 1_000_000.0,
        rate: float = 1000.0,
        host: str = "127.0.0.1",
        port: int = 0,
        seed: int = 0,
        noise: float = 0.0,
    ) -> None:
        self.scale = rdt.Scale(counts_per_force, counts_per_torque)
        self.rate = float(rate)
        self.noise = float(noise)
        self._rng = np.random.default_rng(seed)
        self.force = np.zeros(3)
        self.torque = np.zeros(3)
        self.bias = np.zeros(6)
        self.status = 0
        self.seq = 0
        self.ft_seq = 0
        self.sent = 0
        self.requests = 0
        self.malformed = 0
        self._skip = 0
        self._client: tuple[str, int] | None = None
        self._remaining = 0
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

    def set_status(self, status: int) -> None:
        """The status word the box reports (0 = healthy)."""
        self.status = int(status)

    def drop(self, n: int) -> None:
        """Skip the next ``n`` sequence numbers (lost packets)."""
        self._skip += int(n)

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
        elif req.command == rdt.CMD_STOP:
            self._client = None
        elif req.command == rdt.CMD_SET_SOFTWARE_BIAS:
            with self._lock:
                self.bias = np.concatenate([self.force, self.torque])

    def _record(self) -> bytes:
        with self._lock:
            v = np.concatenate([self.force, self.torque]) - self.bias
        if self.noise:
            v = v + self._rng.normal(0.0, self.noise, 6) * np.array([1, 1, 1, 0.1, 0.1, 0.1])
        self.seq = (self.seq + 1 + self._skip) & 0xFFFFFFFF
        self._skip = 0
        self.ft_seq += 1
        return rdt.encode_record(
            rdt.Record(self.seq, self.ft_seq, self.status, self.scale.to_counts(v[:3], v[3:]))
        )

    def _run(self) -> None:
        period = 1.0 / self.rate
        next_t = time.monotonic()
        while not self._stop.is_set():
            while True:
                try:
                    data, addr = self.sock.recvfrom(2048)
                except (BlockingIOError, InterruptedError):
                    break
                except OSError:
                    return
                self._handle(data, addr)
            if self._client is not None and self._remaining != 0:
                try:
                    self.sock.sendto(self._record(), self._client)
                    self.sent += 1
                except OSError:
                    pass
                if self._remaining > 0:
                    self._remaining -= 1
            next_t += period
            delay = next_t - time.monotonic()
            if delay < -20 * period:
                next_t = time.monotonic()
            elif delay > 0:
                self._stop.wait(delay)
