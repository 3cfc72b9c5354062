"""PNG plots of a recording: master vs tip, RCM error, forces, modes over time (matplotlib)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from i2snake.recording.mcap_log import RecordingError, read_recording

MODES = ("none", "global", "teleop", "nullspace")


def plot_recording(path: str | Path, out_dir: str | Path) -> list[Path]:
    """Write ``tip.png``, ``rcm_error.png``, ``forces.png`` and ``modes.png``; return them."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rec = read_recording(path)
    tip = rec.topic("/tip")
    if not tip:
        raise RecordingError(f"{path}: no /tip messages to plot")
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise RecordingError(
            f"{out}: cannot create the output directory ({exc.strerror})"
        ) from None
    t = np.array([m.t for m in tip])
    actual = np.array([m.data["actual_m"] for m in tip])
    desired = np.array(
        [m.data["desired_m"] if m.data["desired_m"] is not None else [np.nan] * 3 for m in tip],
        dtype=float,
    )
    files = []

    fig, axes = plt.subplots(3, 1, sharex=True, figsize=(8, 7))
    for k, ax in enumerate(axes):
        ax.plot(t, actual[:, k] * 1e3, label="tip (measured)")
        ax.plot(t, desired[:, k] * 1e3, "--", label="scaled master command")
        ax.set_ylabel(f"{'xyz'[k]} [mm]")
    axes[0].legend(loc="best")
    axes[0].set_title("Master command vs snake tip (world frame)")
    axes[-1].set_xlabel("time [s]")
    files.append(_save(fig, out / "tip.png"))

    fig, ax = plt.subplots(figsize=(8, 3.5))
    ax.plot(t, np.array([m.data["rcm_error_m"] for m in tip]) * 1e3)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("RCM error [mm]")
    ax.set_title("Distance of the snake base axis from the RCM")
    files.append(_save(fig, out / "rcm_error.png"))

    fig, ax = plt.subplots(figsize=(8, 3.5))
    w = rec.topic("/wrench")
    if w:
        tw = np.array([m.t for m in w])
        f = np.array([m.data["force_n"] for m in w])
        for k in range(3):
            ax.plot(tw, f[:, k], label=f"handle f{'xyz'[k]}")
    c = rec.topic("/contacts")
    if c:
        ax.plot([m.t for m in c], [m.data["force_max_n"] for m in c], "k", label="contact (max)")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("force [N]")
    ax.set_title("Handle wrench and contact forces")
    if w or c:  # neither recorded (e.g. no observer, stale F/T): no legend to draw
        ax.legend(loc="best")
    files.append(_save(fig, out / "forces.png"))

    fig, ax = plt.subplots(figsize=(8, 2.5))
    md = rec.topic("/mode")
    ax.step([m.t for m in md], [MODES.index(m.data["mode"]) for m in md], where="post")
    ax.set_yticks(range(len(MODES)), MODES)
    ax.set_xlabel("time [s]")
    ax.set_title("Pedal mode")
    files.append(_save(fig, out / "modes.png"))
    return files


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    try:
        fig.savefig(path, dpi=110)
    except OSError as exc:
        raise RecordingError(f"{path}: cannot write ({exc.strerror})") from None
    import matplotlib.pyplot as plt

    plt.close(fig)
    return path
