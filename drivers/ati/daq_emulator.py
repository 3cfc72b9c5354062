"""An emulated NI DAQ sampling an ATI DAQ transducer's gauges: the paper's Mini40 on a USB-6009.

:class:`DaqVoltageEmulator` is a :class:`~i2snake.drivers.ati.daq.VoltageSource` for
:class:`~i2snake.drivers.ati.daq.DaqForceSensor`: it stands where
:class:`~i2snake.drivers.ati.daq.NiDaqVoltageSource` (the NI-DAQmx task) stands on the robot, so
the driver's conversion (``wrench = M · (V − V_bias)`` with the ``.cal`` matrix), saturation and
staleness checks, and the block reads at the sample rate, all run as they do on the robot.  What
it does not exercise is NI-DAQmx itself (a USB device, which nothing on this machine can stand
in for).

The gauges are sampled on a sample clock of their own, as the NI task's: sample ``n`` is taken at
``t₀ + n / rate``, and a read takes every sample that came due since the last one, so no thread
runs and a read delayed by the interpreter still gets samples with their own times.  The voltages
of a load are its gauge voltages through the calibration (``V = V_bias + M⁺ w``), with Gaussian
noise and clipped to the input range as an ADC clips them.  :meth:`stall` stops the samples (a
USB link that stopped): the newest keeps its time, which the driver's ``max_age`` sees.
"""

from __future__ import annotations

import math
import threading
import time

import numpy as np
from i2snake.drivers.ati.cal import Calibration
from i2snake.drivers.ati.daq import QUEUE_SAMPLES

from i2snake.backends.base import DeviceFault
from i2snake.errors import InvalidInput


