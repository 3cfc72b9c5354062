"""PNG plots of a recording: master vs tip, RCM error, forces, modes over time and, where a
hands-on pedal was held, the paper's Fig. 8a (global positioning) and 8b–d (null space) as the
run did them (matplotlib)."""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from i2snake.recording.mcap_log import Message, Recording, RecordingError, read_recording

MODES = ("none", "global", "teleop", "nullspace")


def plot_recording(path: str | Path | Recording, out_dir: str | Path) -> list[Path]:
    """Write ``tip.png``, ``rcm_error.png``, ``forces.png`` and ``modes.png``, then
    ``global.png`` when the run held the global-positioning pedal and ``nullspace.png`` when
    it held the null-space pedal; return them.

    A recording that lost stretches to damage is plotted from what it holds: the lost time
    ranges are shaded and no line is drawn across them.  ``path`` may be a recording already
    read (its warnings of damage said once).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rec = path if isinstance(path, Recording) else read_recording(path)
    path = rec.path
    tip = rec.topic("/tip")
    if not tip:
        raise RecordingError(f"{path}: no /tip messages to plot")
    # every field is checked before anything is drawn: a foreign file gives one line
    t = np.array([m.t for m in tip])
    actual = rec.field("/tip", "actual_m", 3)
    desired = rec.field("/tip", "desired_m", 3, nullable=True)  # null until teleop engages
    rcm_error = rec.field("/tip", "rcm_error_m", nullable=True)
    w = rec.topic("/wrench")
    tw = np.array([m.t for m in w])
    force = rec.field("/wrench", "force_n", 3)
    c = rec.topic("/contacts")
    contact_max = rec.field("/contacts", "force_max_n", nullable=True)
    md = rec.topic("/mode")
    mode_index = np.array([_mode_index(path, m) for m in md], dtype=float)
    episodes = _episodes(md, "nullspace", t[-1])
    pushes = _episodes(md, "global", t[-1]) if w else []
    measured = rec.topic("/measured") if episodes or pushes else []
    q_arm = rec.field("/measured", "arm_rad", 7) if measured else None
    torque = rec.field("/wrench", "torque_nm", 3) if pushes and measured else None
    lost = _lost_spans(rec)
    out = _output_dir(out_dir)
    files = []

    fig, axes = plt.subplots(3, 1, sharex=True, figsize=(8, 7))
    for k, ax in enumerate(axes):
        ax.plot(*_broken(t, actual[:, k] * 1e3, lost), label="tip (measured)")
        ax.plot(*_broken(t, desired[:, k] * 1e3, lost), "--", label="scaled master command")
        ax.set_ylabel(f"{'xyz'[k]} [mm]")
        _shade(ax, lost)
    axes[0].legend(loc="best")
    axes[0].set_title("Master command vs snake tip (world frame)")
    axes[-1].set_xlabel("time [s]")
    files.append(_save(fig, out / "tip.png"))

    fig, ax = plt.subplots(figsize=(8, 3.5))
    ax.plot(*_broken(t, rcm_error * 1e3, lost))
    if _shade(ax, lost):
        ax.legend(loc="best")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("RCM error [mm]")
    ax.set_title("Distance of the snake base axis from the RCM")
    files.append(_save(fig, out / "rcm_error.png"))

    fig, ax = plt.subplots(figsize=(8, 3.5))
    if w:
        for k in range(3):
            ax.plot(*_broken(tw, force[:, k], lost), label=f"handle f{'xyz'[k]}")
    if c:
        ax.plot(*_broken(np.array([m.t for m in c]), contact_max, lost), "k", label="contact (max)")
    shaded = _shade(ax, lost)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("force [N]")
    ax.set_title("Handle wrench and contact forces")
    if w or c or shaded:  # nothing recorded (e.g. no observer, stale F/T): no legend to draw
        ax.legend(loc="best")
    files.append(_save(fig, out / "forces.png"))

    fig, ax = plt.subplots(figsize=(8, 2.5))
    ax.step(*_broken(np.array([m.t for m in md]), mode_index, lost), where="post")
    if _shade(ax, lost):
        ax.legend(loc="best")
    ax.set_yticks(range(len(MODES)), MODES)
    ax.set_xlabel("time [s]")
    ax.set_title("Pedal mode")
    files.append(_save(fig, out / "modes.png"))

    tm = np.array([m.t for m in measured])
    if q_arm is not None and torque is not None:
        push = global_trace(rec, tw, np.hstack([force, torque]), tm, q_arm, pushes)
        files.append(_plot_global(plt, push, lost, out))
    if q_arm is not None and episodes:
        trace = nullspace_trace(rec, t, actual, tm, q_arm, episodes)
        files.append(_plot_nullspace(plt, trace, lost, out))
    return files


def _episodes(modes: list[Message], name: str, t_end: float) -> list[tuple[float, float]]:
    """The time spans during which the mode was ``name``, ``[start, end)`` [s]."""
    spans, start = [], None
    for m in modes:
        here = m.data.get("mode") == name if isinstance(m.data, dict) else False
        if here and start is None:
            start = m.t
        elif not here and start is not None:
            spans.append((start, m.t))
            start = None
    if start is not None:
        spans.append((start, t_end))
    return [(a, b) for a, b in spans if b > a]  # (a change after the last sample: nothing)


def _recording_end(rec: Recording) -> float:
    """Where an episode still open at the end ends: the last /tip sample, as in the plots."""
    tip = rec.topic("/tip")
    return tip[-1].t if tip else max((m.t for m in rec.messages), default=0.0)


def _nanmax(d: np.ndarray) -> float:
    """The largest finite value (NaN if there is none)."""
    return float(np.nanmax(d)) if np.isfinite(d).any() else float("nan")


def _recorded_arm(rec: Recording) -> tuple[Any, str]:
    """The arm model the recording ran on (its stored platform), else the shipped one."""
    from i2snake.config.platform import load_platform, platform_from_dict
    from i2snake.errors import I2SnakeError
    from i2snake.model.iiwa import ArmModel

    pd = rec.metadata.get("platform")
    if isinstance(pd, dict):
        try:
            data = {k: v for k, v in pd.items() if k != "source"}
            return ArmModel(platform_from_dict(data, source=f"{rec.path} (platform)")), ""
        except I2SnakeError:
            return ArmModel(load_platform()), (
                " (arm: the shipped platform; the recorded one does not load)"
            )
    return ArmModel(load_platform()), " (arm: the shipped platform; the recording holds none)"


@dataclass(frozen=True)
class GlobalTrace:
    """The closed-loop Fig. 8a of a recording: in each global-positioning episode, the
    handle's force and speed, beside the speed the admittance alone gives that force."""

    episodes: list[tuple[float, float]]
    t_force: np.ndarray
    force_n: np.ndarray  # the handle force, arm-base axes (k×3) [N]
    t_arm: np.ndarray
    speed_m_s: np.ndarray  # the handle's speed, from the measured joints (NaN outside) [m/s]
    t_model: np.ndarray
    model_speed_m_s: np.ndarray  # the admittance (Eqs. 10-12) on the recorded wrench [m/s]
    steady_speed_m_s: np.ndarray  # Eq. 11's steady state for each force, (|F| − f_c)/f
    note: str

    @property
    def speed_max_m_s(self) -> float:
        return _nanmax(self.speed_m_s)

    @property
    def model_speed_max_m_s(self) -> float:
        return _nanmax(self.model_speed_m_s)


