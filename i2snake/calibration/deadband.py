"""Backlash (deadband) and gain of one tendon-driven DOF: model, sweep, fit and inverse.

Model (``research/algorithms.md`` §2.5, the play operator).  A DOF commanded to ``u`` [rad]
(the joint-space set-point sent to the snake's ``JointActuators``) moves its joint to

    θ = g · p + c,        p_k = clip(p_{k−1}, u_k − b/2, u_k + b/2),

where ``p`` is the *engaged* input: it follows ``u`` at a distance of half the play ``b`` [rad]
(total width of the deadband, input side) once the slack is taken up, and stays put while the
command turns round inside the band.  ``u − p`` ∈ [−b/2, b/2] is the play state.  ``g`` is the
gain (tendon elongation and compliance make it < 1: the joint turns less than commanded) and
``c`` [rad] an offset (zero error of the DOF).  So, once engaged,

    rising:   θ = g·(u − b/2) + c,        falling:  θ = g·(u + b/2) + c.

Sweep: per DOF, triangle waves of growing amplitude about a centre, as a staircase: each
stair is reached within ``ramp_ticks`` commands and then held for ``dwell`` commands, and only
the last sample of a stair (settled) goes into the fit.  The play operator is rate
independent, so this quasi-static sweep identifies the same ``b`` and ``g`` as a continuous
one, without the joint's lag appearing as extra backlash.

Fit: the samples before the first reversal are dropped (the initial play state is unknown);
for a trial ``b`` the model is linear in ``g`` and ``c`` (least squares), and ``b`` is found by
minimising the residual sum of squares over [0, b_max] (grid, then golden section).
Uncertainties are the square roots of the diagonal of σ²·(JᵀJ)⁻¹ at the optimum, with
J = ∂θ/∂(b, g, c) and σ² = RSS/(N − 3) (valid for independent measurement noise).

Inverse (teleoperation): to make the joint follow ``x_d(t)``, command

    u = (x_d − c)/g + (b/2)·tanh(ẋ_d / v₀),

the smoothed form of Tao & Kokotović's inverse ``(b/2)·sign(ẋ_d)``.  While ``x_d`` rises the
command leads by b/2 (the engaged input equals (x_d − c)/g exactly); when it stops, the
command falls back by b/2, which stays inside the band, so the joint holds; when it reverses,
the command jumps across the band.  ``v₀`` [rad/s] sets how sharp that jump is: the error
left is confined to speeds below a few ``v₀``.  The jump is ``b`` within about ``4·v₀/|ẍ_d|``
seconds, which the actuators' velocity limit must allow (choose ``v₀`` accordingly).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from i2snake.calibration.errors import CalibrationDidNotConverge
from i2snake.errors import InvalidInput

#: Plausible tendon gains (joint angle per commanded angle): a fit outside is refused, and so is
#: a calibration file's value outside (a stuck, slipping or wrongly wired DOF, or a typo).
GAIN_RANGE: tuple[float, float] = (0.2, 5.0)
#: Largest plausible play and offset [rad] in a calibration file.  Real plays are hundredths
#: of a radian (the shipped fit: 0.025–0.042); 0.5 rad is a third of a section's bend range,
#: so a larger value is a value in degrees or a failed fit, and would saturate the commands.
MAX_BACKLASH = 0.5
MAX_OFFSET = 0.5

_GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0


# ---------------------------------------------------------------------------------------------
# forward model


def play_operator(u: np.ndarray, backlash: float, p0: float | None = None) -> np.ndarray:
    """The engaged input ``p`` of a deadband of total width ``backlash`` driven by ``u``.

    Args:
        u: Command samples [rad], shape (N,).
        backlash: Total play b ≥ 0 [rad].
        p0: Engaged input before the first sample; default ``u[0] − b/2`` (as if the command
            had arrived from below).
    """
    u = np.asarray(u, dtype=float).reshape(-1)
    h = 0.5 * float(backlash)
    p = np.empty_like(u)
    if u.size == 0:
        return p
    prev = u[0] - h if p0 is None else float(p0)
    for k, uk in enumerate(u):
        lo, hi = uk - h, uk + h
        prev = lo if prev < lo else hi if prev > hi else prev
        p[k] = prev
    return p


@dataclass
class DeadbandDof:
    """One DOF's transmission as the model above, with memory (a small forward simulator).

    Attributes:
        backlash: Total play b [rad].
        gain: Gain g [-].
        offset: Offset c [rad].
        engaged: Current engaged input p [rad] (``None``: set by the first command).
    """

    backlash: float
    gain: float = 1.0
    offset: float = 0.0
    engaged: float | None = None

    def output(self, u: float) -> float:
        """Apply command ``u`` [rad] and return the joint angle θ [rad]."""
        h = 0.5 * self.backlash
        p = u - h if self.engaged is None else min(max(self.engaged, u - h), u + h)
        self.engaged = p
        return self.gain * p + self.offset


def deadband_output(
    u: np.ndarray, backlash: float, gain: float, offset: float = 0.0, p0: float | None = None
) -> np.ndarray:
    """θ = g·p(u) + c for a command sequence (see the module docstring)."""
    return gain * play_operator(u, backlash, p0) + offset


# ---------------------------------------------------------------------------------------------
# sweep


@dataclass(frozen=True)
class Sweep:
    """The command sequence of one DOF's sweep.

    Attributes:
        command: One set-point per command period [rad], shape (T,).
        settled: True on the samples that go into the fit (last of each stair), shape (T,).
    """

    command: np.ndarray
    settled: np.ndarray

    @property
    def ticks(self) -> int:
        """Number of command periods."""
        return int(self.command.size)


def triangle_waypoints(center: float, amplitudes: Sequence[float]) -> np.ndarray:
    """``center → +A₁ → −A₁ → center → +A₂ → …`` for growing amplitudes [rad]."""
    pts = [center]
    for a in amplitudes:
        pts += [center + a, center - a, center]
    return np.asarray(pts, dtype=float)


def triangle_sweep(
    center: float,
    amplitudes: Sequence[float],
    step: float,
    *,
    max_step_per_tick: float,
    dwell: int = 2,
) -> Sweep:
    """Triangle waves of growing amplitude about ``center``, as a settled staircase.

    Args:
        center: Centre of the waves [rad].
        amplitudes: Amplitudes [rad], each > 0 and (for a meaningful sweep) growing; the first
            should exceed the largest backlash expected.
        step: Height of one stair [rad].
        max_step_per_tick: Largest change between two consecutive commands [rad]
            (velocity limit × command period; use a margin).
        dwell: Commands held at each stair before the settled sample (≥ 0).
    """
    amps = [float(a) for a in amplitudes]
    if not amps or any(not math.isfinite(a) or a <= 0 for a in amps):
        raise InvalidInput(f"sweep amplitudes must be positive, got {amplitudes!r}")
    if not (step > 0 and max_step_per_tick > 0) or dwell < 0:
        raise InvalidInput(
            f"sweep step {step!r} and max step per tick {max_step_per_tick!r} must be > 0, "
            f"dwell {dwell!r} ≥ 0"
        )
    ramp = max(1, math.ceil(step / max_step_per_tick - 1e-9))
    cmd: list[float] = []
    settled: list[bool] = []
    wps = triangle_waypoints(center, amps)
    x = wps[0]
    for target in wps[1:]:
        n = max(1, math.ceil(abs(target - x) / step - 1e-9))
        for s in np.linspace(x, target, n + 1)[1:]:
            prev = cmd[-1] if cmd else x
            cmd += list(np.linspace(prev, s, ramp + 1)[1:])
            cmd += [float(s)] * dwell
            settled += [False] * (ramp + dwell - 1) + [True]
        x = target
    return Sweep(np.asarray(cmd, dtype=float), np.asarray(settled, dtype=bool))


# ---------------------------------------------------------------------------------------------
# fit


@dataclass(frozen=True)
class DeadbandFit:
    """Identified deadband and gain of one DOF.

    Attributes:
        name: DOF name.
        backlash, backlash_std: Total play b and its standard uncertainty [rad].
        gain, gain_std: Gain g and its standard uncertainty [-].
        offset, offset_std: Offset c and its standard uncertainty [rad].
        rms_residual: RMS of the fit residuals [rad].
        samples: Number of samples used.
        u, theta, fitted: The samples used (command, measured, model) [rad], for plots.
    """

    name: str
    backlash: float
    backlash_std: float
    gain: float
    gain_std: float
    offset: float
    offset_std: float
    rms_residual: float
    samples: int
    u: np.ndarray
    theta: np.ndarray
    fitted: np.ndarray


def _first_reversal(u: np.ndarray) -> int:
    du = np.diff(u)
    moving = np.flatnonzero(np.abs(du) > 1e-12)
    if moving.size == 0:
        return u.size
    direction = np.sign(du[moving[0]])
    for k in moving:
        if np.sign(du[k]) != direction:
            return int(k)  # u[k] is the turning point
    return u.size


def _linear(p: np.ndarray, theta: np.ndarray) -> tuple[float, float, float]:
    X = np.column_stack([p, np.ones_like(p)])
    coef, *_ = np.linalg.lstsq(X, theta, rcond=None)
    r = theta - X @ coef
    return float(coef[0]), float(coef[1]), float(r @ r)


def fit_deadband(
    name: str,
    u: np.ndarray,
    theta: np.ndarray,
    *,
    min_motion: float = 1e-3,
    gain_range: tuple[float, float] = GAIN_RANGE,
    max_relative_residual: float = 0.1,
    grid: int = 200,
) -> DeadbandFit:
    """Fit backlash ``b``, gain ``g`` and offset ``c`` of one DOF (module docstring).

    Args:
        name: DOF name (used in every error).
        u: Commanded positions [rad] (settled samples, in time order).
        theta: Measured joint angles [rad] at the same samples; NaN = no measurement.
        min_motion: Smallest measured peak-to-peak motion that counts as motion [rad].
        gain_range: Plausible gains; a fit outside is refused.
        max_relative_residual: Largest RMS residual, as a fraction of the measured
            peak-to-peak motion, that counts as a fit.
        grid: Grid points of the search over ``b`` before the golden-section refinement.

    Raises:
        CalibrationDidNotConverge: no (valid) measurements, no motion measured (stuck DOF or
            blind sensor), or a fit that does not explain the data.
    """
    u = np.asarray(u, dtype=float).reshape(-1)
    theta = np.asarray(theta, dtype=float).reshape(-1)
    if u.shape != theta.shape:
        raise InvalidInput(f"{name}: {u.size} commands but {theta.size} measurements")
    if u.size < 8 or not np.all(np.isfinite(u)):
        raise CalibrationDidNotConverge(name, f"too few samples for a fit ({u.size})")
    valid = np.isfinite(theta)
    if valid.sum() < max(8, 0.5 * u.size):
        raise CalibrationDidNotConverge(
            name,
            f"no motion measured: the sensor gave a valid angle in only {int(valid.sum())} "
            f"of {u.size} samples (is the tip in the sensor's view?)",
        )
    k0 = _first_reversal(u)
    u_ptp = float(np.ptp(u))
    sel = np.zeros(u.size, dtype=bool)
    sel[k0:] = True
    sel &= valid
    th = theta[sel]
    measured_ptp = float(np.ptp(theta[valid]))
    if measured_ptp < min_motion or measured_ptp < 0.25 * gain_range[0] * u_ptp:
        raise CalibrationDidNotConverge(
            name,
            f"no motion measured: {measured_ptp:.3g} rad peak-to-peak for {u_ptp:.3g} rad "
            "commanded (the DOF is stuck, or its tendons are off the capstan)",
        )
    if sel.sum() < 8:
        raise CalibrationDidNotConverge(name, "the sweep never reversed: cannot see the backlash")

    u_after = u[k0:]
    b_max = max(float(np.ptp(u_after)) if u_after.size else 0.0, 1e-6)

    def rss(b: float) -> float:
        p = play_operator(u, b)[sel]
        return _linear(p, th)[2]

    bs = np.linspace(0.0, b_max, grid)
    costs = np.array([rss(b) for b in bs])
    i = int(np.argmin(costs))
    lo, hi = bs[max(i - 1, 0)], bs[min(i + 1, grid - 1)]
    x1, x2 = hi - _GOLDEN * (hi - lo), lo + _GOLDEN * (hi - lo)
    f1, f2 = rss(x1), rss(x2)
    for _ in range(60):
        if f1 < f2:
            hi, x2, f2 = x2, x1, f1
            x1 = hi - _GOLDEN * (hi - lo)
            f1 = rss(x1)
        else:
            lo, x1, f1 = x1, x2, f2
            x2 = lo + _GOLDEN * (hi - lo)
            f2 = rss(x2)
        if hi - lo < 1e-10 * max(1.0, b_max):
            break
    b = float(0.5 * (lo + hi))
    if costs[i] < min(f1, f2):
        b = float(bs[i])
    p_all = play_operator(u, b)
    g, c, r2 = _linear(p_all[sel], th)
    n = int(sel.sum())
    fitted = g * p_all[sel] + c
    rms = math.sqrt(r2 / n)

    # uncertainties from the residual covariance
    hstep = max(1e-7, 1e-5 * b_max)
    dp_db = (play_operator(u, b + hstep)[sel] - play_operator(u, max(b - hstep, 0.0))[sel]) / (
        b + hstep - max(b - hstep, 0.0)
    )
    J = np.column_stack([g * dp_db, p_all[sel], np.ones(n)])
    sigma2 = r2 / max(n - 3, 1)
    try:
        cov = sigma2 * np.linalg.inv(J.T @ J)
        std = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    except np.linalg.LinAlgError:
        std = np.full(3, math.inf)

    if not (gain_range[0] <= g <= gain_range[1]):
        raise CalibrationDidNotConverge(
            name,
            f"the fit did not converge: gain {g:.3g} outside the plausible "
            f"[{gain_range[0]:g}, {gain_range[1]:g}] (stuck, slipping or wrongly wired DOF)",
        )
    if b >= 0.98 * b_max:
        raise CalibrationDidNotConverge(
            name,
            f"the fit did not converge: backlash {b:.3g} rad is as large as the sweep "
            f"({b_max:.3g} rad); sweep with larger amplitudes",
        )
    if b > MAX_BACKLASH or abs(c) > MAX_OFFSET:
        raise CalibrationDidNotConverge(
            name,
            f"the fit did not converge: backlash {b:.3g} rad / offset {c:.3g} rad beyond the "
            f"plausible {MAX_BACKLASH:g} / ±{MAX_OFFSET:g} rad (a loose or wrongly wired DOF)",
        )
    if rms > max_relative_residual * measured_ptp:
        raise CalibrationDidNotConverge(
            name,
            f"the fit did not converge: residual {rms:.3g} rad RMS for "
            f"{measured_ptp:.3g} rad of motion (the DOF does not behave as a deadband)",
        )
    return DeadbandFit(
        name=name,
        backlash=b,
        backlash_std=float(std[0]),
        gain=g,
        gain_std=float(std[1]),
        offset=c,
        offset_std=float(std[2]),
        rms_residual=rms,
        samples=n,
        u=u[sel].copy(),
        theta=th.copy(),
        fitted=fitted,
    )


# ---------------------------------------------------------------------------------------------
# inverse (compensation for teleoperation)


def compensate(
    x_d: np.ndarray,
    xdot_d: np.ndarray,
    backlash: np.ndarray,
    gain: np.ndarray,
    offset: np.ndarray | float = 0.0,
    v0: np.ndarray | float = 0.02,
) -> np.ndarray:
    """The motor command that makes the joints follow ``x_d``: smoothed inverse deadband.

    ``u = (x_d − c)/g + (b/2)·tanh(ẋ_d/v₀)`` (module docstring).  Element-wise over DOFs.

    Args:
        x_d: Desired joint angles [rad].
        xdot_d: Desired joint velocities [rad/s].
        backlash: Total play b per DOF [rad].
        gain: Gain g per DOF [-].
        offset: Offset c per DOF [rad].
        v0: Smoothing velocity [rad/s] (> 0).
    """
    v0 = np.asarray(v0, dtype=float)
    if np.any(~(v0 > 0)):
        raise InvalidInput(f"smoothing velocity v0 must be > 0, got {v0.tolist()}")
    g = np.asarray(gain, dtype=float)
    if np.any(~(g > 0)):
        raise InvalidInput(f"gains must be > 0, got {g.tolist()}")
    x_d = np.asarray(x_d, dtype=float)
    xdot_d = np.asarray(xdot_d, dtype=float)
    return (x_d - np.asarray(offset, dtype=float)) / g + 0.5 * np.asarray(
        backlash, dtype=float
    ) * np.tanh(xdot_d / v0)


class DeadbandCompensator:
    """:func:`compensate` over a stream of set-points: differentiates ``x_d`` itself.

    Args:
        backlash, gain, offset: Per-DOF parameters (shape (n,)) [rad], [-], [rad].
        v0: Smoothing velocity [rad/s].
        names: DOF names (for messages and for building from a calibration file).

    ``step(x_d, dt)`` returns the command for the set-point ``x_d`` that follows the previous
    one by ``dt`` [s]; the first call assumes zero velocity.  ``reset()`` forgets the history
    (after a clutch or a hold).
    """

    def __init__(
        self,
        backlash: np.ndarray,
        gain: np.ndarray,
        offset: np.ndarray | None = None,
        *,
        v0: float = 0.02,
        names: Sequence[str] | None = None,
    ) -> None:
        self.backlash = np.asarray(backlash, dtype=float).reshape(-1)
        n = self.backlash.size
        self.gain = np.asarray(gain, dtype=float).reshape(n)
        self.offset = np.zeros(n) if offset is None else np.asarray(offset, float).reshape(n)
        if np.any(~(self.backlash >= 0)) or np.any(~(self.gain > 0)) or not v0 > 0:
            raise InvalidInput(
                f"compensator needs backlash ≥ 0, gain > 0, v0 > 0; got "
                f"{self.backlash.tolist()}, {self.gain.tolist()}, {v0!r}"
            )
        self.v0 = float(v0)
        self.names = tuple(names) if names is not None else tuple(f"dof{i}" for i in range(n))
        self._prev: np.ndarray | None = None

    @classmethod
    def from_tendons(cls, section, names: Sequence[str]) -> DeadbandCompensator:
        """Build from a calibration file's ``tendons`` section, in the order ``names``.

        Args:
            section: A :class:`~i2snake.calibration.files.TendonSection`.
            names: The actuators' DOF names (each must be in the section).
        """
        dofs = [section.dof(n) for n in names]
        return cls(
            [d.backlash_rad for d in dofs],
            [d.gain for d in dofs],
            [d.offset_rad for d in dofs],
            v0=section.smoothing_velocity,
            names=names,
        )

    def reset(self) -> None:
        """Forget the previous set-point."""
        self._prev = None

    def step(self, x_d: np.ndarray, dt: float) -> np.ndarray:
        """Command [rad] for the desired joint angles ``x_d`` [rad], ``dt`` [s] after the last."""
        x = np.asarray(x_d, dtype=float).reshape(self.backlash.size)
        if not dt > 0:
            raise InvalidInput(f"dt must be > 0, got {dt!r}")
        xdot = np.zeros_like(x) if self._prev is None else (x - self._prev) / dt
        self._prev = x.copy()
        return compensate(x, xdot, self.backlash, self.gain, self.offset, self.v0)
