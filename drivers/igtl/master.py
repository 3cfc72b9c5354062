"""The EM-tracked master from PLUS Server over OpenIGTLink (pyigtl client) as a ``Master``.

PLUS streams one TRANSFORM per sensor, named ``<Sensor>To<Reference>`` with the translation in
mm (``research/hardware_protocols.md`` §4.1–4.2).  The master's pose is the body sensor's
(``pose_device``), converted mm → m; the grip angle is the rotation angle between the body sensor
and the sensor on the gripper jaw (``jaw_device``), minus the angle of a closed grip.

pyigtl keeps only the newest message per device name and its own receive thread reconnects on
errors.  Every :meth:`read` drains those messages: each TRANSFORM is checked (finite, a rotation,
bottom row 0 0 0 1) and a bad one is dropped and counted (:attr:`IgtlMaster.stats`), as are
messages of other types or unknown names.  A sample is timestamped when :meth:`read` first sees
it (host monotonic clock), so staleness (``max_age``) holds for the stream as this process sees it.
"""

from __future__ import annotations

import logging
import math
import socket
import time
from dataclasses import dataclass

import numpy as np
from i2snake.drivers._optional import require

from i2snake.backends.base import DeviceFault, Master, MasterSample
from i2snake.config.hardware import Igtl

log = logging.getLogger(__name__)

METRES_PER_MILLIMETRE = 1e-3
ROTATION_TOLERANCE = 1e-3  #: float32 on the wire: |RᵀR − I| above this is not a rotation


@dataclass
class IgtlStats:
    """Counters (read any time)."""

    transforms: int = 0
    malformed: int = 0
    other: int = 0  #: other message types, or names we do not use
    stream_errors: int = 0  #: undecodable data on the TCP stream (the client reconnected)
    connects: int = 0
    #: why the last connection attempt failed ("" once one succeeded)
    connect_error: str = ""


RECONNECT_PERIOD = 0.01  #: [s]
#: [bytes] a larger body size is a corrupt stream (a 640×480 RGB image is 0.9 MiB)
MAX_BODY_SIZE = 64 << 20


def make_client(host: str, port: int, stats: IgtlStats) -> object:
    """A ``pyigtl.OpenIGTLinkClient`` with its own connection thread.

    pyigtl 0.3.4's thread replaces a failed socket without closing it (a leaked file
    descriptor every 10 ms while the server is away), retries ``connect`` on a broken socket
    after a decoding error, drops a header that TCP split across segments more than its 10 ms
    timeout apart, spins on a connection the server closed, and checks its stop flag only
    between bursts (a server streaming faster than every 10 ms makes ``stop()`` wait for ever).
    This thread keeps pyigtl's parsing (``MessageBase.parse_header``, ``create_message``,
    ``unpack``) and replaces the rest: bytes accumulate in a buffer across reads, each read
    waits at most ``RECONNECT_PERIOD`` and is followed by a look at the stop flag, a closed or
    undecodable stream closes the socket and a new one connects; bad data is counted in
    ``stats.stream_errors``.
    """
    pyigtl = require("pyigtl")
    from pyigtl.messages import MessageBase

    header_size = MessageBase.IGTL_HEADER_SIZE

    class _Client(pyigtl.OpenIGTLinkClient):
        def _take_messages(self, buf: bytearray) -> None:
            """Parse and store every complete message at the front of ``buf`` (consumed)."""
            while len(buf) >= header_size:
                fields = MessageBase.parse_header(bytes(buf[:header_size]))
                if not 0 <= int(fields["body_size"]) <= MAX_BODY_SIZE:
                    raise ValueError(f"implausible body size {fields['body_size']} bytes")
                end = header_size + int(fields["body_size"])
                if len(buf) < end:
                    return
                body = bytes(buf[header_size:end])
                del buf[:end]
                message = MessageBase.create_message(fields["message_type"])
                if not message:  # a type pyigtl does not know: skipped, as pyigtl does
                    continue
                message.unpack(fields, body)
                with self.lock_incoming_messages:
                    self.incoming_messages[message.device_name] = message

        def _client_thread_function(self) -> None:
            sock = None
            buf = bytearray()
            while not self.communication_thread_stop_requested:
                if sock is None:
                    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
                    sock.settimeout(RECONNECT_PERIOD)
                    try:
                        sock.connect((self.host, self.port))
                    except OSError as exc:
                        stats.connect_error = (
                            "cannot resolve the host"
                            if isinstance(exc, socket.gaierror)
                            else exc.strerror or type(exc).__name__
                        )
                        sock.close()
                        sock = None
                        time.sleep(RECONNECT_PERIOD)
                        continue
                    buf.clear()
                    self._connected = True
                    stats.connects += 1
                    stats.connect_error = ""
                try:
                    try:
                        chunk = sock.recv(65536)
                    except TimeoutError:
                        chunk = None
                    if chunk == b"":
                        raise ConnectionError("the server closed the connection")
                    if chunk:
                        buf += chunk
                        self._take_messages(buf)
                    while self._send_queued_message_from_socket(sock):
                        pass
                except Exception as exc:  # closed or undecodable stream: drop it, reconnect
                    stats.stream_errors += 1
                    # a server that stops is routine (PLUS closing); bad data is not
                    level = logging.INFO if isinstance(exc, ConnectionError) else logging.WARNING
                    log.log(
                        level,
                        "OpenIGTLink %s:%d: dropped the connection (%s)",
                        self.host,
                        self.port,
                        exc,
                    )
                    self._connected = False
                    sock.close()
                    sock = None
                    time.sleep(RECONNECT_PERIOD)
            if sock is not None:
                sock.close()
            self._connected = False
            self.communication_thread_stopped = True

    return _Client(host=host, port=port, start_now=True)