def read_global_trace(path: str | Path) -> GlobalTrace | None:
    """The global-positioning episodes of a recording (``None`` if the pedal was never held
    or the recording has no wrench or joints)."""
    rec = read_recording(path)
    w, modes, measured = rec.topic("/wrench"), rec.topic("/mode"), rec.topic("/measured")
    pushes = _episodes(modes, "global", _recording_end(rec))
    if not (pushes and w and measured):
        return None
    wrench = np.hstack([rec.field("/wrench", "force_n", 3), rec.field("/wrench", "torque_nm", 3)])
    return global_trace(
        rec,
        np.array([m.t for m in w]),
        wrench,
        np.array([m.t for m in measured]),
        rec.field("/measured", "arm_rad", 7),
        pushes,
    )


def global_trace(
    rec: Recording,
    t_w: np.ndarray,
    wrench_ft: np.ndarray,
    t_arm: np.ndarray,
    q_arm: np.ndarray,
    episodes: list[tuple[float, float]],
) -> GlobalTrace:
    """Handle force and speed in each global-positioning episode, and the admittance's own
    response to that force.

    The wrench, recorded in the F/T frame (its newest sample every 10 ms), is turned into
    arm-base axes with the measured joints of the same moment; the handle's speed is the
    central difference of its forward kinematics.  The admittance — the runtime's own law and
    parameters, at rest at each episode's start — is driven by the recorded samples, each
    held until the next: the runtime integrates every sample of the 8 kHz stream, so the two
    differ by at most one recording period where the force jumps.  (The admittance is
    isotropic, so its speed does not depend on the axes it runs in.)
    """
    from i2snake.control.admittance import Admittance, AdmittanceParams

    arm, note = _recorded_arm(rec)
    params = AdmittanceParams(dt=_recorded_admittance_dt(rec))
    n = len(t_arm)
    p_handle = np.full((n, 3), np.nan)
    R_ft = np.full((n, 3, 3), np.nan)
    for i, qi in enumerate(q_arm):
        if np.isfinite(qi).all():
            T_h, T_ft = arm.frame_poses(qi, ("handle", "ft_sensor"))
            p_handle[i], R_ft[i] = T_h[:3, 3], T_ft[:3, :3]
    # the wrench in arm-base axes, rotated with the joints measured at (or just before) it
    at = np.clip(np.searchsorted(t_arm, t_w, side="right") - 1, 0, max(n - 1, 0))
    wrench = np.full((len(t_w), 6), np.nan)
    if n:
        wrench[:, :3] = np.einsum("kij,kj->ki", R_ft[at], wrench_ft[:, :3])
        wrench[:, 3:] = np.einsum("kij,kj->ki", R_ft[at], wrench_ft[:, 3:])
    speed = np.full(n, np.nan)
    model = np.full(len(t_w), np.nan)
    for a, b in episodes:
        # (a repeated time would divide by zero: each time's first sample only)
        inside = (t_arm >= a) & (t_arm < b) & np.append(True, np.diff(t_arm) > 0)
        if inside.sum() >= 3:
            v = np.gradient(p_handle[inside], t_arm[inside], axis=0)
            speed[inside] = np.linalg.norm(v, axis=1)
        adm = Admittance(params)
        idx = np.flatnonzero((t_w >= a) & (t_w < b))
        for i, j in itertools.pairwise(idx):  # each sample held until the next one's time
            steps = round((t_w[j] - t_w[i]) / params.dt)
            if np.isfinite(wrench[i]).all() and steps > 0:
                adm.step(wrench[i], steps)
            model[j] = float(np.linalg.norm(adm.velocity))
        if len(idx):
            model[idx[0]] = 0.0  # (at rest when the pedal went down)
    steady = np.maximum(np.linalg.norm(wrench[:, :3], axis=1) - params.coulomb, 0.0)
    return GlobalTrace(
        episodes,
        t_w,
        wrench[:, :3],
        t_arm,
        speed,
        t_w,
        model,
        steady / params.damping,
        note,
    )


