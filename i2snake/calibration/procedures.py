"""The calibration procedures, over the backend roles only (sim and real look the same).

Each procedure drives devices through their public role methods, lets time pass with
``advance()`` (the sim steps one command period; on hardware the runtime waits for the next
tick), reports progress through ``progress(done, total, label)`` and returns a result with the
identified values and what is needed for plots.  Nothing here reads a ``ground_truth_*``
attribute: the comparison with the truth is the caller's business, after the fit.

A procedure that cannot identify something raises a
:class:`~i2snake.calibration.errors.CalibrationError` naming the DOF/axis/motion; it writes no
file (saving is a separate step, :func:`i2snake.calibration.files.update_calibration`).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from i2snake.backends.base import (
    Backend,
    ForceSensor,
    JointActuators,
    Master,
    StaleData,
    Wrench,
)
from i2snake.backends.returning import returning_safely
from i2snake.calibration import deadband, ft, homing, payload, registration
from i2snake.calibration.deadband import DeadbandFit
from i2snake.calibration.errors import CalibrationDidNotConverge, CalibrationError, NotAtRest
from i2snake.calibration.files import (
    Calibration,
    DofEntry,
    FTSection,
    HomingSection,
    MasterSection,
    PayloadSection,
    TendonSection,
    finite,
)
from i2snake.calibration.sensors import PoseSensor, joint_angle_from_tip_pose
from i2snake.errors import InvalidInput, NameNotFound

log = logging.getLogger(__name__)

ProgressFn = Callable[[int, int, str], None]
AdvanceFn = Callable[[], None]


def _no_progress(done: int, total: int, label: str) -> None:
    return None


def device_ids(**devices: Backend | None) -> dict[str, str]:
    """Role → device id for the calibration file (``device_id`` attribute if the backend has
    one — a serial number — else its ``name``).  Example: ``device_ids(snake=acts)``."""
    return {
        role: str(getattr(b, "device_id", None) or b.name)
        for role, b in devices.items()
        if b is not None
    }


def _ramp(
    actuators: JointActuators,
    advance: AdvanceFn,
    q_from: np.ndarray,
    q_to: np.ndarray,
    speed_fraction: float,
) -> None:
    """Move all axes from ``q_from`` to ``q_to`` in straight line at a fraction of the limit."""
    step = speed_fraction * actuators.velocity_limit * actuators.command_period
    n = int(np.max(np.ceil(np.abs(q_to - q_from) / np.maximum(step, 1e-12)))) if q_to.size else 0
    for s in np.linspace(0.0, 1.0, n + 1)[1:]:
        actuators.command(q_from + s * (q_to - q_from))
        advance()


# ---------------------------------------------------------------------------------------------
# tendons


@dataclass(frozen=True)
class TendonSweepConfig:
    """Parameters of the tendon sweep.

    Attributes:
        amplitude_fractions: Triangle amplitudes as fractions of each DOF's free half-range
            about the centre (growing).
        step: Stair height [rad].
        dwell: Commands held per stair before the settled sample.  The joint must have
            settled by then (≳ 5 time constants of its lag; a joint still moving looks like
            extra backlash): 5 periods = 50 ms at 100 Hz.
        speed_fraction: Commanded speed as a fraction of the velocity limit.
        margin: Distance kept from the joint limits [rad].
        smoothing_velocity: v₀ stored for the teleop inverse [rad/s].
    """

    amplitude_fractions: tuple[float, ...] = (0.15, 0.3, 0.5)
    step: float = 0.03
    dwell: int = 5
    speed_fraction: float = 0.6
    margin: float = 0.05
    smoothing_velocity: float = 0.02


@dataclass(frozen=True)
class TendonResult:
    """Identified deadband and gain of every swept DOF.

    Attributes:
        fits: One :class:`~i2snake.calibration.deadband.DeadbandFit` per DOF, in sweep order.
        center: The centre of the sweeps (7) [rad].
        smoothing_velocity: v₀ for the inverse [rad/s].
    """

    fits: list[DeadbandFit]
    center: np.ndarray
    smoothing_velocity: float

    def fit(self, name: str) -> DeadbandFit:
        """The fit of DOF ``name``."""
        for f in self.fits:
            if f.name == name:
                return f
        raise NameNotFound("swept DOF", name, [f.name for f in self.fits])

    def section(self, date: str) -> TendonSection:
        """The ``tendons`` section of a calibration file."""
        return TendonSection(
            date=date,
            smoothing_velocity=self.smoothing_velocity,
            dofs=[
                DofEntry(
                    name=f.name,
                    backlash_rad=max(0.0, float(f.backlash)),
                    backlash_std_rad=finite(f.backlash_std),
                    gain=float(f.gain),
                    gain_std=finite(f.gain_std),
                    offset_rad=float(f.offset),
                    rms_residual_rad=float(f.rms_residual),
                )
                for f in self.fits
            ],
        )


def _angles_from_poses(
    snake, q_ref: np.ndarray, index: int, poses: list[np.ndarray | None], iterations: int = 15
) -> tuple[np.ndarray, np.ndarray]:
    """One DOF's angles from tip poses, jointly with the other DOFs' (constant) angles.

    During the sweep of DOF ``index`` the 6 held DOFs sit somewhere in their own deadband, not
    exactly at their command.  Unknowns: one angle per pose plus the 6 held angles; residuals:
    the 6-D pose errors (position [m], orientation [rad] × 0.05 m).  Gauss–Newton, the held
    block eliminated by its Schur complement (the per-pose blocks are 1×1).  Poses that are
    ``None`` or not finite give NaN.  Returns ``(angles, q_held)``.
    """
    q = np.asarray(q_ref, dtype=float).copy()
    others = [j for j in range(q.size) if j != index]
    ok = [k for k, T in enumerate(poses) if T is not None and np.all(np.isfinite(T))]
    ang = np.full(len(poses), np.nan)
    if not ok:
        return ang, q
    # start: each angle alone, the held DOFs at their command
    guess = float(q[index])
    for k in ok:
        ang[k] = joint_angle_from_tip_pose(snake, q, index, poses[k], guess=guess)
        guess = ang[k]
    w = np.array([1.0, 1.0, 1.0, 0.05, 0.05, 0.05])
    targets = {k: pin.SE3(poses[k][:3, :3], poses[k][:3, 3]) for k in ok}
    nh = len(others)
    for _ in range(iterations):
        S = 1e-9 * len(ok) * np.eye(nh)
        g = np.zeros(nh)
        cache = []
        for k in ok:
            qk = q.copy()
            qk[index] = ang[k]
            T = snake.frame_pose(qk, "tip")
            e = w * pin.log6(pin.SE3(T[:3, :3], T[:3, 3]).actInv(targets[k])).vector
            J = w[:, None] * snake.jacobian(qk, "tip", "local")
            j, Jh = J[:, index], J[:, others]
            a = max(float(j @ j), 1e-18)
            C = j @ Jh
            bk = float(j @ e)
            S += Jh.T @ Jh - np.outer(C, C) / a
            g += Jh.T @ e - C * bk / a
            cache.append((k, a, C, bk))
        dh = np.linalg.solve(S, g)
        q[others] += dh
        step = float(np.abs(dh).max()) if dh.size else 0.0
        for k, a, C, bk in cache:
            d = (bk - float(C @ dh)) / a
            ang[k] += d
            step = max(step, abs(d))
        if step < 1e-10:
            break
    return ang, q


def calibrate_tendons(
    actuators: JointActuators,
    sensor: PoseSensor,
    advance: AdvanceFn,
    *,
    snake=None,
    center: np.ndarray | None = None,
    dofs: Sequence[str] | None = None,
    config: TendonSweepConfig | None = None,
    progress: ProgressFn | None = None,
) -> TendonResult:
    """Sweep each DOF with triangle waves of growing amplitude and fit deadband and gain.

    Args:
        actuators: The snake's 7 position-commanded DOFs (joint-space set-points [rad]).
        sensor: Measures the tip (joint angles, or tip pose in the snake base frame).
        advance: Lets one command period pass.
        snake: A :class:`~i2snake.model.snake.SnakeModel`; needed if the sensor reports
            tip poses rather than joint angles.
        center: Centre of the sweeps (default: straight snake), clipped inside the limits.
        dofs: Which DOFs to sweep (default all, in actuator order).
        config: Sweep parameters.
        progress: ``progress(done, total, label)`` after each command.

    Raises:
        CalibrationDidNotConverge: for the first DOF whose fit fails (message names it).
    """
    cfg = config or TendonSweepConfig()
    progress = progress or _no_progress
    names = list(actuators.joint_names)
    chosen = list(dofs) if dofs is not None else names
    for n in chosen:
        if n not in names:
            raise NameNotFound("DOF", n, names)
    lo = actuators.lower + cfg.margin
    hi = actuators.upper - cfg.margin
    c = np.zeros(actuators.dof) if center is None else np.asarray(center, dtype=float)
    c = np.clip(c.reshape(actuators.dof), lo, hi)

    sweeps = {}
    for n in chosen:
        i = names.index(n)
        half = float(min(c[i] - lo[i], hi[i] - c[i]))
        if half <= 0:
            raise CalibrationDidNotConverge(n, "no room to sweep inside the joint limits")
        per_tick = cfg.speed_fraction * actuators.velocity_limit[i] * actuators.command_period
        sweeps[n] = deadband.triangle_sweep(
            c[i],
            [f * half for f in cfg.amplitude_fractions],
            min(cfg.step, 0.9 * half),
            max_step_per_tick=per_tick,
            dwell=cfg.dwell,
        )
    total = sum(s.ticks for s in sweeps.values())
    done = 0

    actuators.reset_command_history()
    q_now = np.clip(actuators.read().position, actuators.lower, actuators.upper)
    _ramp(actuators, advance, q_now, c, cfg.speed_fraction)
    fits: list[DeadbandFit] = []
    last = c.copy()
    try:
        for n in chosen:
            i = names.index(n)
            sw = sweeps[n]
            u_s, q_meas, poses = [], [], []
            for k in range(sw.ticks):
                q = c.copy()
                q[i] = sw.command[k]
                actuators.command(q)
                last = q
                advance()
                done += 1
                if sw.settled[k]:
                    m = sensor.read()
                    u_s.append(sw.command[k])
                    if not m.valid:
                        q_meas.append(math.nan)
                        poses.append(None)
                    elif m.q is not None:
                        q_meas.append(float(np.asarray(m.q, dtype=float)[i]))
                        poses.append(None)
                    else:
                        q_meas.append(math.nan)
                        poses.append(np.asarray(m.T_base_tip, dtype=float))
                progress(done, total, n)
            theta = np.asarray(q_meas, dtype=float)
            if any(p is not None for p in poses):
                if snake is None:
                    raise InvalidInput(
                        f"{sensor.name} reports tip poses: calibrate_tendons needs the snake model"
                    )
                ang, _ = _angles_from_poses(snake, c, i, poses)
                theta = np.where(np.isnan(theta), ang, theta)
            fit = deadband.fit_deadband(n, np.asarray(u_s), theta)
            log.info(
                "%s: backlash %.4g ± %.2g rad, gain %.4g ± %.2g",
                n,
                fit.backlash,
                fit.backlash_std,
                fit.gain,
                fit.gain_std,
            )
            fits.append(fit)
    except BaseException:
        try:  # leave the snake at the centre of the sweep (from the last command taken)
            here = actuators.last_command
            with returning_safely():  # (a stop signal meanwhile: raised once it is there)
                _ramp(actuators, advance, last if here is None else here, c, cfg.speed_fraction)
        except Exception as exc:  # the caller reports the first error (one line, no traceback)
            log.warning("could not return the snake to the sweep centre: %s", exc)
        raise
    return TendonResult(fits, c, cfg.smoothing_velocity)


# ---------------------------------------------------------------------------------------------
# force/torque sensor


@dataclass(frozen=True)
class FTResult:
    """Bias (and optional axis check) of the F/T sensor.

    Attributes:
        bias: The new total bias [N, N·m] (what ``ForceSensor.set_bias`` got).
        rest: The rest-sample statistics (bias correction, noise, drift).
        check: The known-load check, if loads were applied.
        applied, measured: The known loads and mean readings (K × 6), for plots.
        cal_file: The ATI ``.cal`` file used by the driver, if known.
    """

    bias: np.ndarray
    rest: ft.FTBias
    check: ft.AxisCheck | None = None
    applied: np.ndarray | None = None
    measured: np.ndarray | None = None
    cal_file: str = ""

    def section(self, date: str) -> FTSection:
        """The ``ft`` section of a calibration file."""
        return FTSection(
            date=date,
            bias=tuple(float(x) for x in self.bias),
            bias_std=tuple(float(x) for x in self.rest.bias_std),
            noise_std=tuple(float(x) for x in self.rest.noise_std),
            cal_file=self.cal_file,
            gain_error=tuple(float(x) for x in self.check.gain_error) if self.check else (),
            max_crosstalk=float(self.check.max_crosstalk) if self.check else None,
        )


#: command (or sample) periods in a row an F/T reading may be stale while a procedure samples
#: it at rest (0.5 s at 1 kHz): see :func:`fresh_readings`
STALE_PATIENCE = 500


def fresh_readings(
    sensor: ForceSensor, n: int, period: Callable[[], None], patience: int = STALE_PATIENCE
) -> Iterator[Wrench]:
    """``n`` fresh readings of ``sensor``, one after each ``period()`` that gave one.

    A stale reading is not a sample: the procedure stands (``period`` keeps the arm on its
    pose) and waits for fresh ones.  One late datagram used to stop a whole calibration (the
    emulated Net F/T on a busy machine: 80.2 ms old against 80 ms).  Stale for more than
    ``patience`` periods in a row, the sensor is gone: :class:`StaleData` is raised.
    """
    stale = got = 0
    while got < n:
        period()
        try:
            w = sensor.read()
        except StaleData:
            stale += 1
            if stale > patience:
                raise
            continue
        stale = 0
        got += 1
        yield w


def calibrate_ft(
    sensor: ForceSensor,
    advance: AdvanceFn,
    *,
    samples: int = 500,
    limits: ft.RestLimits | None = None,
    known_loads: np.ndarray | None = None,
    apply_load: Callable[[np.ndarray | None], None] | None = None,
    settle: int = 20,
    load_samples: int = 100,
    full_scale: Sequence[float] = ft.MINI40_FULL_SCALE,
    cal_file: str = "",
    progress: ProgressFn | None = None,
    stale_patience: int = STALE_PATIENCE,
) -> FTResult:
    """Bias at rest, then (optionally) the axis check with known loads.

    Args:
        sensor: The F/T sensor; its bias is set to the result.
        advance: Lets one sample period pass.
        samples: Samples at rest for the bias.
        limits: Rest check thresholds.
        known_loads: Wrenches to apply (K × 6) [N, N·m] (e.g. :func:`ft.standard_loads`).
        apply_load: Puts a known wrench on the handle (``None`` removes it): in sim a force on
            the handle; on hardware, a prompt to hang the weight.
        settle: Samples skipped after each load change.
        load_samples: Samples averaged per load.
        full_scale: Rated range per axis (normalises the cross-talk).
        cal_file: The ``.cal`` file the driver uses (recorded in the file).
        progress: ``progress(done, total, label)``.
        stale_patience: Periods in a row a reading may be stale (:func:`fresh_readings`).

    Raises:
        NotAtRest: the samples show that the handle was touched or moving.
    """
    progress = progress or _no_progress
    n_loads = 0 if known_loads is None else len(known_loads)
    total = samples + n_loads * (settle + load_samples)
    t, W = [], []
    for k, w in enumerate(fresh_readings(sensor, samples, advance, stale_patience)):
        t.append(w.t)
        W.append(w.vector)
        progress(k + 1, total, "bias")
    rest = ft.estimate_bias(np.array(t), np.array(W), limits)
    bias = sensor.bias + rest.bias
    sensor.set_bias(bias)
    if known_loads is None:
        return FTResult(bias, rest, cal_file=cal_file)
    if apply_load is None:
        raise InvalidInput("known loads need an apply_load callback")
    loads = np.asarray(known_loads, dtype=float)
    means = []
    done = samples
    try:
        for j, load in enumerate(loads):
            apply_load(load)
            acc = []
            for _ in range(settle):
                advance()
                done += 1
            for w in fresh_readings(sensor, load_samples, advance, stale_patience):
                acc.append(w.vector)
                done += 1
                progress(done, total, f"load {j + 1}/{len(loads)}")
            means.append(np.mean(acc, axis=0))
    finally:
        apply_load(None)
    measured = np.array(means)
    check = ft.check_axes(loads, measured, full_scale)
    return FTResult(bias, rest, check, loads, measured, cal_file)


# ---------------------------------------------------------------------------------------------
# master registration


@dataclass(frozen=True)
class MasterResult:
    """Tracker → monitor registration and the motion scaling.

    Attributes:
        registration: The fit and its residuals.
        scale, scale_limits: Motion scaling hand → target and its allowed range.
        motions: The recorded tracker positions per guided motion (for plots) [m].
    """

    registration: registration.Registration
    scale: float
    scale_limits: tuple[float, float]
    motions: dict[str, np.ndarray] = field(default_factory=dict)

    def section(self, date: str) -> MasterSection:
        """The ``master`` section of a calibration file."""
        r = self.registration
        T = r.T_monitor_tracker
        return MasterSection(
            date=date,
            T_monitor_tracker=tuple(tuple(float(x) for x in row) for row in T),
            rms_m=r.rms_m,
            max_m=r.max_m,
            rms_rad=r.rms_rad,
            max_rad=r.max_rad,
            scale=self.scale,
            scale_limits=self.scale_limits,
        )


def calibrate_master(
    master: Master,
    advance: AdvanceFn,
    guide: Callable[[str], None],
    *,
    motions: Sequence[str] = ("+x", "+y", "+z"),
    samples: int = 200,
    hold_samples: int = 50,
    scale: float = 0.3,
    scale_limits: tuple[float, float] = (0.05, 1.0),
    progress: ProgressFn | None = None,
) -> MasterResult:
    """Guided motions along the monitor's axes, then the Kabsch fit.

    Args:
        master: The tracked master.
        advance: Lets one sample period pass.
        guide: Called with ``"origin"`` and then each motion name before its samples are
            taken: the CLI shows :data:`registration.MOTION_PROMPTS`; the sim starts the
            scripted hand motion.
        motions: Guided motions (at least two axes; see :data:`registration.MONITOR_AXES`).
        samples: Samples recorded per motion.
        hold_samples: Samples at the origin.
        scale, scale_limits: Motion scaling to store and its limits (checked).
        progress: ``progress(done, total, label)``.
    """
    progress = progress or _no_progress
    registration.check_scale(scale, scale_limits)
    total = hold_samples + samples * len(motions)
    done = 0

    def record(label: str, n: int) -> np.ndarray:
        nonlocal done
        guide(label)
        pts = []
        for _ in range(n):
            advance()
            pts.append(master.read().T_tracker_master[:3, 3].copy())
            done += 1
            progress(done, total, label)
        return np.array(pts)

    origin = record("origin", hold_samples)
    if np.ptp(origin, axis=0).max() > 0.01:
        raise CalibrationError(
            f"the master moved {np.ptp(origin, axis=0).max() * 1e3:.0f} mm while it should be "
            "held still at the start point"
        )
    recorded = {m: record(m, samples) for m in motions}
    reg = registration.fit_axis_motions(recorded, origin)
    return MasterResult(
        reg, float(scale), (float(scale_limits[0]), float(scale_limits[1])), recorded
    )


# ---------------------------------------------------------------------------------------------
# homing


@dataclass(frozen=True)
class HomingResult:
    """Motor zeros.

    Attributes:
        offsets: Axis → offset [rad] (q_true = q_measured − offset).
        stalls: Axis → where it stalled.
        traces: Axis → (t, position, current) arrays, for plots.
    """

    offsets: dict[str, float]
    stalls: dict[str, homing.Stall]
    traces: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = field(default_factory=dict)

    def section(self, date: str) -> HomingSection:
        """The ``homing`` section of a calibration file."""
        return HomingSection(
            date=date, method="hard_stop", offsets={k: float(v) for k, v in self.offsets.items()}
        )


def home_axes(
    actuators: JointActuators,
    advance: AdvanceFn,
    stop_positions: Mapping[str, float],
    *,
    threshold: float,
    speed: float = 0.1,
    speed_tolerance: float = 0.02,
    hold: int = 3,
    progress: ProgressFn | None = None,
) -> HomingResult:
    """Hard-stop homing, one axis at a time, others held.

    Each axis in ``stop_positions`` (name → the stop's true position [rad]; its sign gives
    the direction to drive in) is driven at ``speed`` [rad/s] from where it is towards the
    stop, as far as its command limit, until the current-threshold stall is seen; then it
    returns to where it started.

    Raises:
        CalibrationDidNotConverge: an axis reached its limit without stalling.
    """
    progress = progress or _no_progress
    names = list(actuators.joint_names)
    for n in stop_positions:
        if n not in names:
            raise NameNotFound("axis", n, names)
    if not speed > 0 or not threshold > 0:
        raise InvalidInput("homing speed and current threshold must be > 0")
    actuators.reset_command_history()
    q0 = actuators.read().position.copy()
    offsets, stalls, traces = {}, {}, {}
    total = len(stop_positions)
    for j, (n, stop) in enumerate(stop_positions.items()):
        i = names.index(n)
        direction = 1.0 if stop >= 0 else -1.0
        limit = actuators.upper[i] if direction > 0 else actuators.lower[i]
        dq = min(speed, actuators.velocity_limit[i]) * actuators.command_period
        q = q0.copy()
        t, x, cur = [], [], []
        stall = None
        run = 0
        while True:
            nxt = q[i] + direction * dq
            if (nxt - limit) * direction > 0:
                break
            q[i] = nxt
            actuators.command(q)
            advance()
            s = actuators.read()
            t.append(float(s.t))
            x.append(float(s.position[i]))
            cur.append(float(s.effort[i]))
            if len(t) >= 2:
                dt = t[-1] - t[-2]
                v = abs(x[-1] - x[-2]) / dt if dt > 0 else math.inf
                run = run + 1 if abs(cur[-1]) >= threshold and v <= speed_tolerance else 0
            if run >= hold:
                k = len(t) - hold
                stall = homing.Stall(k, t[k], x[k], cur[k])
                break
        _ramp(actuators, advance, q, q0, 0.5)
        if stall is None:
            raise CalibrationDidNotConverge(
                n,
                f"no hard stop found up to the command limit {limit:.3g} rad (current reached "
                f"{max(map(abs, cur), default=0.0):.3g} A, threshold {threshold:g} A)",
            )
        offsets[n] = homing.offset_from_stall(stall, stop)
        stalls[n] = stall
        traces[n] = (np.array(t), np.array(x), np.array(cur))
        progress(j + 1, total, n)
    return HomingResult(offsets, stalls, traces)


# ---------------------------------------------------------------------------------------------
# payload on the F/T sensor


#: the wrist poses of ``calibrate payload``: offsets of joints 5, 6, 7 from where the arm
#: stands [rad] — the sensor tilted both ways about two axes and turned about its own, so
#: that gravity takes seven directions in the sensor frame (at least three are needed)
PAYLOAD_POSES: tuple[tuple[float, float, float], ...] = (
    (0.0, 0.0, 0.0),
    (0.0, 0.5, 0.0),
    (0.0, -0.5, 0.0),
    (0.6, 0.3, 0.0),
    (-0.6, 0.3, 0.0),
    (0.0, 0.4, 1.2),
    (0.0, -0.4, -1.2),
)


@dataclass(frozen=True)
class PayloadConfig:
    """Parameters of ``calibrate payload``.

    Attributes:
        poses: Offsets of joints 5, 6, 7 from the start [rad] (:data:`PAYLOAD_POSES`).
        settle: Command periods waited at each pose before sampling (the arm and the snake
            stop swinging).
        samples: Readings averaged at each pose (each checked for rest, as the bias is).
        speed_fraction: Joint speed as a fraction of the arm's limits.
        margin: Distance kept from the joint limits [rad].
        stale_patience: Command periods in a row the F/T reading may be stale while a pose
            is sampled (:func:`fresh_readings`): the arm stands on its pose meanwhile;
            stale longer, the calibration stops (and the arm returns).
    """

    poses: tuple[tuple[float, float, float], ...] = PAYLOAD_POSES
    settle: int = 500
    samples: int = 200
    speed_fraction: float = 0.2
    margin: float = 0.1
    stale_patience: int = STALE_PATIENCE


@dataclass(frozen=True)
class PayloadResult:
    """What hangs on the F/T sensor, and the readings it was identified from.

    Attributes:
        fit: Mass, centre of mass, bias (:class:`~i2snake.calibration.payload.PayloadFit`).
        bias: The sensor's new total bias [N, N·m] (what ``ForceSensor.set_bias`` got).
        q_arm: The arm's measured joints at each pose (K × 7) [rad].
        gravity_in_sensor: Gravity in the sensor frame at each pose (K × 3) [m/s²].
        measured: The mean reading at each pose, before the new bias (K × 6) [N, N·m].
    """

    fit: payload.PayloadFit
    bias: np.ndarray
    q_arm: np.ndarray
    gravity_in_sensor: np.ndarray
    measured: np.ndarray

    def section(self, date: str) -> PayloadSection:
        """The ``payload`` section of a calibration file."""
        f = self.fit
        return PayloadSection(
            date=date,
            mass=float(f.mass),
            com=tuple(float(x) for x in f.com),  # type: ignore[arg-type]
            mass_std=float(f.mass_std),
            com_std=tuple(float(x) for x in f.com_std),  # type: ignore[arg-type]
            rms_force=float(f.rms_residual[0]),
            rms_torque=float(f.rms_residual[1]),
            poses=int(f.poses),
        )


def calibrate_payload(
    arm: JointActuators,
    sensor: ForceSensor,
    advance: AdvanceFn,
    sensor_rotation: Callable[[np.ndarray], np.ndarray],
    gravity: Sequence[float],
    *,
    config: PayloadConfig | None = None,
    limits: ft.RestLimits | None = None,
    progress: ProgressFn | None = None,
) -> PayloadResult:
    """Turn the wrist through ``config.poses``, average the F/T readings at rest at each, fit
    mass, centre of mass and bias (:func:`payload.fit_payload`), set the bias, and bring the
    arm back to where it started (also after a failure).

    Args:
        arm: The iiwa (7 joints; commanded every ``advance``).
        sensor: The F/T sensor; its bias is set to the result's.
        advance: Lets one arm command period pass.
        sensor_rotation: Measured joints (7) → rotation sensor frame → gravity's frame (3×3),
            e.g. ``T_world_base · FK(q)`` of the ``ft_sensor`` frame.
        gravity: Gravity in that frame [m/s²].
        config: The poses and timings.
        limits: The rest check of each pose's samples (a hand on the handle is refused).
        progress: ``progress(done, total, label)``.

    Raises:
        NotAtRest: a pose's samples show a hand on the handle or a swinging payload.
        CalibrationError: the poses did not turn gravity enough (see the fit).
    """
    cfg = config or PayloadConfig()
    progress = progress or _no_progress
    q0 = np.asarray(arm.read().position, dtype=float).copy()
    lo, hi = arm.lower + cfg.margin, arm.upper - cfg.margin
    targets = []
    for off in cfg.poses:
        q = q0.copy()
        q[4:7] += off
        targets.append(np.clip(q, lo, np.maximum(lo, hi)))
    total = len(targets) * (cfg.settle + cfg.samples)
    done = 0
    qs, Rs, means, gs = [], [], [], []
    g = np.asarray(gravity, dtype=float)
    last = q0
    try:
        for j, q in enumerate(targets):
            _ramp(arm, advance, last, q, cfg.speed_fraction)
            last = q
            for _ in range(cfg.settle):
                arm.command(q)
                advance()
                done += 1
                if done % 50 == 0:
                    progress(done, total, f"pose {j + 1}/{len(targets)}")
            t, W = [], []

            def period(q=q):
                arm.command(q)
                advance()

            for w in fresh_readings(sensor, cfg.samples, period, cfg.stale_patience):
                t.append(w.t)
                W.append(w.vector)
                done += 1
            progress(done, total, f"pose {j + 1}/{len(targets)}")
            try:
                rest = ft.estimate_bias(np.array(t), np.array(W), limits)
            except NotAtRest as exc:
                raise NotAtRest(f"pose {j + 1}: {exc}") from None
            q_meas = np.asarray(arm.read().position, dtype=float).copy()
            R = np.asarray(sensor_rotation(q_meas), dtype=float)
            qs.append(q_meas)
            Rs.append(R)
            means.append(rest.bias)
            gs.append(R.T @ g)
    finally:
        try:  # back to where it started, held there until it has stopped
            # from the last command taken, not the last pose reached: stopped mid-ramp
            # (Ctrl-C, a refused command), a return from the pose before was a jump the
            # arm refused (322 rad/s asked), and the arm stayed where it was
            here = arm.last_command
            with returning_safely():  # (a stop signal meanwhile: raised once it is back)
                _ramp(arm, advance, last if here is None else here, q0, cfg.speed_fraction)
                for _ in range(cfg.settle):
                    arm.command(q0)
                    advance()
        except Exception as exc:  # the caller reports the first error (one line)
            log.warning("could not return the arm to its start: %s", exc)
    fit = payload.fit_payload(Rs, np.array(means), g)
    bias = sensor.bias + fit.bias
    sensor.set_bias(bias)
    log.info("payload %.4g ± %.2g kg at %s m", fit.mass, fit.mass_std, np.round(fit.com, 4))
    return PayloadResult(fit, bias, np.array(qs), np.array(gs), np.array(means))


def calibration_update(date: str, devices: Mapping[str, str], **sections: object) -> Calibration:
    """A :class:`Calibration` holding the given sections (for :func:`files.update_calibration`).

    Example: ``calibration_update(date, device_ids(snake=acts), tendons=result.section(date))``.
    """
    return Calibration(date=date, devices=dict(devices), **sections)  # type: ignore[arg-type]


# ---------------------------------------------------------------------------------------------
# wiring


@dataclass
class CalibrationRig:
    """What the ``i2snake calibrate`` commands need from a backend, sim or real.

    Built by the CLI's ``_make_backends(backend, scene, command)`` (in sim:
    :func:`i2snake.sim.calibration_devices.make_sim_rig`; on hardware
    :func:`i2snake.drivers.calibration_rig.make_real_rig`); the procedures get only the devices and callbacks, never the ``ground_truth_*``
    callables, which the CLI calls after the fit to print the truth beside the result.

    Attributes:
        snake: The 7 snake DOFs (joint-space set-points [rad]).
        pose_sensor: Tip measurement for the tendon sweep.
        force_sensor: The handle's F/T sensor.
        master: The tracked master.
        advance: Lets one command period pass (sim: step; hardware: wait for the tick).
        snake_model: :class:`~i2snake.model.snake.SnakeModel`, for tip poses → angles.
        guide: Guided-motion prompt for the master registration (sim: scripts the hand).
        apply_load: Known-load hook for the F/T check (``None``: no check).
        known_loads: The loads ``apply_load`` can apply (K × 6) [N, N·m].
        tendon_config: Sweep parameters suited to this backend (e.g. a longer dwell for a
            slow joint); default :class:`TendonSweepConfig`.
        homing_stops: Axis → true hard-stop position [rad] for ``home_axes``.
        homing_threshold: Current threshold of the stall detection [A].
        homing_speed: Joint speed while searching the stop [rad/s].
        cal_file: The ATI ``.cal`` file the F/T driver uses, if any.
        ground_truth_tendons: Sim and emulation only: DOF name → (backlash [rad], gain).
        ground_truth_stretch: Sim only: DOF name → its tendons' compliance [m/N], which
            the fit takes as more play and less gain, and ``ground_truth_tendons`` leaves out.
        ground_truth_ft_bias: Sim and emulation only: the true bias (6).
        ground_truth_T_monitor_tracker: Sim and emulation only: the true registration (4×4).
        ground_truth_homing_offsets: Sim and emulation only: axis → true encoder offset [rad].
        arm: The iiwa, for ``calibrate payload``.
        sensor_rotation: Measured arm joints → F/T sensor rotation in the world (3×3).
        gravity: Gravity in the world [m/s²].
        payload_config: Poses and timings suited to this backend (default
            :class:`PayloadConfig`).
        ground_truth_payload: Sim and emulation only: the true (mass [kg], com [m]).
        close: Releases everything (safe stop first).
        extra: Backend-specific objects for inspection (e.g. ``"emulators"`` of
            ``--backend real --emulate``, ``"ft_calibration"``: the parsed ATI ``.cal``).
    """

    snake: JointActuators | None = None
    pose_sensor: PoseSensor | None = None
    force_sensor: ForceSensor | None = None
    master: Master | None = None
    advance: AdvanceFn = lambda: None
    snake_model: object | None = None
    guide: Callable[[str], None] | None = None
    apply_load: Callable[[np.ndarray | None], None] | None = None
    known_loads: np.ndarray | None = None
    tendon_config: TendonSweepConfig | None = None
    homing_stops: dict[str, float] = field(default_factory=dict)
    homing_threshold: float = 0.5
    homing_speed: float = 0.1
    cal_file: str = ""
    ground_truth_tendons: Callable[[], Mapping[str, tuple[float, float]]] | None = None
    ground_truth_stretch: Callable[[], Mapping[str, float]] | None = None
    ground_truth_ft_bias: Callable[[], np.ndarray] | None = None
    ground_truth_T_monitor_tracker: Callable[[], np.ndarray] | None = None
    ground_truth_homing_offsets: Callable[[], Mapping[str, float]] | None = None
    arm: JointActuators | None = None
    sensor_rotation: Callable[[np.ndarray], np.ndarray] | None = None
    gravity: tuple[float, float, float] = (0.0, 0.0, -9.81)
    payload_config: PayloadConfig | None = None
    ground_truth_payload: Callable[[], tuple[float, np.ndarray]] | None = None
    close: Callable[[], None] = lambda: None
    extra: dict[str, object] = field(default_factory=dict)

    def devices(self) -> dict[str, str]:
        """Role → device id of the devices present (for the calibration file)."""
        return device_ids(snake=self.snake, force_sensor=self.force_sensor, master=self.master)