def rotation_angle(R: np.ndarray) -> float:
    """Angle of a rotation matrix [rad], robust near 0 and π."""
    c = (np.trace(R) - 1.0) / 2.0
    s = np.linalg.norm([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]) / 2.0
    return math.atan2(s, max(-1.0, min(1.0, c)))


def checked_transform(matrix: np.ndarray) -> np.ndarray | None:
    """``matrix`` as a float 4×4 rigid transform, or None if it is not one."""
    T = np.asarray(matrix, dtype=float)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        return None
    if not np.allclose(T[3], [0, 0, 0, 1], atol=1e-6):
        return None
    R = T[:3, :3]
    if np.abs(R.T @ R - np.eye(3)).max() > ROTATION_TOLERANCE or np.linalg.det(R) <= 0:
        return None
    return T


def orthonormalize(R: np.ndarray) -> np.ndarray:
    """The rotation nearest to ``R`` (SVD), to remove float32 rounding."""
    U, _, Vt = np.linalg.svd(R)
    return U @ np.diag([1.0, 1.0, float(np.linalg.det(U @ Vt))]) @ Vt


class IgtlMaster(Master):
    """The hand-held master as streamed by PLUS Server.

    Args:
        name: Device name.
        cfg: Server address, device names, closed-grip angle, staleness.
        client: An ``pyigtl.OpenIGTLinkClient`` (injected transport); made from ``cfg`` if None.
        connect_timeout: Wait for the first pose this long [s] (0: do not wait).
    """

    def __init__(
        self, name: str, cfg: Igtl, *, client: object | None = None, connect_timeout: float = 2.0
    ) -> None:
        super().__init__(name, max_age=cfg.max_age)
        self.cfg = cfg
        #: for calibration files: OpenIGTLink carries no tracker serial, so the stream's
        #: source (the body sensor's TRANSFORM name and the server) identifies the master
        self.device_id = f"OpenIGTLink {cfg.pose_device}@{cfg.host}:{cfg.port}"
        self.stats = IgtlStats()
        if client is None:
            client = make_client(cfg.host, cfg.port, self.stats)
        self.client = client
        self._T: dict[str, tuple[float, np.ndarray]] = {}
        if connect_timeout > 0:
            end = time.monotonic() + connect_timeout
            while time.monotonic() < end:
                self._drain()
                if cfg.pose_device in self._T:
                    break
                time.sleep(0.005)
            else:
                self.client.stop()
                self._closed = True
                if self.stats.connects == 0 and self.stats.connect_error:
                    raise DeviceFault(
                        f"{name}: cannot connect to OpenIGTLink {cfg.host}:{cfg.port} "
                        f"({self.stats.connect_error}) within {connect_timeout:g} s: is PLUS "
                        "Server running, with its OpenIGTLink server on that port?"
                    )
                raise DeviceFault(
                    f"{name}: connected to {cfg.host}:{cfg.port}, but no {cfg.pose_device} "
                    f"transform came within {connect_timeout:g} s (is that the name PLUS "
                    "streams the master's sensor under?)"
                )

    def now(self) -> float:
        """Monotonic host time [s]."""
        return time.monotonic()

    def _drain(self) -> None:
        now = time.monotonic()
        for msg in self.client.get_latest_messages():
            device = getattr(msg, "device_name", "")
            if (
                device not in (self.cfg.pose_device, self.cfg.jaw_device)
                or type(msg).__name__ != "TransformMessage"
            ):
                self.stats.other += 1
                continue
            T = checked_transform(getattr(msg, "matrix", None))
            if T is None:
                self.stats.malformed += 1
                log.debug("%s: dropped a malformed %s transform", self.name, device)
                continue
            T = T.copy()
            T[:3, :3] = orthonormalize(T[:3, :3])
            T[:3, 3] *= METRES_PER_MILLIMETRE
            self.stats.transforms += 1
            self._T[device] = (now, T)

    def _read(self) -> MasterSample:
        self._drain()
        pose = self._T.get(self.cfg.pose_device)
        if pose is None:
            raise DeviceFault(f"{self.name}: no {self.cfg.pose_device} transform yet")
        t, T = pose
        grip = 0.0
        jaw = self._T.get(self.cfg.jaw_device)
        if jaw is not None:
            R_rel = T[:3, :3].T @ jaw[1][:3, :3]
            grip = max(0.0, rotation_angle(R_rel) - self.cfg.grip_closed)
            t = min(t, jaw[0])
        return MasterSample(t, T, grip)

    def _close(self) -> None:
        self.client.stop()
