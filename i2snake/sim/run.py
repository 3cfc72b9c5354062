"""Running a world: hold the platform still (``i2snake sim``) and the simulator benchmark."""

from __future__ import annotations

import logging
import signal
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from i2snake.backends.base import DeviceFault, Pedal
from i2snake.errors import InvalidInput
from i2snake.sim.world import World

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class RunSummary:
    """What a run did: simulated and wall time [s], the real-time factor, and over every step
    the largest single contact force [N] (as a scenario's ``contact_force_max``) and the
    largest arm joint error from the held pose [rad]."""

    sim_time: float
    wall_time: float
    rtf: float
    steps: int
    camera_frames: int
    max_contact_force: float
    max_arm_error: float
    #: why the arm's controller stopped it (its collision stop, ``arm.collision_torque``), at
    #: what time [s]; "" if it did not
    arm_stopped: str = ""
    #: the signal that ended the run early (SIGINT, SIGTERM); "" if it ran its duration
    stopped: str = ""

    def as_dict(self) -> dict[str, Any]:
        """Plain form for ``--json``."""
        return dict(self.__dict__)


def _mode(held: frozenset[Pedal]) -> str:
    for p, name in (
        (Pedal.GLOBAL, "global positioning"),
        (Pedal.NULLSPACE, "collision prevention"),
        (Pedal.TELEOP, "teleoperation"),
    ):
        if p in held:
            return name
    return "idle (no pedal)"


def run_hold(world: World, duration: float, *, gui: bool = False) -> RunSummary:
    """Run ``world`` for ``duration`` simulated seconds with the arm holding its pose and the
    snake holding its motors (commands through the sim backends, as a runtime would send
    them: the arm at 1 kHz, the snake at its command rate).  With ``gui`` the loop is paced to
    the wall clock, the HUD is refreshed and the tip camera is shown on the monitor."""
    if not round(duration * world.rate) >= 1:  # (0 steps: 'real-time factor 0.00')
        raise InvalidInput(
            f"duration {duration:g} s is shorter than one physics step "
            f"({1e3 / world.rate:g} ms at the scene's physics.rate)"
        )
    dev = world.backends()
    arm_hold = dev.arm.read().position.copy()
    snake_hold = dev.snake.read().position.copy()
    arm_every = max(1, round(world.rate / world.scene.devices.arm.command_rate))
    snake_every = max(1, round(world.rate / world.scene.devices.snake.command_rate))
    frame_every = max(1, round(world.rate / world.scene.camera.fps))
    hud_every = max(1, round(world.rate / 10))
    from i2snake.sim.gui import stop_requests

    face = None
    clock = None
    # Ctrl-C / SIGTERM end the run with its summary (PyBullet's GUI takes Ctrl-C over; headless
    # under the command line only: a library caller keeps its KeyboardInterrupt)
    stopping = stop_requests(headless=not gui)
    if gui:
        from i2snake.sim.gui import Gui, WallClock

        face, clock = Gui(world), WallClock()
    n = round(duration * world.rate)
    t0 = time.perf_counter()
    max_force = 0.0
    max_err = 0.0
    frames = 0
    arm_stopped = ""
    last_hud_wall, last_hud_step, last_frames = t0, 0, 0
    draw_every = max(1, round(world.rate / 30))  # GUI redraws at 30 Hz, not per physics step
    if face is not None:
        face.request_frame()
    with stopping as stop:
        for k in range(n):
            if stop:  # Ctrl-C or SIGTERM in the GUI: end here, with the summary
                n = k
                break
            if face is not None and k % draw_every == 0:
                face.request_frame()
            if k % arm_every == 0 and not arm_stopped:
                try:
                    dev.arm.command(arm_hold)
                except DeviceFault as exc:  # the collision stop: it holds by itself
                    arm_stopped = f"{world.t:.3f} s: {exc}"
                    log.warning("%s", arm_stopped)
            if k % snake_every == 0:
                dev.snake.command(snake_hold)
            world.step()
            # the largest single contact force and arm error over the run, every step
            max_force = max(max_force, max((c.force for c in world.contacts()), default=0.0))
            max_err = max(max_err, float(np.abs(dev.arm.read().position - arm_hold).max()))
            if face is not None and clock is not None:
                if k % frame_every == 0:
                    face.show_frame(dev.camera.read().rgb)  # type: ignore[union-attr]
                    frames += 1
                if k % hud_every == 0:
                    face.poll_keys()
                    now = time.perf_counter()
                    dt_wall = max(now - last_hud_wall, 1e-9)
                    rates = {
                        "physics": (world.steps - last_hud_step) / dt_wall,
                        "camera": (frames - last_frames) / dt_wall,
                        "arm": world.rate / arm_every,
                        "snake": world.rate / snake_every,
                    }
                    last_hud_wall, last_hud_step, last_frames = now, world.steps, frames
                    held = dev.pedals.read().held
                    face.hud(
                        mode=_mode(held),
                        clutch=Pedal.TELEOP not in held,
                        scale=None,
                        rates=rates,
                        realtime=(k + 1) / world.rate / max(now - t0, 1e-9),
                    )
                    clock.wait_until(world.t)
    wall = time.perf_counter() - t0
    return RunSummary(
        sim_time=n / world.rate,
        wall_time=wall,
        rtf=(n / world.rate) / max(wall, 1e-9),
        steps=n,
        camera_frames=frames,
        max_contact_force=max_force,
        max_arm_error=max_err,
        arm_stopped=arm_stopped,
        stopped=signal.Signals(stop[0]).name if stop else "",
    )


