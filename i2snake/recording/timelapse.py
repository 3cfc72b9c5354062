"""Time-lapse pictures of a recorded run: the paper's Figs. 5, 7 and 8e–f.

The paper shows each mode as a time-lapse photograph of the platform: teleoperation with its
master–slave position pairs (Fig. 5), global positioning from a start S to a goal G (Fig. 7),
the null-space motion of the elbow while the tip stays (Figs. 8e–f).  These are drawn here
from a recording: the platform the run used (the scene and platform stored in the recording)
is posed at a few instants of a pedal episode and rendered from outside, and the instants are
laid over one another as in a multiple exposure:

* the last instant is drawn as it is; each earlier one is laid over it, fainter the earlier it
  is, and tinted with its instant's colour (the same colour marks it in the plots beside);
* the robot is rendered alone as well, so a part hidden behind the phantom or another body
  (the snake inside the oesophagus) shows through, fainter still ("x-ray");
* the camera looks from the scene's overview direction at the whole robot, as it stood at
  every instant.

The poses are the simulator's true joints (``/ground_truth``, recorded by simulated runs), else
the measured iiwa joints and the commanded snake and instrument joints (a run on the robot,
whose snake joints are not measured): the picture says which.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from i2snake.recording.mcap_log import Recording, RecordingError, read_recording
from i2snake.recording.plots import _episodes, _recording_end

#: the modes drawn, the paper's figure for each
FIGURES = {"teleop": "Fig. 5", "global": "Fig. 7", "nullspace": "Figs. 8e-f"}
INSTANTS = 6
XRAY = 0.4  # a hidden part's opacity, relative to its instant's
FRAME_MARGIN = 1.15  # the framed robot's bounding sphere, enlarged by this
STALE = 0.05  # [s] an instant this far from its nearest recorded pose is drawn as stale
ELBOW = "lbr_iiwa_link_5"  # the paper's elbow (Fig. 8d: the base of joint 5)


@dataclass
class TimeLapse:
    """One pedal episode drawn as a time-lapse.

    Attributes:
        mode: ``teleop``, ``global`` or ``nullspace``.
        episode: When its pedal went down and up [s].
        times: The instants drawn [s] (the last is the episode's end).
        image: The composite (H×W×3 uint8).
        base_image: The scene at the last instant alone, as rendered (H×W×3 uint8).
        robot_masks: Where the robot is at each instant, rendered alone (K×H×W bool).
        tip_m, elbow_m: The snake tip's and the elbow's world positions at each instant, from
            the rendered pose (PyBullet's link frames).
        tip_px, elbow_px: The same, in image pixels (column, row).
        path_m: The tip's path over the whole episode (every recorded ``/tip`` sample,
            world) [m]; ``path_px`` the same in image pixels.
        tip_recorded_m: The recorded tip (``/tip``) at each instant [m].
        source: Where the poses come from, one line.
    """

    mode: str
    episode: tuple[float, float]
    times: np.ndarray
    image: np.ndarray
    base_image: np.ndarray
    robot_masks: np.ndarray
    tip_m: np.ndarray
    elbow_m: np.ndarray
    tip_px: np.ndarray
    elbow_px: np.ndarray
    path_m: np.ndarray
    path_px: np.ndarray
    tip_recorded_m: np.ndarray
    source: str


class _Poses:
    """The platform's joints at any time of a recording (the nearest sample before it)."""

    def __init__(self, rec: Recording) -> None:
        truth = rec.topic("/ground_truth")
        if truth:
            self.t = np.array([m.t for m in truth])
            self.arm = rec.field("/ground_truth", "arm_rad", 7)
            self.snake = rec.field("/ground_truth", "snake_joints_rad", 25)
            self.instruments = [_instruments(rec, m) for m in truth]
            self.source = "the simulator's true joints"
            self._keep_finite(rec)
            return
        measured, command = rec.topic("/measured"), rec.topic("/command")
        if not measured or not command:
            raise RecordingError(
                f"{rec.path}: no /ground_truth, or /measured and /command, to pose the "
                "platform from"
            )
        self.t = np.array([m.t for m in measured])
        self.arm = rec.field("/measured", "arm_rad", 7)
        tc = np.array([m.t for m in command])
        at = np.clip(np.searchsorted(tc, self.t, side="right") - 1, 0, len(tc) - 1)
        self.snake = rec.field("/command", "snake_rad", 7)[at]
        self.instruments = [_instruments(rec, command[i]) for i in at]
        self.source = "the measured iiwa joints, the snake as commanded (no ground truth)"
        self._keep_finite(rec)

    def _keep_finite(self, rec: Recording) -> None:
        """Leave out the samples with a joint that is not a number (a NaN is recorded as
        null): the pose before stands in for them, as for a lost stretch."""
        ok = np.isfinite(self.arm).all(axis=1) & np.isfinite(self.snake).all(axis=1)
        if not ok.any():
            raise RecordingError(f"{rec.path}: no sample with every joint known to pose from")
        self.t, self.arm, self.snake = self.t[ok], self.arm[ok], self.snake[ok]
        self.instruments = [q for q, keep in zip(self.instruments, ok, strict=True) if keep]

    def at(self, t: float) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
        i = self.index(t)
        return self.arm[i], self.snake[i], self.instruments[i]

    def index(self, t: float) -> int:
        return int(np.clip(np.searchsorted(self.t, t + 1e-9, side="right") - 1, 0, len(self.t) - 1))

    def stale(self, t: float) -> bool:
        """No pose was recorded near ``t`` (a stretch lost to damage): the last one before it
        stands in."""
        return abs(t - float(self.t[self.index(t)])) > STALE


def _instruments(rec: Recording, m: Any) -> dict[str, np.ndarray]:
    v = m.data.get("instruments_rad") if isinstance(m.data, dict) else None
    if v is None:
        return {}
    if not isinstance(v, dict):
        raise RecordingError(
            f"{rec.path}: {m.topic} at t = {m.t:.3f} s: instruments_rad is not a mapping"
        )
    out = {}
    for name, q in v.items():
        try:
            out[str(name)] = np.array([np.nan if x is None else float(x) for x in q])
        except (TypeError, ValueError):
            raise RecordingError(
                f"{rec.path}: {m.topic} at t = {m.t:.3f} s: instruments_rad.{name} is not "
                "a list of numbers"
            ) from None
    return out


def read_timelapses(
    path: str | Path | Recording,
    instants: int = INSTANTS,
    modes: tuple[str, ...] = tuple(FIGURES),
) -> list[TimeLapse]:
    """Every episode of ``modes`` in a recording (a path, or one already read), drawn (see
    the module docstring).

    Raises:
        RecordingError: the recording holds no scene and platform to draw (older files) or
            no joints, or they do not load.
    """
    from i2snake.errors import I2SnakeError

    rec = path if isinstance(path, Recording) else read_recording(path)
    path = rec.path
    end = _recording_end(rec)
    md = rec.topic("/mode")
    wanted = [(mode, ep) for mode in modes for ep in _episodes(md, mode, end)]
    if not wanted:
        return []
    from i2snake.runtime.replay import _recorded_scene

    try:
        scene, platform = _recorded_scene(path, rec.metadata)
    except I2SnakeError as exc:
        raise RecordingError(f"{path}: the recorded scene does not load ({exc})") from None
    if scene is None:
        raise RecordingError(f"{path}: the recording holds no scene to draw the run in")
    poses = _Poses(rec)
    tip_t = np.array([m.t for m in rec.topic("/tip")])
    tip_p = rec.field("/tip", "actual_m", 3)
    from i2snake.sim import World
    from i2snake.sim._pybullet import stdout_to_stderr

    with stdout_to_stderr():
        try:
            world = World(scene, platform=platform)
        except I2SnakeError as exc:  # e.g. a phantom mesh (recorded by its path) now gone
            raise RecordingError(f"{path}: the recorded scene cannot be built ({exc})") from None
        with world:
            return [
                _draw(world, poses, mode, ep, instants, tip_t, tip_p)
                for mode, ep in sorted(wanted, key=lambda x: x[1][0])
            ]


def _draw(
    world: Any,
    poses: _Poses,
    mode: str,
    episode: tuple[float, float],
    instants: int,
    tip_t: np.ndarray,
    tip_p: np.ndarray,
) -> TimeLapse:
    from i2snake.sim._pybullet import pb
    from i2snake.sim.camera import project_points, render_layers, view_projection

    c, robot = world.client, world.robot
    a, b = episode
    inside = tip_t[(tip_t >= a) & (tip_t <= b)]
    t1 = float(inside[-1]) if len(inside) else b  # the last sample inside the episode
    times = np.linspace(a, t1, max(2, instants))
    links = list(range(pb.getNumJoints(robot, physicsClientId=c)))
    at_instants, tip_m, elbow_m = [], [], []
    for t in times:
        q_arm, q_snake, q_instr = poses.at(float(t))
        world.pose_for_picture(q_arm, q_snake, _known(world, q_instr))
        states = pb.getLinkStates(robot, links, computeForwardKinematics=1, physicsClientId=c)
        at_instants.append(np.array([s[4] for s in states]))
        tip_m.append(world.link_frame("snake_tip").T[:3, 3])
        elbow_m.append(world.link_frame(ELBOW).T[:3, 3])
    eye, target, fov, width, height = _framing(world, np.array(at_instants))
    up = np.array([0.0, 0.0, 1.0])
    near, far = 0.02, 10.0
    cam = (eye, target, up, fov, width, height, near, far)
    light = (0.3, 0.5, 1.0)
    world.tip_camera.show_room(True)
    # the scene as it is at the end, then the robot alone at every instant
    base_rgb, base_depth, _ = render_layers(c, *cam, light_direction=light)
    others = [
        pb.getBodyUniqueId(i, physicsClientId=c) for i in range(pb.getNumBodies(physicsClientId=c))
    ]
    others = [o for o in others if o != robot]
    kept = {o: pb.getBasePositionAndOrientation(o, physicsClientId=c) for o in others}
    comp = base_rgb.astype(float)
    colours = instant_colours(len(times))
    masks = []
    try:
        for o in others:  # out of sight: the robot alone
            pb.resetBasePositionAndOrientation(o, [0.0, 0.0, -1e3], [0, 0, 0, 1], physicsClientId=c)
        for k, t in enumerate(times):
            q_arm, q_snake, q_instr = poses.at(float(t))
            world.pose_for_picture(q_arm, q_snake, _known(world, q_instr))
            rgb, depth, ids = render_layers(c, *cam, light_direction=light)
            last = k == len(times) - 1
            alpha = 1.0 if last else 0.3 + 0.45 * k / max(1, len(times) - 1)
            tinted = rgb.astype(float) * 0.7 + 255.0 * colours[k][:3] * 0.3
            mine = ids == robot
            masks.append(mine)
            seen = mine & (depth <= base_depth + 2e-3)
            hidden = mine & ~seen
            if not last:
                comp[seen] = (1 - alpha) * comp[seen] + alpha * tinted[seen]
            comp[hidden] = (1 - XRAY * alpha) * comp[hidden] + XRAY * alpha * tinted[hidden]
    finally:
        for o, (p, q) in kept.items():
            pb.resetBasePositionAndOrientation(o, p, q, physicsClientId=c)
    view, proj = view_projection(c, *cam)
    tip_m, elbow_m = np.array(tip_m), np.array(elbow_m)
    sel = (tip_t >= a) & (tip_t <= b)
    return TimeLapse(
        mode=mode,
        episode=episode,
        times=times,
        image=np.clip(comp, 0, 255).astype(np.uint8),
        base_image=base_rgb,
        robot_masks=np.array(masks),
        tip_m=tip_m,
        elbow_m=elbow_m,
        tip_px=project_points(tip_m, view, proj, width, height),
        elbow_px=project_points(elbow_m, view, proj, width, height),
        path_m=tip_p[sel],
        path_px=project_points(tip_p[sel], view, proj, width, height),
        tip_recorded_m=np.array(
            [tip_p[max(0, int(np.searchsorted(tip_t, t + 1e-9, side="right")) - 1)] for t in times]
        ),
        source=poses.source
        + "".join(
            f"; {t:.2f} s lost, drawn at the pose before" for t in times if poses.stale(float(t))
        ),
    )


def _known(world: Any, q: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The instruments this world has, with finite joints."""
    return {n: v for n, v in q.items() if n in world.instrument_idx and np.isfinite(v).all()}


def instant_colours(n: int) -> np.ndarray:
    """One RGBA colour per instant (n×4, 0–1), early → late, as in the plots beside."""
    import matplotlib

    return np.asarray(matplotlib.colormaps["viridis"](np.linspace(0.0, 0.9, n)))


def _framing(world: Any, links: np.ndarray) -> tuple[np.ndarray, np.ndarray, float, int, int]:
    """A camera from the scene's overview direction on the robot at every instant (links:
    instants × links × 3, the links' origins): eye, target, vertical field of view, width,
    height."""
    o = world.scene.camera.overview
    direction = np.array(o.eye, dtype=float) - np.array(o.target, dtype=float)
    direction /= np.linalg.norm(direction)
    pts = links.reshape(-1, 3)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    target = 0.5 * (lo + hi)
    radius = float(np.max(np.linalg.norm(pts - target, axis=1)))
    distance = FRAME_MARGIN * radius / math.sin(0.5 * o.fov_y)
    return target + direction * distance, target, o.fov_y, o.width, o.height


def write_timelapse_figures(
    path: str | Path | Recording, out_dir: str | Path, instants: int = INSTANTS
) -> list[Path]:
    """``timelapse_<mode>.png`` for each pedal episode drawn (``_2``, ``_3``… for later
    episodes of a mode); return them."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from i2snake.recording.plots import _output_dir, _save

    rec = path if isinstance(path, Recording) else read_recording(path)
    drawn = read_timelapses(rec, instants)
    out = _output_dir(out_dir)
    files, count = [], dict.fromkeys(FIGURES, 0)
    for lapse in drawn:
        count[lapse.mode] += 1
        n = count[lapse.mode]
        name = f"timelapse_{lapse.mode}{'' if n == 1 else f'_{n}'}.png"
        if lapse.mode == "teleop":
            fig = _teleop_figure(plt, lapse, rec)
        else:
            fig = _image_figure(plt, lapse)
        files.append(_save(fig, out / name))
    return files


def _outline() -> list[Any]:
    from matplotlib import patheffects

    return [patheffects.withStroke(linewidth=2.5, foreground="k")]


def _image_figure(plt: Any, lapse: TimeLapse) -> Any:
    h, w = lapse.image.shape[:2]
    fig, ax = plt.subplots(figsize=(w / 80, h / 80 + 0.6))
    _draw_image(ax, lapse)
    a, b = lapse.episode
    if lapse.mode == "global":
        s, g = lapse.tip_px[0], lapse.tip_px[-1]
        moved = float(np.linalg.norm(lapse.tip_m[-1] - lapse.tip_m[0]))
        for p, label in ((s, "S"), (g, "G")):
            ax.annotate(
                label,
                p,
                xytext=(8, -8),
                textcoords="offset points",
                color="w",
                weight="bold",
                path_effects=_outline(),
            )
        ax.set_title(
            f"Global positioning ({FIGURES['global']}), {a:.2f}–{b:.2f} s: "
            f"the tip moved {moved * 1e3:.1f} mm from S to G",
            fontsize=9,
        )
    else:
        travel = float(np.max(np.linalg.norm(lapse.elbow_m - lapse.elbow_m[0], axis=1)))
        drift = float(np.max(np.linalg.norm(lapse.path_m - lapse.path_m[0], axis=1)))
        ax.plot(*lapse.elbow_px.T, "-", color="w", lw=1.2)
        ax.annotate(
            "elbow",
            lapse.elbow_px[-1],
            xytext=(8, 8),
            textcoords="offset points",
            color="w",
            path_effects=_outline(),
        )
        ax.set_title(
            f"Null-space motion ({FIGURES['nullspace']}), {a:.2f}–{b:.2f} s: the elbow "
            f"travelled {travel * 1e3:.0f} mm, the tip {drift * 1e6:.3g} µm",
            fontsize=9,
        )
    return fig


def _draw_image(ax: Any, lapse: TimeLapse) -> None:
    h, w = lapse.image.shape[:2]
    ax.imshow(lapse.image)
    ax.plot(*lapse.path_px.T, "-", color="w", lw=1.0, alpha=0.8)
    ax.scatter(*lapse.tip_px.T, c=instant_colours(len(lapse.times)), s=22, edgecolors="w", zorder=3)
    ax.set_xlim(0, w)
    ax.set_ylim(h, 0)
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_xlabel(
        ", ".join(f"{t:.2f}" for t in lapse.times) + " s (early → late); poses: " + lapse.source,
        fontsize=7,
    )


def _teleop_figure(plt: Any, lapse: TimeLapse, rec: Recording) -> Any:
    t = np.array([m.t for m in rec.topic("/tip")])
    actual = rec.field("/tip", "actual_m", 3)
    desired = rec.field("/tip", "desired_m", 3, nullable=True)
    a, b = lapse.episode
    sel = (t >= a) & (t <= b) & np.isfinite(desired).all(axis=1)
    h, w = lapse.image.shape[:2]
    fig = plt.figure(figsize=(w / 80 * 1.9, h / 80 + 0.6))
    ax = fig.add_subplot(1, 2, 1)
    _draw_image(ax, lapse)
    ax.set_title(f"Teleoperation ({FIGURES['teleop']}), {a:.2f}–{b:.2f} s", fontsize=9)
    ax3 = fig.add_subplot(1, 2, 2, projection="3d")
    colours = instant_colours(len(lapse.times))
    if sel.any():
        o = actual[sel][0]
        d, p = (desired[sel] - o) * 1e3, (actual[sel] - o) * 1e3
        ax3.plot(*d.T, "--", color="0.5", lw=0.8, label="master (scaled, mapped)")
        ax3.plot(*p.T, "-", color="0.2", lw=0.8, label="snake tip")
        ts = t[sel]
        for k, tk in enumerate(lapse.times):
            i = min(int(np.searchsorted(ts, tk + 1e-9, side="right")) - 1, len(ts) - 1)
            i = max(i, 0)
            ax3.scatter(*d[i], marker="o", color=colours[k], s=30)
            ax3.scatter(*p[i], marker="^", color=colours[k], s=30)
            ax3.plot(*np.column_stack([d[i], p[i]]), color=colours[k], lw=0.8)
        ax3.legend(loc="upper left", fontsize=7)
        both = np.vstack([d, p])  # equal axes: a straight line looks straight
        mid = 0.5 * (both.min(axis=0) + both.max(axis=0))
        half = max(0.5 * float(np.max(both.max(axis=0) - both.min(axis=0))), 1.0)
        ax3.set_xlim(mid[0] - half, mid[0] + half)
        ax3.set_ylim(mid[1] - half, mid[1] + half)
        ax3.set_zlim(mid[2] - half, mid[2] + half)
    ax3.set_xlabel("x [mm]")
    ax3.set_ylabel("y [mm]")
    ax3.set_zlabel("z [mm]")
    ax3.set_title("Master–slave position pairs (o master, ^ tip), from the first", fontsize=9)
    return fig
