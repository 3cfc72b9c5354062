"""Clocks for the runtime: simulated time that steps deterministically, and wall time that
keeps deadlines and counts the misses.

The loop is always *read → update → send → wait for the next tick*; only ``wait_next`` knows
whether time is simulated or real, so the control code cannot tell them apart.
"""

from __future__ import annotations

import gc
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from i2snake.errors import InvalidInput

#: Whether a headless run ends cleanly on Ctrl-C/SIGTERM (hold, summary, closed recording):
#: the ``i2snake`` command line sets it for the length of a command.  A library caller keeps
#: Python's own handling (a ``KeyboardInterrupt`` ends its loop).
CLEAN_STOPS = [False]


@dataclass
class Rate:
    """A task that runs every ``period`` [s] of the base tick (e.g. the master at 100 Hz).

    Attributes:
        name: Task name, for reports.
        period: Its period [s]; a whole multiple of the clock's tick.
        runs: How many times it has run.
    """

    name: str
    period: float
    runs: int = 0

    def hz(self) -> float:
        """Nominal rate [Hz]."""
        return 1.0 / self.period


class SimClock:
    """Simulated time: ``wait_next`` advances by one tick and calls ``step`` (the simulator).

    Args:
        tick: Base period [s] (the physics step, 1 ms).
        step: Called once per tick to advance the world (e.g. ``World.step``).
    """

    realtime = False

    def __init__(self, tick: float, step: Callable[[], None] | None = None) -> None:
        if not tick > 0:
            raise InvalidInput(f"tick must be > 0, got {tick}")
        self.tick = float(tick)
        self.ticks = 0
        self._step = step or (lambda: None)
        self.deadline_misses = 0

    def now(self) -> float:
        """Simulated time [s] (an integer number of ticks: exact, no drift)."""
        return self.ticks * self.tick

    def wait_next(self) -> None:
        """Advance the world by one tick."""
        self._step()
        self.ticks += 1


@dataclass
class WallClock:
    """Wall time on ``time.monotonic``: ``wait_next`` sleeps until the next deadline.

    A tick whose work ran past its deadline counts as a miss; the clock then re-synchronises
    (it does not try to catch up with a burst of short ticks).
    """

    tick: float
    realtime: bool = True
    ticks: int = 0
    deadline_misses: int = 0
    worst_overrun: float = 0.0
    _t0: float = field(default_factory=time.monotonic)
    _next: float = math.nan

    def __post_init__(self) -> None:
        if not self.tick > 0:
            raise InvalidInput(f"tick must be > 0, got {self.tick}")
        self._next = self._t0 + self.tick

    def now(self) -> float:
        """Seconds since the clock started."""
        return time.monotonic() - self._t0

    def wait_next(self) -> None:
        """Sleep until the next tick's deadline (or count a miss)."""
        now = time.monotonic()
        if now > self._next:
            self.deadline_misses += 1
            self.worst_overrun = max(self.worst_overrun, now - self._next)
            self._next = now + self.tick
        else:
            time.sleep(self._next - now)
            self._next += self.tick
        self.ticks += 1


def divides(period: float, tick: float) -> bool:
    """True if ``period`` is a whole number of ``tick`` (within 1e-9 relative)."""
    n = round(period / tick)
    return n >= 1 and abs(n * tick - period) <= 1e-9 * period


class PacedSimClock(SimClock):
    """Simulated time kept in step with the wall clock (a live device in the loop, such as an
    OpenIGTLink master, streams in real time); ticks that run late count as misses."""

    realtime = True

    def __init__(self, tick: float, step: Callable[[], None] | None = None) -> None:
        super().__init__(tick, step)
        self._t0 = time.monotonic()

    def wait_next(self) -> None:
        super().wait_next()
        ahead = self.now() - (time.monotonic() - self._t0)
        if ahead > 0:
            time.sleep(ahead)
        elif ahead < -self.tick:
            self.deadline_misses += 1


class GcPauses:
    """The heap frozen for a control loop, and the garbage collector's pauses measured.

    A full (generation-2) collection stops every Python thread — the drivers' receive and
    watchdog threads too — for as long as it takes to traverse every tracked object: 25–30 ms
    for the ~66,000 objects of the imported runtime on this 2-core machine, 130–220 ms for the
    ~200,000 of a long test session.  That is longer than the EPOS2 heartbeat-consumer time
    (50 ms) and the FRI latency budget.  Entering the context freezes (:func:`gc.freeze`)
    everything built so far — models, backends, the world: long-lived by construction — so
    later collections traverse only what is allocated after.  Contexts nest: an inner one
    freezes what was built since the outer one; the outermost unfreezes the heap when it ends.

    Args:
        collect: Collect the garbage first (the outermost context only).  Not while devices
            stream: the collection is itself the pause this avoids (here, 100 ms before the
            first tick, and the arm's feedback was stale).  Without it, garbage made before
            the loop is frozen with the rest until the context ends.

    Attributes:
        collections: Collections that ran inside the context.
        max_pause: The longest of them [s].
    """

    _depth = 0

    def __init__(self, collect: bool = False) -> None:
        self.collect = collect
        self.collections = 0
        self.max_pause = 0.0
        self._started = 0.0

    def _on_gc(self, phase: str, info: dict) -> None:
        if phase == "start":
            self._started = time.perf_counter()
        elif self._started:
            self.collections += 1
            self.max_pause = max(self.max_pause, time.perf_counter() - self._started)
            self._started = 0.0

    def __enter__(self) -> GcPauses:
        if GcPauses._depth == 0 and self.collect:
            gc.collect()
        gc.freeze()
        GcPauses._depth += 1
        gc.callbacks.append(self._on_gc)
        return self

    def __exit__(self, *exc: object) -> None:
        gc.callbacks.remove(self._on_gc)
        GcPauses._depth -= 1
        if GcPauses._depth == 0:
            gc.unfreeze()


def tick_cost_stats(log: list[tuple[float, str]], budget: float) -> dict:
    """Per mode (and ``all``): ticks, median, 99th percentile and largest tick cost [s], and
    the ticks over ``budget`` [s] (the tick period) — ``i2snake bench loop``'s numbers from
    ``run_scenario(..., tick_log=)``'s ``(seconds, mode)`` pairs."""
    import numpy as np

    out: dict = {}
    modes = sorted({m for _, m in log})
    for name in [*modes, "all"]:
        dt = np.array([c for c, m in log if name in ("all", m)], dtype=float)
        if dt.size == 0:
            continue
        out[name] = {
            "ticks": int(dt.size),
            "median_s": float(np.median(dt)),
            "p99_s": float(np.percentile(dt, 99)),
            "max_s": float(dt.max()),
            "over_budget": int(np.count_nonzero(dt > budget)),
        }
    return out
