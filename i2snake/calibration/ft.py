"""Force/torque sensor: bias at rest (with a rest check) and an axis check with known loads.

Bias: the mean of N wrench samples taken with the handle untouched.  Before it is accepted the
samples must show rest: on every axis the standard deviation is below a threshold (nobody
holds the handle, no vibration) and the drift over the window — slope of a least-squares line
× window length — is below another (nothing is settling or sliding).  The bias is then known to
σ/√N per axis.  (ATI's own libraries bias the raw gauge voltages before the calibration
matrix; for a linear sensor, biasing the wrench is equivalent.  The ``.cal`` file itself is
parsed by ``drivers/ati``.)

Axis check: with known wrenches ``W_applied`` (K × 6, K ≥ 6, spanning the six axes) applied
to the biased sensor and the readings ``W_measured``, the least-squares sensitivity matrix
``S`` with ``W_measured ≈ W_applied · Sᵀ`` gives per-axis gain errors ``S_ii − 1`` and the
cross-talk ``S_ij · fs_j / fs_i`` (i ≠ j) as a fraction of each axis' full scale ``fs``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from i2snake.calibration.errors import CalibrationError, NotAtRest
from i2snake.errors import InvalidInput

AXES: tuple[str, ...] = ("fx", "fy", "fz", "tx", "ty", "tz")
UNITS: tuple[str, ...] = ("N", "N", "N", "N·m", "N·m", "N·m")
#: ATI Mini40 SI-80-4 rated ranges (Fx, Fy 80 N; Fz 240 N; torques 4 N·m)
MINI40_FULL_SCALE: tuple[float, ...] = (80.0, 80.0, 240.0, 4.0, 4.0, 4.0)


@dataclass(frozen=True)
class RestLimits:
    """What counts as "at rest" for the bias samples.

    Attributes:
        force_std: Largest standard deviation of a force axis [N].
        torque_std: Largest standard deviation of a torque axis [N·m].
        force_drift: Largest drift of a force axis over the window [N].
        torque_drift: Largest drift of a torque axis over the window [N·m].
    """

    force_std: float = 0.5
    torque_std: float = 0.02
    force_drift: float = 0.3
    torque_drift: float = 0.012

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        std = np.array([self.force_std] * 3 + [self.torque_std] * 3)
        drift = np.array([self.force_drift] * 3 + [self.torque_drift] * 3)
        return std, drift


@dataclass(frozen=True)
class FTBias:
    """Bias of the F/T sensor.

    Attributes:
        bias: (fx, fy, fz, tx, ty, tz) to subtract [N, N·m].
        bias_std: Standard uncertainty of each component [N, N·m].
        noise_std: Standard deviation of the samples per axis [N, N·m].
        drift: Drift per axis over the window [N, N·m].
        samples: Number of samples.
    """

    bias: np.ndarray
    bias_std: np.ndarray
    noise_std: np.ndarray
    drift: np.ndarray
    samples: int


def _as_wrenches(w: np.ndarray, what: str) -> np.ndarray:
    a = np.asarray(w, dtype=float)
    if a.ndim != 2 or a.shape[1] != 6:
        raise InvalidInput(f"{what}: expected an N×6 array of wrenches, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise InvalidInput(f"{what}: wrenches must be finite")
    return a


def estimate_bias(
    t: np.ndarray,
    wrenches: np.ndarray,
    limits: RestLimits | None = None,
) -> FTBias:
    """Bias from samples at rest.

    Args:
        t: Sample times [s], shape (N,).
        wrenches: Readings (N × 6) [N, N·m] (raw, or with a previous bias removed — the
            result is then the correction to add to that bias).
        limits: The rest check's thresholds.

    Raises:
        NotAtRest: an axis is too noisy or drifts: "the handle is not at rest: …".
    """
    limits = limits or RestLimits()
    W = _as_wrenches(wrenches, "bias samples")
    t = np.asarray(t, dtype=float).reshape(-1)
    if t.size != W.shape[0] or W.shape[0] < 10:
        raise InvalidInput(f"bias needs at least 10 samples with times, got {W.shape[0]}")
    mean = W.mean(axis=0)
    std = W.std(axis=0, ddof=1)
    span = float(t[-1] - t[0])
    tc = t - t.mean()
    den = float(tc @ tc)
    slope = (tc @ (W - mean)) / den if den > 0 else np.zeros(6)
    drift = np.abs(slope) * span
    std_max, drift_max = limits.arrays()
    bad = [
        f"{AXES[i]} std {std[i]:.3g} {UNITS[i]} > {std_max[i]:g}"
        for i in range(6)
        if std[i] > std_max[i]
    ] + [
        f"{AXES[i]} drifts {drift[i]:.3g} {UNITS[i]} in {span:.2f} s > {drift_max[i]:g}"
        for i in range(6)
        if drift[i] > drift_max[i]
    ]
    if bad:
        raise NotAtRest(
            "the handle is not at rest: " + "; ".join(bad) + " (let go of the handle and retry)"
        )
    n = W.shape[0]
    return FTBias(mean, std / math.sqrt(n), std, drift, n)


@dataclass(frozen=True)
class AxisCheck:
    """Result of the known-load check.

    Attributes:
        sensitivity: S (6×6), measured ≈ S · applied.
        gain_error: S_ii − 1 per axis [-].
        crosstalk: Off-diagonal S_ij·fs_j/fs_i (zero diagonal) [-, fraction of full scale].
        max_crosstalk: Largest |cross-talk| [-].
        rms_residual: RMS of the linear fit's residuals per axis [N, N·m].
    """

    sensitivity: np.ndarray
    gain_error: np.ndarray
    crosstalk: np.ndarray
    max_crosstalk: float
    rms_residual: np.ndarray


def check_axes(
    applied: np.ndarray,
    measured: np.ndarray,
    full_scale: Sequence[float] = MINI40_FULL_SCALE,
) -> AxisCheck:
    """Per-axis gain error and cross-talk from known loads (module docstring).

    Args:
        applied: Known wrenches (K × 6, K ≥ 6, rank 6) [N, N·m].
        measured: Biased readings under them (K × 6) [N, N·m].
        full_scale: Rated range per axis [N, N·m] (normalises the cross-talk).
    """
    A = _as_wrenches(applied, "applied loads")
    M = _as_wrenches(measured, "measured loads")
    if A.shape != M.shape:
        raise InvalidInput(f"{A.shape[0]} applied loads but {M.shape[0]} measured")
    if A.shape[0] < 6 or np.linalg.matrix_rank(A, tol=1e-9 * max(1.0, np.abs(A).max())) < 6:
        raise CalibrationError(
            "the known loads do not load all six axes independently: need at least 6 loads "
            f"of rank 6, got {A.shape[0]} of rank {np.linalg.matrix_rank(A)}"
        )
    St, *_ = np.linalg.lstsq(A, M, rcond=None)  # M ≈ A · Sᵀ
    S = St.T
    fs = np.asarray(full_scale, dtype=float).reshape(6)
    cross = S * fs[None, :] / fs[:, None]
    np.fill_diagonal(cross, 0.0)
    r = M - A @ St
    return AxisCheck(
        sensitivity=S,
        gain_error=np.diag(S) - 1.0,
        crosstalk=cross,
        max_crosstalk=float(np.abs(cross).max()),
        rms_residual=np.sqrt((r**2).mean(axis=0)),
    )


def standard_loads(force: float = 10.0, torque: float = 0.5) -> np.ndarray:
    """Twelve known wrenches: ± ``force`` [N] on each force axis, ± ``torque`` [N·m] on each
    torque axis (the usual weights-and-lever set)."""
    out = []
    for i in range(6):
        mag = force if i < 3 else torque
        for s in (1.0, -1.0):
            w = np.zeros(6)
            w[i] = s * mag
            out.append(w)
    return np.array(out)
