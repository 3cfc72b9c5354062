"""Tracker → monitor registration (Kabsch/Horn), scaling limits and pivot calibration.

The monitor frame is the one of :mod:`i2snake.teleop.mapping`: x to the right of the screen,
y down, z into the screen.  Teleoperation needs ``R_monitor_tracker``; the full transform
``T_monitor_tracker`` also places the origin (where the guided motions start).

Two ways to get it:

* :func:`fit_point_pairs` — corresponding points ``p_monitor ≈ R·p_tracker + t`` (optionally
  with a scale, Umeyama): the SVD solution of Kabsch/Horn, with ``det`` correction so that a
  reflection is never returned.
* :func:`fit_axis_motions` — the surgeon holds the master at the origin, then moves it along
  the monitor's axes (+x right, +y down, +z into the screen …) and holds at the end.  Each
  motion's direction is the chord from the origin to the held end point (the mean of the
  samples within 5 % of the farthest one), which a bowed stroke does not tilt;
  the rotation is the Kabsch fit of those directions onto the monitor axes, and the
  translation puts the origin sample at the monitor origin.

Residuals: distances of the points (or of the motion samples from their straight lines)
[m] and the angles between each fitted axis and its monitor axis [rad]; RMS and max.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from i2snake.calibration.errors import CalibrationError
from i2snake.errors import InvalidInput, NotWithinLimits

#: Guided motion names and their unit directions in the monitor frame.
MONITOR_AXES: dict[str, np.ndarray] = {
    "+x": np.array([1.0, 0.0, 0.0]),
    "-x": np.array([-1.0, 0.0, 0.0]),
    "+y": np.array([0.0, 1.0, 0.0]),
    "-y": np.array([0.0, -1.0, 0.0]),
    "+z": np.array([0.0, 0.0, 1.0]),
    "-z": np.array([0.0, 0.0, -1.0]),
}
#: Point pairs whose second principal spread is below this fraction of the first are collinear.
MIN_SPREAD_RATIO = 1e-3
#: Pivot poses whose design matrix has σ_min/σ_max below this are (nearly) single-axis.
MIN_PIVOT_RATIO = 0.02
#: What the surgeon is asked to do for each motion.
MOTION_PROMPTS: dict[str, str] = {
    "origin": "hold the master still at the start point",
    "+x": "move the master to the right of the screen, then hold",
    "-x": "move the master to the left of the screen, then hold",
    "+y": "move the master down the screen, then hold",
    "-y": "move the master up the screen, then hold",
    "+z": "move the master towards the screen, then hold",
    "-z": "move the master away from the screen, then hold",
}


def kabsch(
    p_src: np.ndarray,
    p_dst: np.ndarray,
    weights: np.ndarray | None = None,
    *,
    with_scale: bool = False,
    center: bool = True,
) -> tuple[np.ndarray, np.ndarray, float]:
    """Least-squares ``p_dst ≈ s·R·p_src + t`` (Kabsch/Horn/Umeyama), never a reflection.

    Args:
        p_src, p_dst: Corresponding points (N × 3).
        weights: Non-negative weights (N,), default all 1.
        with_scale: Also fit the scale ``s`` (else ``s = 1``).
        center: Fit a translation (else ``t = 0``: for directions).

    Returns:
        ``(R, t, s)``: rotation (3×3, det +1), translation (3,), scale.
    """
    P = np.asarray(p_src, dtype=float)
    Q = np.asarray(p_dst, dtype=float)
    if P.ndim != 2 or P.shape[1] != 3 or P.shape != Q.shape:
        raise InvalidInput(f"kabsch: expected two N×3 arrays, got {P.shape} and {Q.shape}")
    if not (np.all(np.isfinite(P)) and np.all(np.isfinite(Q))):
        raise InvalidInput("kabsch: points must be finite")
    w = np.ones(P.shape[0]) if weights is None else np.asarray(weights, dtype=float).reshape(-1)
    if w.shape != (P.shape[0],) or np.any(w < 0) or w.sum() <= 0:
        raise InvalidInput("kabsch: weights must be N non-negative numbers, not all zero")
    w = w / w.sum()
    mp = w @ P if center else np.zeros(3)
    mq = w @ Q if center else np.zeros(3)
    Pc, Qc = P - mp, Q - mq
    H = (Pc * w[:, None]).T @ Qc  # Σ w p qᵀ
    U, S, Vt = np.linalg.svd(H)
    d = 1.0 if np.linalg.det(Vt.T @ U.T) >= 0 else -1.0
    D = np.diag([1.0, 1.0, d])
    R = Vt.T @ D @ U.T
    s = 1.0
    if with_scale:
        var = float(w @ (Pc**2).sum(axis=1))
        if var <= 0:
            raise CalibrationError("the registration points all coincide: cannot fit a scale")
        s = float((S * np.diag(D)).sum() / var)
    t = mq - s * R @ mp
    return R, t, s


def _angle(a: np.ndarray, b: np.ndarray) -> float:
    c = float(a @ b / (np.linalg.norm(a) * np.linalg.norm(b)))
    return math.acos(max(-1.0, min(1.0, c)))


@dataclass(frozen=True)
class Registration:
    """A tracker → monitor registration and its residuals.

    Attributes:
        T_monitor_tracker: 4×4 pose of the tracker frame in the monitor frame [m].
        scale: Fitted scale (1 unless fitted with a scale).
        rms_m, max_m: RMS and largest point residual [m].
        rms_rad, max_rad: RMS and largest axis residual [rad] (0 for point pairs).
        points: Number of samples used.
        axis_residuals_rad: Angle residual per guided motion [rad].
    """

    T_monitor_tracker: np.ndarray
    scale: float
    rms_m: float
    max_m: float
    rms_rad: float
    max_rad: float
    points: int
    axis_residuals_rad: dict[str, float]

    @property
    def R_monitor_tracker(self) -> np.ndarray:
        """The rotation part, as teleoperation's mapping takes it."""
        return self.T_monitor_tracker[:3, :3].copy()


