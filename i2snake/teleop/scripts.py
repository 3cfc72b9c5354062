"""Scripted inputs for headless runs: master replay CSV and handle-wrench CSV.

Master CSV, header ``t,x,y,z,qx,qy,qz,qw,grip,pedal``:

* ``t`` [s], increasing; ``x,y,z`` master position in the tracker frame [m];
* ``qx,qy,qz,qw`` orientation (unit quaternion; normalised if within 1e-3 of unit length);
* ``grip`` [rad]; ``pedal`` one of ``none``, ``global``, ``teleop``, ``nullspace``.

Wrench CSV, header ``t,fx,fy,fz,tx,ty,tz``: the wrench applied at the handle, in the F/T
sensor frame [N], [N·m].

Between rows, positions, grip and wrenches are interpolated linearly and orientations by
slerp; the pedal holds its last value.  Before the first row the first row holds, after the
last row the last.  A malformed file gets one line naming the file, the line and the column.
"""

from __future__ import annotations

import bisect
import csv
import io
import math
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np
import pinocchio as pin

from i2snake.backends.base import Pedal
from i2snake.errors import I2SnakeError

MASTER_COLUMNS = ("t", "x", "y", "z", "qx", "qy", "qz", "qw", "grip", "pedal")
WRENCH_COLUMNS = ("t", "fx", "fy", "fz", "tx", "ty", "tz")
PEDAL_NAMES = ("none", "global", "teleop", "nullspace")


class ScriptError(I2SnakeError):
    """A script file is malformed (the message names the file, line and column)."""


def _read_text(path: Path) -> str:
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise ScriptError(f"{path}: file not found") from None
    except IsADirectoryError:
        raise ScriptError(f"{path}: is a folder, not a CSV file") from None
    except OSError as exc:
        raise ScriptError(f"{path}: cannot be read ({exc.strerror or exc})") from None
    if data.startswith(b"\x89MCAP"):
        raise ScriptError(
            f"{path}: an MCAP recording, not a CSV script; re-run a recording with "
            "`i2snake replay FILE`"
        )
    try:
        # utf-8-sig: a byte-order mark (Excel's "CSV UTF-8") is not part of the header
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ScriptError(f"{path}: not UTF-8 text (byte {exc.start}): not a CSV file?") from None


def _read_rows(
    path: Path, columns: tuple[str, ...], text: str | None = None
) -> list[tuple[int, dict[str, str]]]:
    """Rows of a CSV (``text`` if given, else the file), with their line numbers."""
    if text is None:
        text = _read_text(path)
    # universal newlines: \n, \r\n and a lone \r (an old Mac export) all end a line; the csv
    # module had raised "new-line character seen in unquoted field" at a lone \r
    reader = csv.reader(io.StringIO(text, newline=None))
    try:
        header = next(reader)
    except StopIteration:
        raise ScriptError(f"{path}: empty file (expected header {','.join(columns)})") from None
    except csv.Error as exc:
        raise ScriptError(f"{path}: line 1: not CSV ({exc})") from None
    header = [h.strip() for h in header]
    if tuple(header) != columns:
        raise ScriptError(
            f"{path}: line 1: expected header {','.join(columns)}, got {','.join(header)}"
        )
    rows = []
    try:
        numbered = list(enumerate(reader, start=2))
    except csv.Error as exc:
        raise ScriptError(f"{path}: line {reader.line_num}: not CSV ({exc})") from None
    for i, raw in numbered:
        if not raw or all(not c.strip() for c in raw):
            continue
        if len(raw) != len(columns):
            raise ScriptError(f"{path}: line {i}: expected {len(columns)} values, got {len(raw)}")
        rows.append((i, dict(zip(columns, (c.strip() for c in raw), strict=True))))
    if not rows:
        raise ScriptError(f"{path}: no data rows")
    return rows


