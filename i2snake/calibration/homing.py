"""Motor zero per axis: by hard stop (current threshold) or by index, saved as offsets.

Hard stop (EPOS homing methods −3/−4, ``research/hardware_protocols.md`` §1.6): the axis is
driven slowly towards a mechanical stop whose position ``stop_position`` [rad] is known from the
design (for the snake: the straight pose plus the known travel to the stop).  At the stop the
position stops following the command and the position controller's current rises: the
*stall* is the first sample where ``|current| ≥ threshold`` and the measured speed is below
``speed_tolerance``, held for ``hold`` consecutive samples.  The measured position there is the
stop as the encoder sees it, so

    offset = measured_at_stall − stop_position,    q_true = q_measured − offset.

Index: the encoder's index pulse is at a known position; the first rising edge of the index
signal gives ``offset = measured_at_index − index_position`` (the same convention).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from i2snake.calibration.errors import CalibrationDidNotConverge
from i2snake.errors import InvalidInput


@dataclass(frozen=True)
class Stall:
    """Where an axis stalled against its hard stop.

    Attributes:
        index: Sample index of the stall.
        t: Its time [s].
        position: Measured position there [rad].
        current: Measured current there [A].
    """

    index: int
    t: float
    position: float
    current: float


def detect_stall(
    name: str,
    t: np.ndarray,
    position: np.ndarray,
    current: np.ndarray,
    *,
    threshold: float,
    speed_tolerance: float = 0.05,
    hold: int = 3,
) -> Stall:
    """The first stall in a homing trace (current-threshold method, module docstring).

    Args:
        name: Axis name (for the error).
        t: Sample times [s] (N,).
        position: Measured positions [rad] (N,).
        current: Measured motor currents [A] (N,).
        threshold: Current that means "pushing on the stop" [A] (> 0).
        speed_tolerance: Largest measured speed still counted as stopped [rad/s].
        hold: Consecutive samples that must satisfy both conditions.

    Raises:
        CalibrationDidNotConverge: no stall in the trace (no hard stop reached, or the
            threshold is above what the motor gives).
    """
    t = np.asarray(t, dtype=float).reshape(-1)
    x = np.asarray(position, dtype=float).reshape(-1)
    i = np.asarray(current, dtype=float).reshape(-1)
    if not (t.size == x.size == i.size) or t.size < 2:
        raise InvalidInput(f"{name}: homing trace needs equal-length t, position, current")
    if not threshold > 0 or hold < 1:
        raise InvalidInput(f"{name}: threshold must be > 0 and hold ≥ 1")
    dt = np.diff(t)
    speed = np.concatenate([[np.inf], np.abs(np.diff(x)) / np.where(dt > 0, dt, np.inf)])
    ok = (np.abs(i) >= threshold) & (speed <= speed_tolerance)
    run = 0
    for k, good in enumerate(ok):
        run = run + 1 if good else 0
        if run >= hold:
            j = k - hold + 1
            return Stall(j, float(t[j]), float(x[j]), float(i[j]))
    raise CalibrationDidNotConverge(
        name,
        f"no hard stop found: the current reached {np.abs(i).max():.3g} A (threshold "
        f"{threshold:g} A) over {np.ptp(x):.3g} rad of travel",
    )


def offset_from_stall(stall: Stall, stop_position: float) -> float:
    """Homing offset [rad]: ``measured_at_stall − stop_position``."""
    return stall.position - float(stop_position)


def offset_from_index(
    name: str, position: np.ndarray, index_signal: np.ndarray, index_position: float
) -> float:
    """Homing offset [rad] from the first rising edge of the index signal.

    Args:
        name: Axis name (for the error).
        position: Measured positions [rad] (N,).
        index_signal: Index channel (N,), truthy while the index is seen.
        index_position: Known position of the index [rad].
    """
    x = np.asarray(position, dtype=float).reshape(-1)
    s = np.asarray(index_signal).astype(bool).reshape(-1)
    if x.size != s.size:
        raise InvalidInput(f"{name}: position and index traces differ in length")
    edges = np.flatnonzero(s[1:] & ~s[:-1]) + 1
    if edges.size == 0:
        raise CalibrationDidNotConverge(name, "no index pulse seen during the homing motion")
    return float(x[edges[0]]) - float(index_position)


def apply_offsets(q_measured: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """True positions from measured ones: ``q_measured − offsets`` [rad]."""
    return np.asarray(q_measured, dtype=float) - np.asarray(offsets, dtype=float)