def _pose(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


def fit_point_pairs(
    p_tracker: np.ndarray, p_monitor: np.ndarray, *, with_scale: bool = False
) -> Registration:
    """Registration from corresponding points (tracker frame → monitor frame) [m]."""
    P = np.asarray(p_tracker, dtype=float)
    if P.ndim != 2 or P.shape[0] < 3:
        raise CalibrationError(f"registration needs at least 3 point pairs, got {len(P)}")
    # a rotation about the line through (nearly) collinear points is not determined: Kabsch
    # would return an arbitrary one with a near-zero residual
    sv = np.linalg.svd(P - P.mean(axis=0), compute_uv=False)
    if sv[0] == 0.0 or sv[1] < MIN_SPREAD_RATIO * sv[0]:
        raise CalibrationError(
            "registration: the points are (nearly) collinear or coincident; "
            "spread them over a plane or a volume"
        )
    R, t, s = kabsch(P, p_monitor, with_scale=with_scale)
    r = np.linalg.norm(np.asarray(p_monitor) - (s * P @ R.T + t), axis=1)
    T = _pose(R, t)
    return Registration(
        T, s, float(np.sqrt((r**2).mean())), float(r.max()), 0.0, 0.0, int(P.shape[0]), {}
    )


def fit_axis_motions(
    motions: Mapping[str, np.ndarray],
    origin: np.ndarray | None = None,
    *,
    min_length: float = 0.03,
    max_line_rms: float = 0.01,
    max_axis_error: float = math.radians(10.0),
) -> Registration:
    """Registration from guided motions along the monitor's axes.

    Args:
        motions: Motion name (``"+x"``, ``"-y"`` … see :data:`MONITOR_AXES`) → tracker
            positions of the master during that motion (N × 3) [m], in time order.  Each
            direction is measured from its own stroke's start, so a stroke may start where
            the previous one ended.  At least two non-parallel axes.
        origin: Tracker positions held at the origin (M × 3) [m]; default: the motions'
            first samples.
        min_length: Shortest motion accepted [m].
        max_line_rms: Largest RMS distance of a motion's samples from its line [m].
        max_axis_error: Largest angle between a fitted axis and its monitor axis [rad]
            (a bigger one means the surgeon moved along the wrong axis).

    Raises:
        CalibrationError: naming the motion that is too short, not straight or off-axis.
    """
    names = [n for n in motions if n in MONITOR_AXES]
    unknown = [n for n in motions if n not in MONITOR_AXES]
    if unknown:
        raise InvalidInput(
            f"unknown guided motion {unknown[0]!r}; valid: {', '.join(MONITOR_AXES)}"
        )
    dirs, axes, line_res, starts = [], [], [], []
    for n in names:
        P = np.asarray(motions[n], dtype=float)
        if P.ndim != 2 or P.shape[1] != 3 or P.shape[0] < 3:
            raise CalibrationError(f"motion {n}: needs at least 3 samples, got {len(P)}")
        if not np.all(np.isfinite(P)):
            raise CalibrationError(f"motion {n}: the tracker lost the master (non-finite samples)")
        far = P[int(np.argmax(np.linalg.norm(P - P[0], axis=1)))]
        length = float(np.linalg.norm(far - P[0]))
        if length < min_length:
            raise CalibrationError(
                f"motion {n}: moved only {length * 1e3:.1f} mm; move at least "
                f"{min_length * 1e3:.0f} mm along the monitor's axis"
            )
        # direction: the chord from the start to the held end point (robust to a bowed
        # stroke); the straightness check uses the principal axis
        dist = np.linalg.norm(P - P[0], axis=1)
        # from the stroke's own start, not the origin: a surgeon follows the prompts one after
        # another and starts each stroke where the last one ended
        start = P[dist <= 0.05 * length].mean(axis=0)
        end = P[dist >= 0.95 * length].mean(axis=0)
        d = (end - start) / np.linalg.norm(end - start)
        c = P.mean(axis=0)
        _, _, Vt = np.linalg.svd(P - c)
        axis = Vt[0]
        off = (P - c) - np.outer((P - c) @ axis, axis)
        rms = float(np.sqrt((off**2).sum(axis=1).mean()))
        if rms > max_line_rms:
            raise CalibrationError(
                f"motion {n}: not straight ({rms * 1e3:.1f} mm RMS off its line > "
                f"{max_line_rms * 1e3:.0f} mm); repeat it in one straight stroke"
            )
        dirs.append(d)
        axes.append(MONITOR_AXES[n])
        line_res.append(np.linalg.norm(off, axis=1))
        starts.append(P[0])
    A = np.array(axes)
    if len(names) < 2 or np.linalg.matrix_rank(A) < 2:
        raise CalibrationError(
            f"registration needs motions along at least two different monitor axes, got {names}"
        )
    R, _, _ = kabsch(np.array(dirs), A, center=False)
    ang = {n: _angle(R @ d, a) for n, d, a in zip(names, dirs, axes, strict=True)}
    worst = max(ang, key=ang.get)
    if ang[worst] > max_axis_error:
        raise CalibrationError(
            f"motion {worst}: {math.degrees(ang[worst]):.1f}° off the monitor axis after the fit "
            f"(> {math.degrees(max_axis_error):.0f}°); repeat it along the screen's "
            f"{worst[1]} axis"
        )
    o = np.asarray(origin, dtype=float).reshape(-1, 3) if origin is not None else np.array(starts)
    p0 = o.mean(axis=0)
    T = _pose(R, -R @ p0)
    r = np.concatenate([*line_res, np.linalg.norm(o - p0, axis=1)])
    angs = np.array(list(ang.values()))
    return Registration(
        T_monitor_tracker=T,
        scale=1.0,
        rms_m=float(np.sqrt((r**2).mean())),
        max_m=float(r.max()),
        rms_rad=float(np.sqrt((angs**2).mean())),
        max_rad=float(angs.max()),
        points=int(r.size),
        axis_residuals_rad=ang,
    )


def check_scale(scale: float, limits: Sequence[float] = (0.05, 1.0)) -> float:
    """Refuse a motion scale outside ``limits`` = (min, max) (hand → target, [-])."""
    lo, hi = float(limits[0]), float(limits[1])
    if not (0 < lo <= hi <= 10):
        raise InvalidInput(f"scale limits must satisfy 0 < min ≤ max ≤ 10, got {tuple(limits)}")
    s = float(scale)
    if not (math.isfinite(s) and lo <= s <= hi):
        raise NotWithinLimits("motion scale", s, lo, hi)
    return s


@dataclass(frozen=True)
class Pivot:
    """Result of a pivot calibration.

    Attributes:
        p_tip_in_marker: Tip offset in the marker frame [m].
        p_pivot_in_tracker: The fixed pivot point in the tracker frame [m].
        rms_m, max_m: Residuals of ``R_i·p_tip + t_i − p_pivot`` [m].
    """

    p_tip_in_marker: np.ndarray
    p_pivot_in_tracker: np.ndarray
    rms_m: float
    max_m: float


def pivot_calibration(T_tracker_marker: Sequence[np.ndarray]) -> Pivot:
    """Tip offset and pivot point from marker poses pivoting about a fixed tip (least squares
    on ``R_i·p_tip − p_pivot = −t_i``)."""
    Ts = [np.asarray(T, dtype=float) for T in T_tracker_marker]
    if len(Ts) < 4:
        raise CalibrationError(f"pivot calibration needs at least 4 poses, got {len(Ts)}")
    A = np.vstack([np.hstack([T[:3, :3], -np.eye(3)]) for T in Ts])
    b = -np.concatenate([T[:3, 3] for T in Ts])
    sv = np.linalg.svd(A, compute_uv=False)
    # the smallest singular value over the largest is about half the poses' RMS tilt [rad]
    # about their least-turned axis: below ~2°, noise decides the tip (0.1 mm → 10s of mm)
    if sv[-1] < MIN_PIVOT_RATIO * sv[0]:
        raise CalibrationError(
            "pivot calibration: the poses do not rotate about two axes (tilt the tool "
            "at least ±10° in two directions about its tip)"
        )
    x, *_ = np.linalg.lstsq(A, b, rcond=None)
    r = np.linalg.norm((A @ x - b).reshape(-1, 3), axis=1)
    return Pivot(x[:3], x[3:], float(np.sqrt((r**2).mean())), float(r.max()))