def _recorded_admittance_dt(rec: Recording) -> float:
    """The scenario's ``teleop.rates.admittance_dt`` as recorded (else the default)."""
    from i2snake.control.admittance import AdmittanceParams

    sc = rec.metadata.get("scenario")
    try:
        dt = float(sc["teleop"]["rates"]["admittance_dt"])  # type: ignore[index]
    except (TypeError, KeyError, ValueError):
        return AdmittanceParams().dt
    return dt if np.isfinite(dt) and dt > 0 else AdmittanceParams().dt


def _plot_global(plt, tr: GlobalTrace, lost, out: Path) -> Path:
    """``global.png``: the handle's force and speed in each global-positioning episode."""
    fig, axes = plt.subplots(2, 1, sharex=True, figsize=(8, 6))
    for k in range(3):
        axes[0].plot(*_broken(tr.t_force, tr.force_n[:, k], lost), label=f"f{'xyz'[k]}")
    axes[0].set_ylabel("handle force [N]\n(arm base axes)")
    axes[0].legend(loc="best")
    axes[1].plot(*_broken(tr.t_arm, tr.speed_m_s * 1e3, lost), label="handle (measured)")
    axes[1].plot(
        *_broken(tr.t_model, tr.model_speed_m_s * 1e3, lost),
        "--",
        label="admittance on the recorded force",
    )
    inside = np.zeros(len(tr.t_force), dtype=bool)
    for a, b in tr.episodes:
        inside |= (tr.t_force >= a) & (tr.t_force < b)
    axes[1].plot(
        *_broken(tr.t_force, np.where(inside, tr.steady_speed_m_s, np.nan) * 1e3, lost),
        ":",
        label="(|F| − f_c)/f",
    )
    axes[1].set_ylabel("handle speed [mm/s]")
    axes[1].legend(loc="best")
    _mark_episodes(axes, tr.episodes, "tab:blue", lost)
    axes[0].set_title(
        f"Global positioning (Fig. 8a): handle up to {tr.speed_max_m_s * 1e3:.4g} mm/s, "
        f"the admittance alone {tr.model_speed_max_m_s * 1e3:.4g} mm/s{tr.note}",
        fontsize="medium",
    )
    axes[-1].set_xlabel("time [s] (blue: global-positioning pedal held)")
    return _save(fig, out / "global.png")