def bench_sim(scene: str = "ent", duration: float = 2.0, frames: int = 10) -> dict[str, float]:
    """The simulator benchmark (full scene, headless): real-time factor without and with the
    tip camera streaming at the scene's fps, the time of one 640×480 frame, and the physics
    rate.  Timing happens here, never in tests."""
    out: dict[str, float] = {}
    with World(scene) as w:
        w.step(200)  # settle
        t0 = time.perf_counter()
        w.run(duration)
        out["rtf_no_camera"] = duration / (time.perf_counter() - t0)
        w.render_tip()  # warm up the renderer
        t0 = time.perf_counter()
        for _ in range(frames):
            w.render_tip()
        out["camera_frame_ms"] = (time.perf_counter() - t0) / frames * 1e3
        w.camera_stream = True
        t0 = time.perf_counter()
        w.run(duration)
        out["rtf_with_camera"] = duration / (time.perf_counter() - t0)
        out["physics_hz"] = w.rate
        out["camera_fps"] = w.scene.camera.fps
        out["step_us_no_camera"] = 1e6 / (out["rtf_no_camera"] * w.rate)
    return out


def drive_motors(world: World, target: np.ndarray, settle: int = 300) -> None:
    """Command the snake motors to ``target`` [rad] through the snake backend, at its command
    rate and within its velocity limit, then step ``settle`` more steps."""
    snake = world.backends().snake
    per = round(snake.command_period * world.rate)
    phi = snake.read().position.copy()
    step = snake.velocity_limit * snake.command_period * 0.99
    while np.any(phi != target):
        phi = phi + np.clip(target - phi, -step, step)
        snake.command(phi)
        world.step(per)
    world.step(settle)


CONTACT_SECTIONS = (1, 2, 3, 4, 5, 6)
"""The section coordinates pressed by :func:`bench_contact` (the roll, 0, is not pressed)."""
CONTACT_BENDS = (-1.0, -0.7, -0.4, 0.5, 0.8, 1.1)
"""The bends [rad] commanded to each, clipped to the section's limits."""


def bench_contact(
    scene: str = "ent",
    sections: tuple[int, ...] = CONTACT_SECTIONS,
    bends: tuple[float, ...] = CONTACT_BENDS,
    progress: Any = None,
) -> dict[str, Any]:
    """Contact quality: each section is bent into the oesophagus wall by its motors (ideal
    transmission) well beyond where the wall lets it go, held 0.3 s, then watched for 0.1 s.

    A press *settles* when the body penetrates the wall by less than 1 mm and no snake joint
    swings by 0.1 rad or more over the last 0.1 s.  Reports, over all presses, the count that
    settled, the joints' swing (peak to peak) and the penetration, and each press.
    ``progress(i, n)`` is called before each press.
    """
    import dataclasses

    from i2snake.config.scene import load_scene

    sc = load_scene(scene)
    tr = dataclasses.replace(
        sc.transmission,
        ground_truth_backlash=(0.0,) * 7,
        ground_truth_elongation=(0.0,) * 7,
        ground_truth_compliance=(0.0,) * 7,
    )
    sc = dataclasses.replace(
        sc, transmission=tr, phantom=dataclasses.replace(sc.phantom, enabled=True)
    )
    cases = []
    jobs = [(s, b) for s in sections for b in bends]
    for i, (section, bend) in enumerate(jobs):
        if progress is not None:
            progress(i, len(jobs))
        with World(sc) as w:
            lo, hi = w.snake_model.lower[section], w.snake_model.upper[section]
            q_cmd = np.zeros(7)
            q_cmd[section] = min(max(bend, lo), hi)
            target = w.capstan_map.motors_from_sections(q_cmd)
            drive_motors(w, np.clip(target, w.motor_lower, w.motor_upper))
            w.run(0.3)
            q = np.empty((100, len(w.snake_idx)))
            for k in range(100):
                w.step(1)
                q[k] = w.ground_truth_half_joint_angles()
            contacts = w.contacts()
            swing = float((q.max(axis=0) - q.min(axis=0)).max())
            pen = max((c.penetration for c in contacts), default=0.0)
            cases.append(
                {
                    "section": section,
                    "bend_rad": float(q_cmd[section]),
                    "swing_rad": swing,
                    "penetration_m": pen,
                    "force_n": float(sum(c.force for c in contacts)),
                    "settled": bool(pen < 1e-3 and swing < 0.1),
                }
            )
    swings = np.array([c["swing_rad"] for c in cases])
    pens = np.array([c["penetration_m"] for c in cases])
    return {
        "presses": len(cases),
        "settled": int(sum(c["settled"] for c in cases)),
        "swing_median_rad": float(np.median(swings)),
        "swing_p90_rad": float(np.percentile(swings, 90)),
        "swing_max_rad": float(swings.max()),
        "penetration_max_m": float(pens.max()),
        "force_median_n": float(np.median([c["force_n"] for c in cases])),
        "cases": cases,
    }