class DaqVoltageEmulator:
    """Gauge voltages of the load :meth:`set_wrench` puts on the transducer of ``calibration``.

    Args:
        calibration: The transducer's calibration (its matrix gives the voltages of a load).
        rate: Sample clock per gauge [Hz] (the paper's 8 kHz).
        voltage_range: The input range [V]: a voltage beyond it reads as the range.
        bias: Unloaded gauge voltages [V] (default: 0; a real transducer's are not).
        noise: Standard deviation of each gauge's noise [V].
        seed: Seed of the noise.

    Attributes:
        samples: Samples taken since the start (read, or lost to a full queue; a stall
            takes none).
    """

    def __init__(
        self,
        calibration: Calibration,
        *,
        rate: float = 8000.0,
        voltage_range: float = 10.0,
        bias: np.ndarray | None = None,
        noise: float = 0.0,
        seed: int = 0,
    ) -> None:
        if not (math.isfinite(rate) and rate > 0):
            raise InvalidInput(f"DAQ emulator: rate must be > 0 Hz, got {rate!r}")
        if not (math.isfinite(noise) and noise >= 0):
            raise InvalidInput(f"DAQ emulator: noise must be >= 0 V, got {noise!r}")
        g = calibration.gauges
        self.calibration = calibration
        self.rate = float(rate)
        self.voltage_range = float(voltage_range)
        self.bias = np.zeros(g) if bias is None else np.asarray(bias, dtype=float).reshape(g)
        self.noise = float(noise)
        self._rng = np.random.default_rng(seed)
        self._volts_per = np.linalg.pinv(calibration.matrix)  # gauges × 6: wrench → volts
        self._load = self.bias.copy()
        self._lock = threading.Lock()
        self._t0 = time.monotonic()
        self._taken = 0  # samples due so far (taken, or lost to a stall)
        self._stall = (0, 0)  # the samples a stall loses: a … b − 1
        self._last: tuple[float, np.ndarray] | None = None
        self._pending: list[tuple[np.ndarray, np.ndarray]] = []  # blocks not yet read
        self._pending_n = 0
        self._dropped = 0
        self.samples = 0
        self.closed = False

    def set_wrench(self, force: np.ndarray, torque: np.ndarray) -> None:
        """The load on the transducer [N], [N·m] (the Net F/T emulator's call, for the
        emulated sessions' script feeder)."""
        w = np.concatenate([np.asarray(force, float).reshape(3), np.asarray(torque, float)])
        with self._lock:
            self._load = self.bias + self._volts_per @ w

    def stall(self, seconds: float) -> None:
        """Take no sample for ``seconds`` [s] from now (a USB link that stopped): the samples
        due in that time are never taken, whenever the next read comes."""
        with self._lock:
            self._pull()  # what came due before the stall is taken
            now = time.monotonic()
            self._stall = (self._taken, int((now + float(seconds) - self._t0) * self.rate))

    def _pull(self) -> None:
        due = int((time.monotonic() - self._t0) * self.rate)
        lo = self._taken
        if due <= lo:
            return
        self._taken = due
        a, b = self._stall  # samples a … b − 1 are not taken
        for r0, r1 in ((lo, min(due, a)), (max(lo, b), due)):
            if r1 > r0:
                self._take(r0, r1)

    def _take(self, i0: int, i1: int) -> None:
        """Samples ``i0 … i1 − 1`` (sample i at t₀ + (i + 1)/rate) into the queue."""
        self.samples += i1 - i0
        first = max(i0, i1 - QUEUE_SAMPLES)  # more than a queue behind: the rest lost
        self._dropped += first - i0
        k = i1 - first
        t = self._t0 + (np.arange(first, i1) + 1) / self.rate
        v = np.broadcast_to(self._load, (k, self._load.size))
        if self.noise > 0:
            v = v + self._rng.normal(0.0, self.noise, v.shape)
        v = np.clip(v, -self.voltage_range, self.voltage_range)
        self._last = (float(t[-1]), v[-1].copy())
        self._pending.append((t, v))
        self._pending_n += k
        if self._pending_n > QUEUE_SAMPLES:  # the NI source keeps as many between reads
            t_all = np.concatenate([b[0] for b in self._pending])[-QUEUE_SAMPLES:]
            v_all = np.concatenate([b[1] for b in self._pending])[-QUEUE_SAMPLES:]
            self._dropped += self._pending_n - QUEUE_SAMPLES
            self._pending, self._pending_n = [(t_all, v_all)], QUEUE_SAMPLES

    def _first(self) -> None:
        """Take the samples due; the first one, 1/rate after the start, is waited for (as a
        started NI task's first read waits for its first sample)."""
        self._pull()
        if self._last is None:
            time.sleep(max(0.0, self._t0 + 1.0 / self.rate - time.monotonic()))
            self._pull()

    def read(self) -> tuple[float, np.ndarray]:
        """(time [s] on ``time.monotonic``, gauge voltages [V]) of the newest sample."""
        with self._lock:
            if self.closed:
                raise DeviceFault("NI-DAQ (emulated): read after close")
            self._first()
            if self._last is None:  # (stalled from the start)
                return self._t0, self.bias.copy()
            return self._last[0], self._last[1].copy()

    def read_block(self, max_samples: int) -> tuple[np.ndarray, np.ndarray, int]:
        """The samples since the last call, oldest first: (times [s] (n,), volts (n, gauges),
        how many were lost: beyond ``max_samples`` or the queue)."""
        with self._lock:
            if self.closed:
                raise DeviceFault("NI-DAQ (emulated): read after close")
            self._first()
            if not self._pending:
                dropped, self._dropped = self._dropped, 0
                return np.zeros(0), np.zeros((0, self.bias.size)), dropped
            t = np.concatenate([b[0] for b in self._pending])
            v = np.concatenate([b[1] for b in self._pending])
            self._pending, self._pending_n = [], 0
            keep = max(0, min(len(t), int(max_samples)))
            dropped = self._dropped + len(t) - keep
            self._dropped = 0
            return t[len(t) - keep :], v[len(t) - keep :], dropped

    def close(self) -> None:
        """Stop sampling.  Idempotent."""
        self.closed = True