@dataclass(frozen=True)
class NullspaceTrace:
    """The closed-loop Fig. 8b–d of a recording: each null-space episode measured from its
    start (the distances NaN outside the episodes; the joints the whole recorded series)."""

    episodes: list[tuple[float, float]]
    t_tip: np.ndarray
    tip_drift_m: np.ndarray  # the tip's distance from where it was at the episode's start
    t_arm: np.ndarray
    q_arm: np.ndarray  # the measured iiwa joints (7 columns) [rad]
    elbow_travel_m: np.ndarray  # the elbow's (origin of lbr_iiwa_link_5, base of joint 5)
    note: str  # where the arm's kinematics came from, if not the recording

    @property
    def tip_drift_max_m(self) -> float:
        return _nanmax(self.tip_drift_m)

    @property
    def elbow_travel_max_m(self) -> float:
        return _nanmax(self.elbow_travel_m)


def read_nullspace_trace(path: str | Path) -> NullspaceTrace | None:
    """The null-space episodes of a recording (``None`` if the pedal was never held)."""
    rec = read_recording(path)
    tip, modes, measured = rec.topic("/tip"), rec.topic("/mode"), rec.topic("/measured")
    episodes = _episodes(modes, "nullspace", _recording_end(rec))
    if not (episodes and tip and measured):
        return None
    return nullspace_trace(
        rec,
        np.array([m.t for m in tip]),
        rec.field("/tip", "actual_m", 3),
        np.array([m.t for m in measured]),
        rec.field("/measured", "arm_rad", 7),
        episodes,
    )


def nullspace_trace(
    rec: Recording,
    t_tip: np.ndarray,
    tip: np.ndarray,
    t_arm: np.ndarray,
    q_arm: np.ndarray,
    episodes: list[tuple[float, float]],
) -> NullspaceTrace:
    """Tip drift and elbow travel of each null-space episode, the elbow by forward kinematics
    of the measured joints on the recording's own platform."""
    arm, note = _recorded_arm(rec)
    elbow = np.full((len(t_arm), 3), np.nan)
    for i, qi in enumerate(q_arm):
        if np.isfinite(qi).all():
            elbow[i] = arm.frame_poses(qi, ("lbr_iiwa_link_5",))[0][:3, 3]
    tip_d = np.full(len(t_tip), np.nan)
    elbow_d = np.full(len(t_arm), np.nan)
    for a, b in episodes:
        for times, xyz, d in ((t_tip, tip, tip_d), (t_arm, elbow, elbow_d)):
            inside = (times >= a) & (times < b)
            known = inside & np.isfinite(xyz).all(axis=1)
            if known.any():  # from the episode's first sample that holds a value
                d[inside] = np.linalg.norm(xyz[inside] - xyz[np.argmax(known)], axis=1)
    return NullspaceTrace(episodes, t_tip, tip_d, t_arm, q_arm, elbow_d, note)


