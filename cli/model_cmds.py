"""``i2snake info``, ``i2snake fk``: the platform model from the command line."""

from __future__ import annotations

import math
from pathlib import Path

import click
import numpy as np

from i2snake.cli._common import echo_json, parse_floats, run_guarded

CONFIG_OPTION = click.option(
    "--config",
    "config_path",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="Platform YAML (default: the shipped assets/config/platform.yaml).",
)


def _platform(config_path: Path | None):
    from i2snake.config.platform import load_platform

    return load_platform(config_path)


def platform_info(platform) -> dict:
    """The ``i2snake info --json`` document."""
    from i2snake.model.snake import SnakeModel

    s = platform.snake
    snake = SnakeModel(s)
    tendons = 4 * 2 * 3 + 2
    return {
        "snake": {
            "dof": 7,
            "actuated": list(snake.actuated_names),
            "vertebrae": s.vertebrae,
            "rolling_joints": s.rolling_joints,
            "sections": 3,
            "length_m": float(np.linalg.norm(snake.frame_pose(np.zeros(7), "tip")[:3, 3])),
            "outer_diameter_m": s.outer_diameter,
            "channels": len(s.channels),
            "channel_names": [c.name for c in s.channels],
            "channel_diameter_m": max(c.diameter for c in s.channels),
            "tendons": tendons,
            "tendons_per_section": 8,
            "motors": 7,
            "camera_resolution": [s.camera.width, s.camera.height],
            "joint_limits_rad": [[float(lo), float(hi)] for lo, hi in zip(snake.lower, snake.upper, strict=True)],
            "max_bend_one_plane_rad": 3 * s.section_limits[1],
        },
        "instrument": {
            "count": platform.instrument.count,
            "dof": platform.instrument.hinges,
            "grasper": True,
            "diameter_m": platform.instrument.diameter,
        },
        "arm": {
            "model": platform.arm.model,
            "dof": 7,
            "joint_limits_rad": [list(lim) for lim in platform.arm.joint_limits],
            "velocity_limits_rad_s": list(platform.arm.velocity_limits),
        },
        "config": platform.source,
    }


@click.command()
@CONFIG_OPTION
@click.option("--json", "as_json", is_flag=True, help="Print JSON alone on stdout.")
@run_guarded
def info(config_path: Path | None, as_json: bool) -> None:
    """Show the platform's numbers: snake, instruments, arm.

    \b
    Examples:
      i2snake info
      i2snake info --json | jq .snake.length_m
    """
    doc = platform_info(_platform(config_path))
    if as_json:
        echo_json(doc)
        return
    from rich.console import Console
    from rich.table import Table

    s, ins, arm = doc["snake"], doc["instrument"], doc["arm"]
    t = Table(title="i²Snake platform", show_header=True)
    t.add_column("part")
    t.add_column("value")
    t.add_row("snake", f"{s['dof']} DOF, {s['vertebrae']} vertebrae, {s['rolling_joints']} rolling joints, {s['sections']} sections")
    t.add_row("", f"length {s['length_m'] * 1e3:.1f} mm, Ø {s['outer_diameter_m'] * 1e3:.1f} mm")
    t.add_row("", f"{s['channels']} channels of Ø {s['channel_diameter_m'] * 1e3:.1f} mm: {', '.join(s['channel_names'])}")
    t.add_row("", f"{s['tendons']} tendons, {s['motors']} motors; camera {s['camera_resolution'][0]}×{s['camera_resolution'][1]}")
    t.add_row("", f"bend per plane up to {math.degrees(s['max_bend_one_plane_rad']):.0f}° (retroflexion ≥ 180°)")
    for name, (lo, hi) in zip(s["actuated"], s["joint_limits_rad"], strict=True):
        t.add_row("", f"  {name:<11} [{math.degrees(lo):7.1f}°, {math.degrees(hi):6.1f}°]")
    t.add_row("instruments", f"{ins['count']} × {ins['dof']} DOF + grasper, Ø {ins['diameter_m'] * 1e3:.1f} mm")
    t.add_row("arm", f"{arm['model']}, {arm['dof']} DOF")
    for i, ((lo, hi), v) in enumerate(zip(arm["joint_limits_rad"], arm["velocity_limits_rad_s"], strict=True), 1):
        t.add_row("", f"  A{i} ±{math.degrees(hi):.0f}°, {math.degrees(v):.0f}°/s")
    t.add_row("config", doc["config"])
    Console().print(t)


def _pose(T: np.ndarray) -> dict:
    return {"position_m": T[:3, 3].tolist(), "rotation": T[:3, :3].tolist()}


@click.command()
@click.option("--q", "q_text", required=True, metavar="Q1,…,Q7",
              help="Snake coordinates [rad]: roll, proximal_A, proximal_B, middle_A, middle_B, distal_A, distal_B.")
@click.option("--deg", is_flag=True, help="Read --q in degrees instead of radians.")
@CONFIG_OPTION
@click.option("--json", "as_json", is_flag=True, help="Print JSON alone on stdout.")
@run_guarded
def fk(q_text: str, deg: bool, config_path: Path | None, as_json: bool) -> None:
    """Forward kinematics of the snake, in its base frame.

    A section angle is the total bend of that section in one plane (A bends towards −y,
    B towards +x of the base frame for positive angles).

    \b
    Examples:
      i2snake fk --q 0,60,0,60,0,60,0 --deg      # retroflexed: the tip looks back
      i2snake fk --q 0,50,0,-50,0,50,0 --deg     # an S-shape
    """
    from i2snake.model.snake import SnakeModel

    q = np.array(parse_floats(q_text, 7, "--q"))
    if deg:
        q = np.radians(q)
    snake = SnakeModel(_platform(config_path).snake)
    snake.check_q(q, limits=True)
    frames = snake.forward(q)
    doc = {
        "q_rad": q.tolist(),
        "tip": _pose(frames["tip"]),
        "camera": _pose(frames["camera"]),
        "bend_angle_rad": snake.bend_angle(q),
        "urdf_joint_positions": snake.urdf_joint_positions(q),
    }
    if as_json:
        echo_json(doc)
        return
    p = frames["tip"][:3, 3] * 1e3
    z = frames["tip"][:3, 2]
    click.echo(f"tip position   [{p[0]:9.3f} {p[1]:9.3f} {p[2]:9.3f}] mm")
    click.echo(f"tip axis       [{z[0]:+.4f} {z[1]:+.4f} {z[2]:+.4f}]")
    click.echo(f"bend from base {math.degrees(doc['bend_angle_rad']):.2f}°")
    pc = frames["camera"][:3, 3] * 1e3
    click.echo(f"camera         [{pc[0]:9.3f} {pc[1]:9.3f} {pc[2]:9.3f}] mm")
