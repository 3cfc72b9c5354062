"""The ATI DAQ transducer through an NI DAQ (NI-DAQmx) as a ``ForceSensor``.

The gauge voltages come from a *voltage source*: :class:`NiDaqVoltageSource` (``nidaqmx``, the
``daq`` extra, continuous acquisition at ``daq.rate``: the paper's 8 kHz) or anything with
``read() -> (t, volts)`` — a recording or a synthetic source in tests — and, for every sample
since the last call, ``read_block(max_samples) -> (times, volts, dropped)``.  The ATI
calibration matrix converts them (:mod:`i2snake.drivers.ati.cal`), after subtracting the bias
voltages taken unloaded (:meth:`DaqForceSensor.bias_gauges`).  ``saturated`` is set when a
gauge is within 0.5 % of the input range or a component reaches the calibration's rated range.
"""

from __future__ import annotations

import logging
import time
from typing import Protocol

import numpy as np
from i2snake.drivers._net import StreamClock
from i2snake.drivers._optional import require
from i2snake.drivers.ati.cal import Calibration

from i2snake.backends.base import DeviceFault, ForceSensor, Wrench, WrenchBlock
from i2snake.config.hardware import NiDaq
from i2snake.errors import InvalidInput

log = logging.getLogger(__name__)

RAIL_FRACTION = 0.995  #: a gauge this close to the input range is saturated
QUEUE_SAMPLES = 1024  #: samples the NI source keeps between block reads (0.13 s at 8 kHz)


class VoltageSource(Protocol):
    """Where gauge voltages come from (a source may also have ``read_block(max_samples) ->
    (times (n,), volts (n, gauges), dropped)``: every sample since its last call)."""

    def read(self) -> tuple[float, np.ndarray]:
        """(time [s] on ``time.monotonic``, gauge voltages [V]) of the newest sample."""
        ...

    def close(self) -> None:
        """Release the device."""
        ...


class NiDaqVoltageSource:
    """Continuous NI-DAQmx acquisition of the gauge channels.

    Each read takes every sample the task has (``READ_ALL_AVAILABLE``) into a queue of the
    last :data:`QUEUE_SAMPLES`; ``read`` gives the newest, ``read_block`` the ones since its
    last call.  The task's sample clock runs at ``cfg.rate`` as the device can make it
    (DAQmx coerces the rate to its timebase over an integer; the rate is read back as
    :attr:`rate`), so sample ``n`` was taken at ``t₀ + n/rate``
    (:class:`~i2snake.drivers._net.StreamClock`: ``t₀`` from the samples that arrived with
    the least delay): a chunk of samples keeps its spacing, and when the task
    delivers nothing new the newest keeps its time, so the sensor's ``max_age`` sees an
    acquisition that stopped.

    Needs ``pip install 'i2snake[daq]'`` and NI's driver.
    """

    def __init__(self, cfg: NiDaq) -> None:
        nidaqmx = require("nidaqmx")
        from nidaqmx.constants import AcquisitionType, TerminalConfiguration

        self._task = nidaqmx.Task()
        self._task.ai_channels.add_ai_voltage_chan(
            cfg.channels,
            terminal_config=getattr(TerminalConfiguration, cfg.terminal),
            min_val=-cfg.voltage_range,
            max_val=cfg.voltage_range,
        )
        self._task.timing.cfg_samp_clk_timing(cfg.rate, sample_mode=AcquisitionType.CONTINUOUS)
        # the rate the device's clock can make (DAQmx coerces to its timebase over an integer)
        self.rate = float(self._task.timing.samp_clk_rate)
        if abs(self.rate - cfg.rate) > 1e-9 * cfg.rate:
            log.info("NI-DAQ: the sample clock runs at %.9g Hz (daq.rate: %g)", self.rate, cfg.rate)
        self._task.start()
        self._clock = StreamClock("NI-DAQ", self.rate, "daq.rate")
        self._n = -1  # the newest sample's number
        self._t = np.empty(QUEUE_SAMPLES)
        self._v: np.ndarray | None = None  # (QUEUE_SAMPLES, channels), once the first came
        self._written = 0
        self._pending = 0
        self._dropped = 0

    def _pull(self) -> None:
        """Queue every sample the task has."""
        from nidaqmx.constants import READ_ALL_AVAILABLE

        data = np.asarray(
            self._task.read(number_of_samples_per_channel=READ_ALL_AVAILABLE), dtype=float
        )
        if (data.ndim != 2 or data.shape[1] == 0) and self._v is None:  # none yet: wait for one
            data = np.asarray(self._task.read(number_of_samples_per_channel=1), dtype=float)
            data = data.reshape(-1, 1)
        if data.ndim != 2 or data.shape[1] == 0:
            return
        n = data.shape[1]
        if self._v is None:
            self._v = np.empty((QUEUE_SAMPLES, data.shape[0]))
        self._clock.arrival(self._n + n, time.monotonic())
        if self._clock.fault is not None:
            raise DeviceFault(self._clock.fault)
        for k in range(n):
            i = self._written % QUEUE_SAMPLES
            self._t[i] = self._clock.time(self._n + 1 + k)
            self._v[i] = data[:, k]
            self._written += 1
        self._n += n
        self._dropped += max(self._pending + n - QUEUE_SAMPLES, 0)
        self._pending = min(self._pending + n, QUEUE_SAMPLES)

    def read(self) -> tuple[float, np.ndarray]:
        """The newest sample of every channel (time [s], volts)."""
        self._pull()
        if self._v is None:
            raise DeviceFault("NI-DAQ: no sample yet")
        i = (self._written - 1) % QUEUE_SAMPLES
        return float(self._t[i]), self._v[i].copy()

    def read_block(self, max_samples: int) -> tuple[np.ndarray, np.ndarray, int]:
        """The samples since the last call, oldest first: (times [s] (n,), volts (n, channels),
        how many were dropped: beyond ``max_samples`` or the queue)."""
        self._pull()
        n = min(self._pending, max_samples)
        if self._v is None or n == 0:
            dropped, self._dropped, self._pending = self._dropped, 0, 0
            return np.zeros(0), np.zeros((0, 0 if self._v is None else self._v.shape[1])), dropped
        i = (self._written - n + np.arange(n)) % QUEUE_SAMPLES
        dropped = self._dropped + self._pending - n
        self._pending = self._dropped = 0
        return self._t[i], self._v[i], dropped

    def close(self) -> None:
        """Stop and release the task."""
        self._task.close()


