"""Master and pedals played from a :class:`~i2snake.teleop.scripts.MasterScript`.

They are backends like any other (the same checks, the same staleness rule), driven by a
clock function: the simulator's time in headless runs, or the wall clock when a recorded
session is replayed on hardware.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pinocchio as pin

from i2snake.backends.base import Master, MasterSample, Pedals, PedalState
from i2snake.teleop.scripts import MasterScript


class TrackerNoise:
    """Gaussian noise on master poses, held over each sample period: sample ``k`` (the one at
    ``floor(t · rate)``) gets its own draw from ``(seed, k)``, whatever the order or number of
    reads, so that a sample read at every 1 ms tick is the same sample and a replay sees the
    noise its run saw.

    Args:
        position: σ on each axis of the tracker frame [m].
        rotation: σ of each component of a rotation vector, applied in the tracker frame [rad].
        rate: The master's sample rate [Hz].
        seed: The scenario's seed.
    """

    def __init__(self, position: float, rotation: float, rate: float, seed: int = 0) -> None:
        if not (position >= 0.0 and rotation >= 0.0 and rate > 0.0):
            raise ValueError(f"expected σ >= 0 and rate > 0, got {position}, {rotation}, {rate}")
        self.position, self.rotation, self.rate = float(position), float(rotation), float(rate)
        self.seed = int(seed)
        self._k: int | None = None
        self._dp = np.zeros(3)
        self._R = np.eye(3)

    def _draw(self, k: int) -> None:
        rng = np.random.default_rng([self.seed, abs(k), int(k < 0)])
        self._dp = rng.normal(0.0, self.position, 3) if self.position else np.zeros(3)
        w = rng.normal(0.0, self.rotation, 3) if self.rotation else np.zeros(3)
        self._R = pin.exp3(w)
        self._k = k

    def apply(self, T: np.ndarray, t: float) -> np.ndarray:
        """``T`` (4×4, tracker frame) with the noise of the sample at ``t`` [s] (a new array)."""
        k = math.floor(t * self.rate + 1e-9)
        if k != self._k:
            self._draw(k)
        out = np.array(T, dtype=float)
        out[:3, :3] = self._R @ out[:3, :3]
        out[:3, 3] += self._dp
        return out


def tracker_noise(scenario) -> TrackerNoise | None:
    """The scenario's ``master_noise`` at its master rate and seed; None for none."""
    n = scenario.master_noise
    if not n.any:
        return None
    return TrackerNoise(n.position, n.rotation, scenario.teleop.rates.master, scenario.seed)


class ScriptedMaster(Master):
    """The master pose and grip from a script, sampled at ``rate`` [Hz] (sample and hold).

    Args:
        script: The master script.
        now: The clock [s].
        rate: Sampling rate of the (real) device this stands in for [Hz].
        max_age: Staleness limit [s].
        dropout: Optional ``(t_start, t_end)`` during which no new sample arrives (tests the
            stale-data hold).
        noise: The tracker's noise on each sample (optional).
    """

    def __init__(
        self,
        script: MasterScript,
        now: Callable[[], float],
        rate: float = 100.0,
        max_age: float = math.inf,
        dropout: tuple[float, float] | None = None,
        noise: TrackerNoise | None = None,
    ) -> None:
        super().__init__("scripted master", max_age=max_age)
        self.script, self._now, self.rate, self.dropout = script, now, float(rate), dropout
        self.noise = noise

    def now(self) -> float:
        return self._now()

    def _read(self) -> MasterSample:
        t = math.floor(self._now() * self.rate + 1e-9) / self.rate
        if self.dropout is not None and self.dropout[0] <= t < self.dropout[1]:
            t = math.floor(self.dropout[0] * self.rate + 1e-9) / self.rate - 1.0 / self.rate
        T = self.script.pose(t)
        if self.noise is not None:
            T = self.noise.apply(T, t)
        return MasterSample(t, T, self.script.grip_at(t))


class ScriptedPedals(Pedals):
    """The pedals from the script's ``pedal`` column."""

    def __init__(self, script: MasterScript, now: Callable[[], float]) -> None:
        super().__init__("scripted pedals")
        self.script, self._now = script, now
        self._span = (math.inf, -math.inf)  # [from, until) over which the cached state holds
        self._held: frozenset = frozenset()

    def now(self) -> float:
        return self._now()

    def _read(self) -> PedalState:
        t = self._now()
        lo, hi = self._span
        if not lo <= t < hi:  # the pedals change only at script rows: look up once per row
            self._held = self.script.pedals_at(t)
            ts = self.script.t
            j = int(np.searchsorted(ts, t, side="right"))
            self._span = (ts[j - 1] if j > 0 else -math.inf, ts[j] if j < len(ts) else math.inf)
        return PedalState(t, self._held)
