"""A PLUS-Server-like OpenIGTLink server on 127.0.0.1 streaming the master's two sensors.

Wraps ``pyigtl.OpenIGTLinkServer`` (which binds 127.0.0.1 with ``local_server=True``).  pyigtl
installs SIGINT/SIGTERM handlers in its constructor, which only works in the main thread and
would take Ctrl-C from the application; the emulator builds it with those calls disabled.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Mapping
from contextlib import contextmanager

import numpy as np
from i2snake.drivers._optional import require

MILLIMETRES_PER_METRE = 1000.0
_construct = threading.Lock()


class _NoSignals:
    SIGINT, SIGTERM = 2, 15

    @staticmethod
    def signal(signum, handler):
        return None


@contextmanager
def _without_signal_handlers(comm):
    with _construct:
        saved = comm.signal
        comm.signal = _NoSignals
        try:
            yield
        finally:
            comm.signal = saved


def rot_x(angle: float) -> np.ndarray:
    """Rotation about x by ``angle`` [rad] (3×3)."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


class IgtlMasterEmulator:
    """Streams ``pose_device`` and ``jaw_device`` TRANSFORMs (translation in mm) at ``rate``.

    Args:
        pose_device, jaw_device: Transform names.
        port: TCP port (0: a free one, see :attr:`port`).
        rate: Messages per second per device [Hz] (0: only on :meth:`send_now`).
        source: Optional ``source() -> (T_tracker_master [m], grip [rad])`` called before each
            streamed message (a scripted hand moving in real time); else :meth:`set_pose`.
    """

    def __init__(
        self,
        pose_device: str = "MasterToTracker",
        jaw_device: str = "JawToTracker",
        *,
        port: int = 0,
        rate: float = 100.0,
        source: Callable[[], tuple[np.ndarray, float]] | None = None,
    ) -> None:
        pyigtl = require("pyigtl")
        self._pyigtl = pyigtl
        self.source = source
        with _without_signal_handlers(pyigtl.comm):
            self.server = pyigtl.OpenIGTLinkServer(port=port, local_server=True)
        self.port = self.server.server_address[1]
        self.pose_device, self.jaw_device = pose_device, jaw_device
        self.T_tracker_master = np.eye(4)
        self.grip = 0.0
        self.rate = float(rate)
        self.sent = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="igtl-emulator", daemon=True)
        self._thread.start()

    def set_pose(self, T_tracker_master: np.ndarray, grip: float = 0.0) -> None:
        """The master's pose (translation in [m]) and grip opening [rad]."""
        self.T_tracker_master = np.asarray(T_tracker_master, dtype=float).copy()
        self.grip = float(grip)

    def send_matrix(self, device: str, matrix_mm: np.ndarray) -> None:
        """Send one TRANSFORM as given (any 4×4, translation in mm) — for malformed-data tests."""
        self.server.send_message(
            self._pyigtl.TransformMessage(np.asarray(matrix_mm), device_name=device), wait=False
        )

    def send_message(self, message: object) -> None:
        """Send any pyigtl message."""
        self.server.send_message(message, wait=False)

    def send_now(self) -> None:
        """Send both sensors' transforms once."""
        if self.source is not None:
            self.set_pose(*self.source())
        T = self.T_tracker_master.copy()
        T[:3, 3] *= MILLIMETRES_PER_METRE
        J = T.copy()
        J[:3, :3] = T[:3, :3] @ rot_x(self.grip)
        self.send_matrix(self.pose_device, T)
        self.send_matrix(self.jaw_device, J)
        self.sent += 1

    def is_connected(self) -> bool:
        """A client is connected."""
        return self.server.is_connected()

    def close(self) -> None:
        """Stop streaming and close the server.  Idempotent."""
        if self._stop.is_set():
            return
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.server.stop()

    def __enter__(self) -> IgtlMasterEmulator:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _run(self) -> None:
        if self.rate <= 0:
            return
        period = 1.0 / self.rate
        next_t = time.monotonic()
        while not self._stop.is_set():
            if self.server.is_connected():
                self.send_now()
            next_t += period
            delay = next_t - time.monotonic()
            if delay < -10 * period:
                next_t = time.monotonic()
            self._stop.wait(max(0.0, delay))


class IgtlTransformEmulator:
    """A PLUS-like server streaming named TRANSFORMs, each computed by a callable, at ``rate``.

    Args:
        devices: TRANSFORM name → ``pose() -> 4×4`` (translation in [m]; sent in mm), called
            from the streaming thread before each message (e.g. the emulated snake tip).
        port: TCP port (0: a free one, see :attr:`port`).
        rate: Messages per second per device [Hz].
    """

    def __init__(
        self, devices: Mapping[str, Callable[[], np.ndarray]], *, port: int = 0, rate: float = 100.0
    ) -> None:
        pyigtl = require("pyigtl")
        self._pyigtl = pyigtl
        with _without_signal_handlers(pyigtl.comm):
            self.server = pyigtl.OpenIGTLinkServer(port=port, local_server=True)
        self.port = self.server.server_address[1]
        self.devices = dict(devices)
        self.rate = float(rate)
        self.sent = 0
        self.paused = False  #: True: stop streaming (a sensor that stops answering)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="igtl-transforms", daemon=True)
        self._thread.start()

    def send_now(self) -> None:
        """Send every device's transform once."""
        for name, pose in self.devices.items():
            T = np.asarray(pose(), dtype=float).copy()
            T[:3, 3] *= MILLIMETRES_PER_METRE
            self.server.send_message(self._pyigtl.TransformMessage(T, device_name=name), wait=False)
        self.sent += 1

    def close(self) -> None:
        """Stop streaming and close the server.  Idempotent."""
        if self._stop.is_set():
            return
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.server.stop()

    def __enter__(self) -> IgtlTransformEmulator:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _run(self) -> None:
        period = 1.0 / self.rate
        next_t = time.monotonic()
        while not self._stop.is_set():
            if self.server.is_connected() and not self.paused:
                self.send_now()
            next_t += period
            delay = next_t - time.monotonic()
            if delay < -10 * period:
                next_t = time.monotonic()
            self._stop.wait(max(0.0, delay))
