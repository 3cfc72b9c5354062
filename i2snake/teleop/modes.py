"""The three pedal modes of the paper, as a small pure state machine.

* A mode is active only while its pedal is held.
* No pedal, or two or more pedals at once, select nothing (``Mode.NONE``).
* Whenever the mode changes, the platform holds still and the master is clutched: the next
  mode starts from where the robot *is*, never from an old reference, so no command jumps.
"""

from __future__ import annotations

import enum
from collections.abc import Iterable
from dataclasses import dataclass

from i2snake.backends.base import Pedal


class Mode(enum.Enum):
    """Control mode selected by the pedals."""

    NONE = "none"
    GLOBAL = "global"  # hands-on admittance from the handle's wrench
    TELEOP = "teleop"  # master → snake tip (or an instrument) through the dual-step IK
    NULLSPACE = "nullspace"  # handle force → iiwa elbow in the null space; the tip stays still


_PEDAL_MODE = {
    Pedal.GLOBAL: Mode.GLOBAL,
    Pedal.TELEOP: Mode.TELEOP,
    Pedal.NULLSPACE: Mode.NULLSPACE,
}


def mode_for(held: Iterable[Pedal]) -> Mode:
    """The mode selected by the set of held pedals (exactly one pedal → its mode)."""
    held = set(held)
    if len(held) != 1:
        return Mode.NONE
    return _PEDAL_MODE[next(iter(held))]


@dataclass(frozen=True)
class ModeChange:
    """A transition of the mode machine at time ``t`` [s]."""

    t: float
    previous: Mode
    current: Mode

    @property
    def reason(self) -> str:
        """Human-readable cause, for the event log."""
        return f"{self.previous.value} → {self.current.value}"


class ModeMachine:
    """Tracks the active mode from pedal states.

    ``update`` returns a :class:`ModeChange` when the mode changed, else ``None``; the caller
    must then hold the platform and re-anchor (clutch) whatever the new mode integrates from.
    """

    def __init__(self) -> None:
        self.mode = Mode.NONE
        self.since = 0.0
        self._seconds = {m: 0.0 for m in Mode}
        self._current = 0.0  # the current mode's seconds (kept out of the dict: every tick)
        self._last_t: float | None = None
        self._last_held: frozenset[Pedal] | None = None

    @property
    def seconds(self) -> dict[Mode, float]:
        """Time spent in each mode so far [s]."""
        out = dict(self._seconds)
        out[self.mode] = self._current
        return out

    def update(self, t: float, held: Iterable[Pedal]) -> ModeChange | None:
        """Feed the pedals held at time ``t`` [s]."""
        if self._last_t is not None and t > self._last_t:
            self._current += t - self._last_t
        self._last_t = t
        if held is self._last_held:  # the same (immutable) set as last time: the same mode
            return None
        self._last_held = held if isinstance(held, frozenset) else None
        new = mode_for(held)
        if new is self.mode:
            return None
        change = ModeChange(t, self.mode, new)
        self._seconds[self.mode] = self._current
        self.mode, self.since, self._current = new, t, self._seconds[new]
        return change
