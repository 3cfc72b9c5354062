"""The iiwa over FRI: a UDP client implementing the ``Arm`` role.

Like KUKA's ``ClientApplication::step`` (``research/hardware_protocols.md`` §2.1), a receive thread
answers **every** monitoring message (every ``receiveMultiplier``-th) with a command that carries
its own sequence counter and the reflected one, except in IDLE.  The joint position it sends:

* in ``COMMANDING_ACTIVE`` with quality ``GOOD`` or ``EXCELLENT`` and a command from
  :meth:`FriArm.command`: the last commanded position, approached by at most
  ``velocity_limit · send_period`` per cycle (so a slower control loop never makes the arm jump);
* otherwise the controller's interpolated position (``ipo``), or the measured one: the arm holds.

:meth:`FriArm.command` itself is refused (``DeviceFault``) unless the session is
``COMMANDING_ACTIVE`` at ``GOOD`` or better (the ``Arm`` base class), so the controller holds.
Malformed datagrams (undecodable, a non-finite value, a joint beyond ±2π), datagrams from another
host or another port than ``controller_port`` (KUKA's SDK connects its socket to the controller, so
it takes nothing else either), older datagrams (a sequence counter behind the newest: UDP may
reorder) and lost cycles (gaps in the controller's sequence counter) are counted in
:attr:`FriArm.stats`, never raised; a malformed or older datagram is neither taken as the
arm's state nor answered.  A counter that stays behind for ``RESYNC_AFTER`` datagrams in a row is
a restarted controller, and is followed.
"""

from __future__ import annotations

import logging
import socket
import threading
import time
from dataclasses import dataclass

import numpy as np
from i2snake.drivers._net import SequenceFollower, resolve_udp
from i2snake.drivers.fri import codec as fc

from i2snake.backends.base import Arm, ArmSession, ArmState, DeviceFault, LinkQuality
from i2snake.config.hardware import Fri

log = logging.getLogger(__name__)

RECEIVE_TIMEOUT = 0.1  #: socket timeout of the receive thread [s]
MS_PER_S = 1000.0
MAX_JOINT_ABS = 2.0 * np.pi  #: [rad] a measured or interpolated joint beyond is not data
RESYNC_AFTER = 3  #: older datagrams in a row that mean the controller's counter restarted

_SESSION = {
    fc.SessionState.IDLE: ArmSession.IDLE,
    fc.SessionState.MONITORING_WAIT: ArmSession.MONITORING_WAIT,
    fc.SessionState.MONITORING_READY: ArmSession.MONITORING_READY,
    fc.SessionState.COMMANDING_WAIT: ArmSession.COMMANDING_WAIT,
    fc.SessionState.COMMANDING_ACTIVE: ArmSession.COMMANDING_ACTIVE,
}


@dataclass
class FriStats:
    """Link counters (read any time)."""

    received: int = 0
    sent: int = 0
    malformed: int = 0
    foreign: int = 0
    lost: int = 0  #: monitoring messages missing from the controller's sequence
    out_of_order: int = 0  #: older monitoring messages, dropped
    resyncs: int = 0  #: times the controller's counter was followed after a restart
    quality_counts: dict[str, int] | None = None

    def loss_ratio(self) -> float:
        """Fraction of the controller's cycles that did not arrive."""
        total = self.received + self.lost
        return self.lost / total if total else 0.0