class DaqForceSensor(ForceSensor):
    """ATI DAQ F/T transducer: voltages → calibrated wrench.

    Args:
        name: Device name.
        calibration: The sensor's calibration (``load_calibration``).
        source: The voltage source (default: NI-DAQmx with ``cfg``).
        cfg: DAQ settings (channels, range, staleness).
    """

    def __init__(
        self,
        name: str,
        calibration: Calibration,
        source: VoltageSource | None = None,
        cfg: NiDaq | None = None,
    ) -> None:
        cfg = cfg or NiDaq()
        super().__init__(name, max_age=cfg.max_age)
        self.calibration = calibration
        self.voltage_range = cfg.voltage_range
        self.source = source if source is not None else NiDaqVoltageSource(cfg)
        self.gauge_bias = np.zeros(calibration.gauges)
        if calibration.serial:  # the transducer's: the device id in calibration files, as
            self.device_id = f"ATI {calibration.serial}"  # the Net F/T driver's

    def now(self) -> float:
        """Monotonic host time [s]."""
        return time.monotonic()

    def bias_gauges(self, samples: int = 10) -> np.ndarray:
        """Average ``samples`` readings of the unloaded sensor as the gauge bias voltages [V]."""
        self._ensure_open()
        if samples < 1:
            raise InvalidInput(f"samples must be >= 1, got {samples}")
        vs = [self._volts()[1] for _ in range(samples)]
        self.gauge_bias = np.mean(vs, axis=0)
        return self.gauge_bias.copy()

    def _volts(self) -> tuple[float, np.ndarray]:
        t, v = self.source.read()
        v = np.asarray(v, dtype=float).reshape(-1)[: self.calibration.gauges]
        return float(t), v

    def _read(self) -> Wrench:
        t, v = self._volts()
        force, torque = self.calibration.convert(v, self.gauge_bias)
        rail = bool(np.any(np.abs(v) >= RAIL_FRACTION * self.voltage_range))
        over = bool(np.any(np.abs(np.concatenate([force, torque])) >= self.calibration.max))
        return Wrench(t, force, torque, saturated=rail or over)

    def _read_block(self, max_samples: int) -> WrenchBlock:
        read_block = getattr(self.source, "read_block", None)
        if read_block is None:  # a source of newest samples only
            return super()._read_block(max_samples)
        t, volts, dropped = read_block(max_samples)
        g = self.calibration.gauges
        v = (
            np.asarray(volts, dtype=float).reshape(len(t), -1)[:, :g]
            if len(t)
            else np.zeros((0, g))
        )
        w = (v - self.gauge_bias) @ self.calibration.matrix.T
        rail = np.any(np.abs(v) >= RAIL_FRACTION * self.voltage_range, axis=1)
        over = np.any(np.abs(w) >= self.calibration.max, axis=1)
        return WrenchBlock(np.asarray(t, dtype=float), w, rail | over, dropped=int(dropped))

    def _close(self) -> None:
        self.source.close()