def _number(path: Path, line: int, col: str, text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise ScriptError(
            f"{path}: line {line}: column {col!r}: expected a number, got {text!r}"
        ) from None
    if not math.isfinite(v):
        raise ScriptError(
            f"{path}: line {line}: column {col!r}: expected a finite number, got {text!r}"
        )
    return v


def _times(path: Path, rows, t: np.ndarray) -> None:
    bad = np.flatnonzero(np.diff(t) <= 0)
    if bad.size:
        line = rows[bad[0] + 1][0]
        raise ScriptError(f"{path}: line {line}: column 't': times must increase")


@dataclass(frozen=True)
class MasterScript:
    """A recorded or scripted master trajectory (see the module docstring)."""

    t: np.ndarray
    position: np.ndarray  # (n, 3) [m]
    quat_xyzw: np.ndarray  # (n, 4)
    grip: np.ndarray  # (n,) [rad]
    pedal: tuple[str, ...]
    source: str = ""
    text: str = field(default="", repr=False)

    @classmethod
    def load(cls, path: str | Path, text: str | None = None) -> MasterScript:
        """Read and validate a master CSV (or its ``text``, named ``path`` in errors)."""
        path = Path(path)
        text = _read_text(path) if text is None else text
        rows = _read_rows(path, MASTER_COLUMNS, text)
        num = np.array(
            [[_number(path, ln, c, r[c]) for c in MASTER_COLUMNS[:-1]] for ln, r in rows]
        )
        pedals = []
        for ln, r in rows:
            if r["pedal"] not in PEDAL_NAMES:
                raise ScriptError(
                    f"{path}: line {ln}: column 'pedal': expected one of {', '.join(PEDAL_NAMES)}, got {r['pedal']!r}"
                )
            pedals.append(r["pedal"])
        q = num[:, 4:8]
        norms = np.linalg.norm(q, axis=1)
        bad = np.flatnonzero(np.abs(norms - 1) > 1e-3)
        if bad.size:
            raise ScriptError(
                f"{path}: line {rows[bad[0]][0]}: columns qx..qw: expected a unit quaternion, "
                f"got norm {norms[bad[0]]:.4g}"
            )
        _times(path, rows, num[:, 0])
        return cls(
            num[:, 0], num[:, 1:4], q / norms[:, None], num[:, 8], tuple(pedals), str(path), text
        )

    @property
    def duration(self) -> float:
        """Time of the last row [s]."""
        return float(self.t[-1])

    def _bracket(self, t: float) -> tuple[int, int, float]:
        ts = self._times
        if t <= ts[0]:
            return 0, 0, 0.0
        if t >= ts[-1]:
            n = len(ts) - 1
            return n, n, 0.0
        j = bisect.bisect_right(ts, t)
        i = j - 1
        return i, j, (t - ts[i]) / (ts[j] - ts[i])

    @cached_property
    def _times(self) -> list[float]:
        """The rows' times as floats (bisected without numpy, every master sample)."""
        return [float(x) for x in self.t]

    def pose(self, t: float) -> np.ndarray:
        """``T_tracker_master`` at time ``t`` [s] (4×4)."""
        i, j, a = self._bracket(t)
        T = np.eye(4)
        T[:3, 3] = (1 - a) * self.position[i] + a * self.position[j]
        quats = self._quaternions
        T[:3, :3] = quats[i].slerp(a, quats[j]).toRotationMatrix()
        return T

    @cached_property
    def _quaternions(self) -> list[pin.Quaternion]:
        """The rows' orientations as pinocchio quaternions (built once, not per sample)."""
        return [pin.Quaternion(q[3], *q[:3]) for q in self.quat_xyzw]

    def grip_at(self, t: float) -> float:
        """Grip [rad] at time ``t``."""
        i, j, a = self._bracket(t)
        return float((1 - a) * self.grip[i] + a * self.grip[j])

    def pedals_at(self, t: float) -> frozenset[Pedal]:
        """The held pedals at time ``t`` (the last row at or before ``t``)."""
        if t < self.t[0]:
            name = self.pedal[0]
        else:
            name = self.pedal[int(np.searchsorted(self.t, t, side="right")) - 1]
        return frozenset() if name == "none" else frozenset({Pedal(name)})


@dataclass(frozen=True)
class WrenchScript:
    """A scripted handle wrench (see the module docstring)."""

    t: np.ndarray
    wrench: np.ndarray  # (n, 6): fx fy fz [N], tx ty tz [N·m]
    source: str = ""
    text: str = field(default="", repr=False)

    @classmethod
    def load(cls, path: str | Path, text: str | None = None) -> WrenchScript:
        """Read and validate a wrench CSV (or its ``text``, named ``path`` in errors)."""
        path = Path(path)
        text = _read_text(path) if text is None else text
        rows = _read_rows(path, WRENCH_COLUMNS, text)
        num = np.array([[_number(path, ln, c, r[c]) for c in WRENCH_COLUMNS] for ln, r in rows])
        _times(path, rows, num[:, 0])
        return cls(num[:, 0], num[:, 1:], str(path), text)

    def at(self, t: float) -> np.ndarray:
        """The wrench at time ``t`` [s] (linear interpolation; held before the first and after
        the last row, as ``np.interp`` does)."""
        ts, rows = self._segments
        if t <= ts[0]:
            return self.wrench[0].copy()
        if t >= ts[-1]:
            return self.wrench[-1].copy()
        i = bisect.bisect_right(ts, t) - 1
        t0, t1 = ts[i], ts[i + 1]  # t0 ≤ t < t1 (times increase: checked on loading)
        a = (t - t0) / (t1 - t0)
        w0, dw = rows[i]
        return w0 + a * dw

    @cached_property
    def _segments(self) -> tuple[list[float], list[tuple[np.ndarray, np.ndarray]]]:
        """The times as floats (bisected without numpy: this runs every physics step) and each
        segment's start row and increment ``wrench[i + 1] − wrench[i]``."""
        w = self.wrench
        return [float(x) for x in self.t], [(w[i], w[i + 1] - w[i]) for i in range(len(w) - 1)]


def held_past_the_end(
    master: MasterScript, wrench: WrenchScript | None, duration: float
) -> list[str]:
    """What a run of ``duration`` [s] holds after its scripts end, in words (one line each):
    the master's last pedal if it is a hands-on mode's (global, nullspace: they move under
    the handle's wrench), the wrench's last row if it is not zero.  A script holds its last
    row (module docstring): a run longer than its script keeps that pedal pressed and that
    push on — a 1.5 N push held 3 s past its script drove the platform into the anatomy
    (381 N of contact) before the arm's collision stop.  (A held teleop pedal with the
    master's last pose held moves nothing: headless ``teleop --master replay:F`` runs 0.5 s
    past its script so.)"""
    out = []
    if master.duration < duration and master.pedal[-1] in ("global", "nullspace"):
        out.append(
            f"{master.source}: the master script ends at {master.duration:g} s with pedal "
            f"{master.pedal[-1]!r} pressed; the run lasts {duration:g} s, so it stays pressed "
            f"for {duration - master.duration:g} s more"
        )
    if wrench is not None and wrench.t[-1] < duration and np.any(wrench.wrench[-1] != 0.0):
        w = ", ".join(f"{x:g}" for x in wrench.wrench[-1])
        out.append(
            f"{wrench.source}: the wrench script ends at {wrench.t[-1]:g} s with ({w}) "
            f"[N, N·m] on the handle; the run lasts {duration:g} s, so that stays on for "
            f"{duration - float(wrench.t[-1]):g} s more"
        )
    return out