class FriArm(Arm):
    """KUKA LBR iiwa over the Fast Robot Interface.

    Args:
        name: Device name.
        cfg: FRI settings (port, bind address, version, send period, controller address).
        lower, upper: Joint limits [rad] (7).
        velocity_limit: Joint speed limits [rad/s] (7).
        command_period: Period of :meth:`command` calls [s] (default: the FRI send period).
        sock: An already bound UDP socket to use (injected transport).
    """

    def __init__(
        self,
        name: str,
        cfg: Fri,
        lower: np.ndarray,
        upper: np.ndarray,
        velocity_limit: np.ndarray,
        *,
        command_period: float | None = None,
        sock: socket.socket | None = None,
    ) -> None:
        names = tuple(f"lbr_iiwa_joint_{i + 1}" for i in range(len(lower)))
        super().__init__(
            name,
            names,
            lower,
            upper,
            velocity_limit,
            cfg.send_period if command_period is None else command_period,
            max_age=cfg.max_age,
        )
        self.cfg = cfg
        self.version = cfg.version
        self.stats = FriStats(quality_counts={q.name: 0 for q in LinkQuality})
        self._lock = threading.Lock()
        self._monitor: fc.MonitorMessage | None = None
        self._t = 0.0
        self._prev: tuple[float, np.ndarray] | None = None
        self._velocity = np.full(self.dof, np.nan)
        self._target: np.ndarray | None = None
        self._sent: np.ndarray | None = None
        self._seq = 0
        self._cycles = 0
        self._received_event = threading.Event()
        # any counter ahead is believed (a lost stretch), an older one is not
        self._sequence = SequenceFollower(self.stats, (1 << 31) - 1, RESYNC_AFTER)
        # datagrams come from an address: a host name in the config is compared as one
        self._controller = (
            ""
            if cfg.controller_host in ("", "0.0.0.0")
            else resolve_udp(name, cfg.controller_host, 0)[0]
        )
        self._controller_port = int(cfg.controller_source_port)
        self._foreign_from: tuple[str, int] | None = None  # the last sender dropped as foreign
        self.sock = sock or socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        if sock is None:
            try:
                self.sock.bind((cfg.bind_host, cfg.port))
            except OSError as exc:
                self.sock.close()
                raise DeviceFault(f"{name}: cannot bind {cfg.bind_host}:{cfg.port}: {exc}") from exc
        self.sock.settimeout(RECEIVE_TIMEOUT)
        self._running = True
        self._thread = threading.Thread(target=self._run, name=f"{name}-fri", daemon=True)
        self._thread.start()

    @property
    def address(self) -> tuple[str, int]:
        """(host, port) the client listens on."""
        return self.sock.getsockname()

    def now(self) -> float:
        """Monotonic host time [s]."""
        return time.monotonic()

    def wait_for_session(
        self, session: ArmSession = ArmSession.COMMANDING_ACTIVE, timeout: float = 5.0
    ) -> ArmState:
        """Block until the controller reports ``session`` (``DeviceFault`` after ``timeout`` s)."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            m = self._monitor
            if m is not None and _SESSION[m.session_state] is session:
                return self._read()
            time.sleep(0.002)
        got = "nothing" if self._monitor is None else _SESSION[self._monitor.session_state].value
        why = ""
        if self._monitor is None and self._foreign_from is not None:
            host, port = self._foreign_from
            want = f"{self.cfg.controller_host}:{self._controller_port or 'any port'}"
            why = (
                f"; {self.stats.foreign} datagrams from {host}:{port} dropped, not from the "
                f"controller at {want} (arm.controller_host / controller_port)"
            )
        raise DeviceFault(
            f"{self.name}: no {session.value} session within {timeout:g} s (got {got}){why}"
        )

    def command(self, position: np.ndarray) -> None:
        """Send a joint position command [rad]; refused on stale monitoring data (``StaleData``)
        and unless the session is ``COMMANDING_ACTIVE`` at ``GOOD`` or better (``DeviceFault``)."""
        self.read()  # the freshness check: ``Arm.command`` itself looks at the session only
        super().command(position)

    # -- Arm hooks ---------------------------------------------------------------------------------
    def _read(self) -> ArmState:
        with self._lock:
            m = self._monitor
            if m is None:
                raise DeviceFault(
                    f"{self.name}: no monitoring message received yet on {self.address}"
                )
            return ArmState(
                t=self._t,
                position=np.array(m.measured_position),
                velocity=self._velocity.copy(),
                effort=np.array(m.measured_torque)
                if m.measured_torque
                else np.full(self.dof, np.nan),
                session=_SESSION[m.session_state],
                quality=LinkQuality(int(m.quality)),
                external_torque=np.array(m.external_torque) if m.external_torque else None,
            )

    def _command(self, position: np.ndarray) -> None:
        with self._lock:
            self._target = position.copy()

    def _close(self) -> None:
        # hold: the last answers send the controller's own position, then stop answering
        with self._lock:
            self._target = None
        self._received_event.clear()
        self._received_event.wait(5 * self.cfg.send_period + 0.01)
        self._running = False
        self._thread.join(timeout=2 * RECEIVE_TIMEOUT + 0.5)
        self.sock.close()

    # -- the link ----------------------------------------------------------------------------------
    def _run(self) -> None:
        while self._running:
            try:
                data, addr = self.sock.recvfrom(fc.MAX_MESSAGE_SIZE + 1)
            except TimeoutError:
                continue
            except OSError:
                return  # socket closed
            if self._controller and (
                addr[0] != self._controller
                or (self._controller_port and addr[1] != self._controller_port)
            ):
                self.stats.foreign += 1
                self._foreign_from = addr
                continue
            try:
                m = fc.decode_monitor(data)
                if len(m.measured_position) != self.dof:
                    raise fc.MalformedMessage(
                        f"{len(m.measured_position)} joint positions, expected {self.dof}"
                    )
                _check_values(m)
            except fc.MalformedMessage as exc:
                self.stats.malformed += 1
                log.debug("%s: dropped datagram from %s: %s", self.name, addr, exc)
                continue
            self._on_monitor(m, addr)

    def _on_monitor(self, m: fc.MonitorMessage, addr: tuple[str, int]) -> None:
        now = time.monotonic()
        q = np.array(m.measured_position)
        with self._lock:
            gap = self._sequence.accept(m.sequence_counter)
            if not gap:  # older than the newest: neither taken nor answered
                return
            prev = self._monitor
            if prev is not None:
                dt = m.timestamp - prev.timestamp
                if dt <= 0:
                    dt = gap * m.send_period / MS_PER_S
                self._velocity = (q - np.array(prev.measured_position)) / dt
            self._monitor, self._t = m, now
            self.stats.received += 1
            self.stats.quality_counts[LinkQuality(int(m.quality)).name] += 1
            self._cycles += 1
            if m.session_state is fc.SessionState.IDLE or self._cycles % max(
                1, m.receive_multiplier
            ):
                self._received_event.set()
                return
            hold = np.array(m.ipo_position) if len(m.ipo_position) == self.dof else q
            can_command = (
                m.session_state is fc.SessionState.COMMANDING_ACTIVE
                and m.quality >= fc.ConnectionQuality.GOOD
                and self._target is not None
            )
            if not can_command or self._sent is None:
                out = hold
            else:
                step = self.velocity_limit * m.send_period / MS_PER_S * max(1, m.receive_multiplier)
                out = self._sent + np.clip(self._target - self._sent, -step, step)
            if m.session_state is not fc.SessionState.COMMANDING_ACTIVE:
                self._target = None
            self._sent = out
            self._seq = (self._seq + 1) & 0xFFFFFFFF
            msg = fc.CommandMessage(self._seq, m.sequence_counter, tuple(float(v) for v in out))
        try:
            self.sock.sendto(fc.encode_command(msg, self.version), addr)
            self.stats.sent += 1
        except OSError as exc:
            log.debug("%s: send failed: %s", self.name, exc)
        self._received_event.set()


def _check_values(m: fc.MonitorMessage) -> None:
    """Raise ``MalformedMessage`` unless every joint value of ``m`` is finite and within
    ``±MAX_JOINT_ABS`` (torques finite)."""
    for what, values in (("measured", m.measured_position), ("ipo", m.ipo_position)):
        a = np.asarray(values, dtype=float)
        if a.size and not (np.all(np.isfinite(a)) and np.all(np.abs(a) <= MAX_JOINT_ABS)):
            raise fc.MalformedMessage(f"{what} joint position not finite or beyond ±2π: {a}")
    if m.measured_torque and not np.all(np.isfinite(np.asarray(m.measured_torque, float))):
        raise fc.MalformedMessage("measured torque not finite")
