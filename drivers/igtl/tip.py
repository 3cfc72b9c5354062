"""The EM sensor on the snake tip from PLUS Server over OpenIGTLink, as a ``PoseSensor``.

PLUS streams the tip sensor's pose relative to a reference sensor fixed to the snake base as one
TRANSFORM (``device`` of the ``tip_sensor`` section of ``hardware.yaml``, e.g.
``TipToSnakeBase``), translation in mm (``research/hardware_protocols.md`` §4.1–4.2).  This
driver reports it as :class:`~i2snake.calibration.sensors.TipMeasurement` ``T_base_tip`` in
metres; the tendon calibration turns poses into section angles with the snake model
(:func:`i2snake.calibration.procedures.calibrate_tendons`), exactly as for the simulator's tip
pose sensor.  Each TRANSFORM is checked as the master's are (finite, a rotation, bottom row
0 0 0 1); bad ones are dropped and counted.  A sample is timestamped when :meth:`read` first
sees it (host monotonic clock), so a sensor that stops streaming reads as stale.
"""

from __future__ import annotations

import time

from i2snake.drivers.igtl.master import (
    METRES_PER_MILLIMETRE,
    IgtlStats,
    checked_transform,
    make_client,
    orthonormalize,
)

from i2snake.backends.base import DeviceFault
from i2snake.calibration.sensors import PoseSensor, TipMeasurement
from i2snake.config.hardware import IgtlTip


class IgtlTipSensor(PoseSensor):
    """The tip EM sensor's pose in the snake base frame, streamed by PLUS Server.

    Args:
        cfg: Server address, TRANSFORM name, staleness limit.
        name: Device name (default ``tip sensor <device>@<host>:<port>``: errors name it).
        client: An ``pyigtl.OpenIGTLinkClient`` (injected transport); made from ``cfg`` if None.
        connect_timeout: Wait for the first pose this long [s].
    """

    def __init__(
        self,
        cfg: IgtlTip,
        *,
        name: str | None = None,
        client: object | None = None,
        connect_timeout: float = 2.0,
    ) -> None:
        super().__init__(
            name or f"tip sensor {cfg.device}@{cfg.host}:{cfg.port}", max_age=cfg.max_age
        )
        self.cfg = cfg
        self.device_id = f"OpenIGTLink {cfg.device}@{cfg.host}:{cfg.port}"
        self.stats = IgtlStats()
        self.client = client if client is not None else make_client(cfg.host, cfg.port, self.stats)
        self._latest: tuple[float, object] | None = None
        end = time.monotonic() + connect_timeout
        while True:
            self._drain()
            if self._latest is not None:
                break
            if time.monotonic() > end:
                self.client.stop()
                self._closed = True
                raise DeviceFault(
                    f"{self.name}: no {cfg.device} transform from {cfg.host}:{cfg.port} "
                    f"within {connect_timeout:g} s"
                )
            time.sleep(0.005)

    def now(self) -> float:
        """Monotonic host time [s]."""
        return time.monotonic()

    def _drain(self) -> None:
        now = time.monotonic()
        for msg in self.client.get_latest_messages():
            if (
                getattr(msg, "device_name", "") != self.cfg.device
                or type(msg).__name__ != "TransformMessage"
            ):
                self.stats.other += 1
                continue
            T = checked_transform(getattr(msg, "matrix", None))
            if T is None:
                self.stats.malformed += 1
                continue
            T = T.copy()
            T[:3, :3] = orthonormalize(T[:3, :3])
            T[:3, 3] *= METRES_PER_MILLIMETRE
            self.stats.transforms += 1
            self._latest = (now, T)

    def _read(self) -> TipMeasurement:
        self._drain()
        if self._latest is None:
            raise DeviceFault(f"{self.name}: no {self.cfg.device} transform yet")
        t, T = self._latest
        return TipMeasurement(t, T)

    def _close(self) -> None:
        self.client.stop()
