"""PNG plots of a recording: master vs tip, RCM error, forces, modes over time (matplotlib)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from i2snake.recording.mcap_log import Message, Recording, RecordingError, read_recording

MODES = ("none", "global", "teleop", "nullspace")


def plot_recording(path: str | Path, out_dir: str | Path) -> list[Path]:
    """Write ``tip.png``, ``rcm_error.png``, ``forces.png`` and ``modes.png``; return them.

    A recording that lost stretches to damage is plotted from what it holds: the lost time
    ranges are shaded and no line is drawn across them.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rec = read_recording(path)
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
    lost = _lost_spans(rec)
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise RecordingError(
            f"{out}: cannot create the output directory ({exc.strerror})"
        ) from None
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
    return files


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
