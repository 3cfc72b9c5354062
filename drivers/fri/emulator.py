"""A loopback emulator of the KUKA controller's side of FRI, with a simulated arm behind it.

Every ``send_period`` (1 ms) it sends a monitoring message to the client and reads back the
commands.  The session goes MONITORING_WAIT → MONITORING_READY (quality ≥ GOOD) →
COMMANDING_WAIT → COMMANDING_ACTIVE (``auto_command``, as when the robot application adds the
FRI joint overlay), and back to MONITORING_WAIT when the quality falls below GOOD or a command
would exceed a joint's velocity limit.  The quality is the fraction of the last ``window`` cycles
(but the newest ``latency_slack``, whose answers may be in flight) that the client answered
(reflected sequence counter): ≥ 0.95 EXCELLENT, ≥ 0.8 GOOD, ≥ 0.5 FAIR.
``loss`` drops that fraction of the monitoring messages (seeded RNG), to emulate a lossy link.

The arm: a first-order joint position follower (time constant ``tau``) limited to the iiwa's
joint velocity limits; measured torques are zero.
"""

from __future__ import annotations

import logging
import math
import socket
import threading
import time
from collections import deque

import numpy as np
from i2snake.drivers.fri import codec as fc

log = logging.getLogger(__name__)


def controller_socket(host: str = "127.0.0.1") -> socket.socket:
    """A UDP socket on a free port of ``host`` for :class:`FriControllerEmulator` to send from:
    its port is the client's ``controller_port`` (``sock.getsockname()[1]``)."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.bind((host, 0))
    except OSError:
        sock.close()
        raise
    return sock


class FriControllerEmulator:
    """The controller side of FRI on 127.0.0.1.

    Args:
        client: (host, port) of the FRI client.
        q0: Initial joint positions [rad] (7).
        velocity_limit: Joint speed limits [rad/s] (7).
        version: FRI major version of the messages (1 or 2).
        send_period: Monitoring period [s].
        tau: Time constant of the simulated joints [s].
        loss: Fraction of monitoring messages dropped (0..1).
        seed: Seed of the loss RNG.
        auto_command: Start commanding as soon as the quality allows.
        bind_host: Local address of the controller socket.
        sock: An already bound UDP socket to send from (the client's ``controller_port`` is its
            port); default: a new one on ``bind_host``, any free port.
    """

    def __init__(
        self,
        client: tuple[str, int],
        q0: np.ndarray,
        velocity_limit: np.ndarray,
        *,
        version: int = 1,
        send_period: float = 0.001,
        tau: float = 0.01,
        loss: float = 0.0,
        seed: int = 0,
        auto_command: bool = True,
        window: int = 200,
        latency_slack: int = 20,
        bind_host: str = "127.0.0.1",
        sock: socket.socket | None = None,
    ) -> None:
        self.client = client
        self.version = version
        self.send_period = float(send_period)
        self.tau = float(tau)
        self.loss = float(loss)
        self.auto_command = auto_command
        self.velocity_limit = np.asarray(velocity_limit, dtype=float)
        self.q = np.asarray(q0, dtype=float).copy()
        self.q_cmd = self.q.copy()
        self._rng = np.random.default_rng(seed)
        self._answered: deque[bool] = deque(maxlen=window)
        self.latency_slack = int(latency_slack)
        self._pending: dict[int, int] = {}  # seq → slot index
        self.session = fc.SessionState.MONITORING_WAIT
        self.forced_quality: fc.ConnectionQuality | None = None
        self.quality = fc.ConnectionQuality.POOR
        self.seq = 0
        self.cycles = 0
        self.sent = 0
        self.commands = 0
        self.malformed = 0
        self.aborts = 0
        self.violations = 0
        self._in_state = 0
        self._lock = threading.Lock()
        self.sock = controller_socket(bind_host) if sock is None else sock
        self.sock.setblocking(False)
        self._stop = threading.Event()
        self.started = time.monotonic()
        self._thread = threading.Thread(target=self._run, name="fri-controller", daemon=True)
        self._thread.start()

    # -- control of the emulation ------------------------------------------------------------------
    def force_quality(self, quality: fc.ConnectionQuality | None) -> None:
        """Report this quality regardless of the link (None: measure it again)."""
        self.forced_quality = quality

    def set_loss(self, loss: float) -> None:
        """Drop this fraction of monitoring messages from now on."""
        self.loss = float(loss)

    def send_raw(self, data: bytes) -> None:
        """Send arbitrary bytes to the client (malformed-packet tests)."""
        self.sock.sendto(data, self.client)

    def rate(self) -> float:
        """Achieved cycle rate since start [Hz]."""
        return self.cycles / max(time.monotonic() - self.started, 1e-9)

    def close(self) -> None:
        """Stop sending.  Idempotent."""
        if self._stop.is_set():
            return
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.sock.close()

    def __enter__(self) -> FriControllerEmulator:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- the cycle ---------------------------------------------------------------------------------
    def _receive(self) -> None:
        while True:
            try:
                data, _ = self.sock.recvfrom(fc.MAX_MESSAGE_SIZE + 1)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return
            try:
                cmd = fc.decode_command(data)
                if len(cmd.joint_position) != self.q.size:
                    raise fc.MalformedMessage("wrong number of joints")
            except fc.MalformedMessage:
                self.malformed += 1
                continue
            self.commands += 1
            slot = self._pending.pop(cmd.reflected_sequence_counter, None)
            if slot is not None:
                idx = slot - (self.cycles - len(self._answered))
                if 0 <= idx < len(self._answered):
                    self._answered[idx] = True
            if self.session is fc.SessionState.COMMANDING_ACTIVE:
                target = np.array(cmd.joint_position)
                step = np.abs(target - self.q_cmd)
                if np.any(step > self.velocity_limit * self.send_period * 1.5 + 1e-9):
                    self.violations += 1
                    self._abort("commanded step beyond the joint velocity limit")
                else:
                    self.q_cmd = target

    def _abort(self, why: str) -> None:
        log.info("FRI emulator: commanding aborted: %s", why)
        self.aborts += 1
        self.session = fc.SessionState.MONITORING_WAIT
        self.q_cmd = self.q.copy()
        self._in_state = 0

    def _measure_quality(self) -> fc.ConnectionQuality:
        if self.forced_quality is not None:
            return self.forced_quality
        settled = list(self._answered)[: -self.latency_slack]  # the newest may be in flight
        if len(settled) < 10:
            return fc.ConnectionQuality.POOR
        ratio = sum(settled) / len(settled)
        if ratio >= 0.95:
            return fc.ConnectionQuality.EXCELLENT
        if ratio >= 0.8:
            return fc.ConnectionQuality.GOOD
        if ratio >= 0.5:
            return fc.ConnectionQuality.FAIR
        return fc.ConnectionQuality.POOR

    def _advance_session(self) -> None:
        S = fc.SessionState
        good = self.quality >= fc.ConnectionQuality.GOOD
        self._in_state += 1
        if self.session in (S.COMMANDING_WAIT, S.COMMANDING_ACTIVE) and not good:
            self._abort(f"quality {self.quality.name}")
        elif self.session is S.MONITORING_WAIT and good:
            self.session, self._in_state = S.MONITORING_READY, 0
        elif self.session is S.MONITORING_READY:
            if not good:
                self.session, self._in_state = S.MONITORING_WAIT, 0
            elif self.auto_command and self._in_state > 20:
                self.session, self._in_state = S.COMMANDING_WAIT, 0
                self.q_cmd = self.q.copy()
        elif self.session is S.COMMANDING_WAIT and self._in_state > 10:
            self.session, self._in_state = S.COMMANDING_ACTIVE, 0

    def _step_arm(self, dt: float) -> None:
        if self.session is not fc.SessionState.COMMANDING_ACTIVE:
            self.q_cmd = (
                self.q.copy() if self.session is not fc.SessionState.COMMANDING_WAIT else self.q_cmd
            )
        err = self.q_cmd - self.q
        step = err * (1.0 - math.exp(-dt / self.tau))
        lim = self.velocity_limit * dt
        self.q = self.q + np.clip(step, -lim, lim)

    def _run(self) -> None:
        next_t = time.monotonic()
        last = next_t
        while not self._stop.is_set():
            now = time.monotonic()
            with self._lock:
                self._receive()
                self._step_arm(max(now - last, 0.0))
                last = now
                self.quality = self._measure_quality()
                self._advance_session()
                self.seq = (self.seq + 1) & 0xFFFFFFFF
                self._answered.append(False)
                self._pending[self.seq] = self.cycles
                if len(self._pending) > 4 * (self._answered.maxlen or 100):
                    for k in sorted(self._pending)[: len(self._pending) // 2]:
                        del self._pending[k]
                self.cycles += 1
                wall = time.time()
                msg = fc.MonitorMessage(
                    sequence_counter=self.seq,
                    session_state=self.session,
                    quality=self.quality,
                    send_period=max(1, round(self.send_period * 1000)),
                    drive_states=(2,) * self.q.size,
                    measured_position=tuple(self.q),
                    measured_torque=(0.0,) * self.q.size,
                    commanded_position=tuple(self.q_cmd),
                    commanded_torque=(0.0,) * self.q.size,
                    external_torque=(0.0,) * self.q.size,
                    timestamp_sec=int(wall),
                    timestamp_nanosec=int((wall % 1.0) * 1e9),
                    ipo_position=tuple(self.q_cmd)
                    if self.session >= fc.SessionState.COMMANDING_WAIT
                    else (),
                    client_command_mode=fc.ClientCommandMode.POSITION,
                    overlay_type=1,
                    tracking_performance=1.0
                    if self.session is fc.SessionState.COMMANDING_ACTIVE
                    else 0.0,
                )
                drop = self.loss > 0 and self._rng.random() < self.loss
            if not drop:
                try:
                    self.sock.sendto(fc.encode_monitor(msg, self.version), self.client)
                    self.sent += 1
                except OSError:
                    pass
            next_t += self.send_period
            delay = next_t - time.monotonic()
            if delay < -20 * self.send_period:
                next_t = time.monotonic()  # fell far behind (loaded machine): do not burst
            elif delay > 0:
                self._stop.wait(delay)
