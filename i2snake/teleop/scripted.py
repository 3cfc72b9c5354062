"""Master and pedals played from a :class:`~i2snake.teleop.scripts.MasterScript`.

They are backends like any other (the same checks, the same staleness rule), driven by a
clock function: the simulator's time in headless runs, or the wall clock when a recorded
session is replayed on hardware.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from i2snake.backends.base import Master, MasterSample, Pedals, PedalState
from i2snake.teleop.scripts import MasterScript


class ScriptedMaster(Master):
    """The master pose and grip from a script, sampled at ``rate`` [Hz] (sample and hold).

    Args:
        script: The master script.
        now: The clock [s].
        rate: Sampling rate of the (real) device this stands in for [Hz].
        max_age: Staleness limit [s].
        dropout: Optional ``(t_start, t_end)`` during which no new sample arrives (tests the
            stale-data hold).
    """

    def __init__(
        self,
        script: MasterScript,
        now: Callable[[], float],
        rate: float = 100.0,
        max_age: float = math.inf,
        dropout: tuple[float, float] | None = None,
    ) -> None:
        super().__init__("scripted master", max_age=max_age)
        self.script, self._now, self.rate, self.dropout = script, now, float(rate), dropout

    def now(self) -> float:
        return self._now()

    def _read(self) -> MasterSample:
        t = math.floor(self._now() * self.rate + 1e-9) / self.rate
        if self.dropout is not None and self.dropout[0] <= t < self.dropout[1]:
            t = math.floor(self.dropout[0] * self.rate + 1e-9) / self.rate - 1.0 / self.rate
        return MasterSample(t, self.script.pose(t), self.script.grip_at(t))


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