def _plot_nullspace(plt, tr: NullspaceTrace, lost, out: Path) -> Path:
    """``nullspace.png``: the measured iiwa joints (Fig. 8b), the tip's drift (8c) and the
    elbow's travel (8d), each episode from the moment the null-space pedal went down."""
    fig, axes = plt.subplots(3, 1, sharex=True, figsize=(8, 8))
    for k in range(7):
        axes[0].plot(*_broken(tr.t_arm, tr.q_arm[:, k], lost), label=f"joint {k + 1}")
    axes[0].set_ylabel("joint [rad]")
    axes[0].legend(loc="best", ncol=4, fontsize="small")
    axes[1].plot(*_broken(tr.t_tip, tr.tip_drift_m * 1e6, lost))
    axes[1].set_ylabel("tip drift [µm]")
    axes[2].plot(*_broken(tr.t_arm, tr.elbow_travel_m * 1e3, lost))
    axes[2].set_ylabel("elbow travel [mm]")
    _mark_episodes(axes, tr.episodes, "tab:green", lost)
    axes[0].set_title(
        f"Null-space motion (Fig. 8b–d): tip drift up to {tr.tip_drift_max_m * 1e6:.3g} µm, "
        f"elbow {tr.elbow_travel_max_m * 1e3:.3g} mm{tr.note}",
        fontsize="medium",
    )
    axes[-1].set_xlabel("time [s] (green: null-space pedal held)")
    return _save(fig, out / "nullspace.png")


def _mark_episodes(axes, episodes: list[tuple[float, float]], colour: str, lost) -> None:
    """Tint each pedal episode and shade each lost span on every axis."""
    for ax in axes:
        for a, b in episodes:
            ax.axvspan(a, b, color=colour, alpha=0.08, lw=0)
        _shade(ax, lost)


def _output_dir(out_dir: str | Path) -> Path:
    """``out_dir``, created if missing (a one-line RecordingError if it cannot be)."""
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise RecordingError(
            f"{out}: cannot create the output directory ({exc.strerror})"
        ) from None
    return out


def _lost_spans(rec: Recording) -> list[tuple[float, float]]:
    """The time ranges [s] the recording lost; a side with no bound ends at its data."""
    ts = [m.t for m in rec.messages]
    if not ts:
        return []
    lo, hi = min(ts), max(ts)
    spans = []
    for x in rec.losses:
        if x.t_start is None and x.t_end is None:
            continue
        spans.append((lo if x.t_start is None else x.t_start, hi if x.t_end is None else x.t_end))
    return spans


def _broken(
    t: np.ndarray, y: np.ndarray, lost: list[tuple[float, float]]
) -> tuple[np.ndarray, np.ndarray]:
    """``t``, ``y`` with a NaN between the two samples on either side of each lost span, so
    that no line is drawn across it."""
    at = sorted({int(np.searchsorted(t, (a + b) / 2)) for a, b in lost})
    at = [i for i in at if 0 < i < len(t)]
    return np.insert(t, at, np.nan), np.insert(np.asarray(y, dtype=float), at, np.nan, axis=0)


def _shade(ax, lost: list[tuple[float, float]]) -> bool:
    """Grey out the lost spans (one legend entry); whether there were any."""
    for k, (a, b) in enumerate(lost):
        ax.axvspan(a, b, color="0.85", zorder=0, label=None if k else "lost (damaged recording)")
    return bool(lost)


def _mode_index(path: str | Path, m: Message) -> int:
    where = f"{path}: /mode message at t={m.t:.3f} s"
    if not isinstance(m.data, dict) or "mode" not in m.data:
        raise RecordingError(f"{where}: field 'mode': missing")
    mode = m.data["mode"]
    if not isinstance(mode, str) or mode not in MODES:
        raise RecordingError(f"{where}: unknown mode {mode!r} (valid: {', '.join(MODES)})")
    return MODES.index(mode)


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    try:
        fig.savefig(path, dpi=110)
    except OSError as exc:
        raise RecordingError(f"{path}: cannot write ({exc.strerror})") from None
    import matplotlib.pyplot as plt

    plt.close(fig)
    return path
