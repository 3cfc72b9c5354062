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
            "joint_limits_rad": [
                [float(lo), float(hi)] for lo, hi in zip(snake.lower, snake.upper, strict=True)
            ],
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
    t.add_row(
        "snake",
        f"{s['dof']} DOF, {s['vertebrae']} vertebrae, {s['rolling_joints']} rolling joints, {s['sections']} sections",
    )
    t.add_row("", f"length {s['length_m'] * 1e3:.1f} mm, Ø {s['outer_diameter_m'] * 1e3:.1f} mm")
    t.add_row(
        "",
        f"{s['channels']} channels of Ø {s['channel_diameter_m'] * 1e3:.1f} mm: {', '.join(s['channel_names'])}",
    )
    t.add_row(
        "",
        f"{s['tendons']} tendons, {s['motors']} motors; camera {s['camera_resolution'][0]}×{s['camera_resolution'][1]}",
    )
    bend = math.degrees(s["max_bend_one_plane_rad"])
    t.add_row(
        "",
        f"bend per plane up to {bend:.0f}°" + (" (retroflexion ≥ 180°)" if bend >= 180.0 else ""),
    )
    for name, (lo, hi) in zip(s["actuated"], s["joint_limits_rad"], strict=True):
        t.add_row("", f"  {name:<11} [{math.degrees(lo):7.1f}°, {math.degrees(hi):6.1f}°]")
    t.add_row(
        "instruments",
        f"{ins['count']} × {ins['dof']} DOF + grasper, Ø {ins['diameter_m'] * 1e3:.1f} mm",
    )
    t.add_row("arm", f"{arm['model']}, {arm['dof']} DOF")
    for i, ((_lo, hi), v) in enumerate(
        zip(arm["joint_limits_rad"], arm["velocity_limits_rad_s"], strict=True), 1
    ):
        t.add_row("", f"  A{i} ±{math.degrees(hi):.0f}°, {math.degrees(v):.0f}°/s")
    t.add_row("config", doc["config"])
    Console(markup=False).print(t)  # "[rad]" is a unit, not rich markup


def _pose(T: np.ndarray) -> dict:
    return {"position_m": T[:3, 3].tolist(), "rotation": T[:3, :3].tolist()}


@click.command()
@click.option(
    "--q",
    "q_text",
    required=True,
    metavar="Q1,…,Q7",
    help="Snake coordinates [rad]: roll, proximal_A, proximal_B, middle_A, middle_B, distal_A, distal_B.",
)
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
    from i2snake.model.snake import ACTUATED, SnakeModel

    given = np.array(parse_floats(q_text, 7, "--q"))
    q = np.radians(given) if deg else given
    snake = SnakeModel(_platform(config_path).snake)
    # a value out of its limits is a bad --q (exit 2) in either unit, said in the user's unit
    to_user, unit = (np.degrees, "°") if deg else (lambda x: x, " rad")
    for name, v, r, lo, hi in zip(ACTUATED, given, q, snake.lower, snake.upper, strict=True):
        if not lo - 1e-12 <= r <= hi + 1e-12:  # check_q's tolerance
            a, b = to_user(lo), to_user(hi)
            raise click.BadParameter(
                f"joint {name!r} = {v:g}{unit} is outside its limits [{a:.6g}{unit}, {b:.6g}{unit}]",
                param_hint="--q",
            )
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


@click.command("export-urdf")
@click.option(
    "--out",
    "out_dir",
    required=True,
    type=click.Path(file_okay=False, path_type=Path),
    help="Directory to write the URDFs (and the iiwa meshes) into; created if missing.",
)
@CONFIG_OPTION
@click.option("--json", "as_json", is_flag=True, help="Print the written paths as JSON.")
@run_guarded
def export_urdf(out_dir: Path, config_path: Path | None, as_json: bool) -> None:
    """Write the platform's URDFs (the kinematics the simulator and the controllers use),
    generated from the platform configuration (an instrument at zero is deployed as simulated).

    \b
    Files: snake.urdf (the 7-DOF snake: base roll + 24 rolling half joints),
           instrument.urdf (one 5-hinge instrument with its grasper),
           i2snake_on_iiwa.urdf (iiwa 14 + F/T sensor + handle + snake + 2 instruments),
           meshes/ (the iiwa's meshes, referenced relatively).
    """
    from i2snake.model.urdf import export_urdfs

    try:
        files = export_urdfs(_platform(config_path), out_dir)
    except OSError as exc:
        raise click.ClickException(f"{out_dir}: cannot write ({exc.strerror})") from None
    if as_json:
        echo_json({k: str(v) for k, v in files.items()})
    else:
        for role, path in files.items():
            click.echo(f"{role:<11} {path}")


@click.command()
@click.option(
    "--samples",
    default=2000,
    show_default=True,
    type=click.IntRange(1, 1_000_000),
    help="Random configurations within the limits.",
)
@click.option("--seed", default=0, show_default=True, type=click.IntRange(min=0))
@CONFIG_OPTION
@click.option("--json", "as_json", is_flag=True, help="Print JSON alone on stdout.")
@run_guarded
def tendons(samples: int, seed: int, config_path: Path | None, as_json: bool) -> None:
    """Slack and over-tension of each antagonistic tendon pair across the workspace.

    With the tendon holes on the rolling-centre line (tendons.hole_depth = rolling_radius) a
    capstan keeps every pair exactly taut; any other hole depth shows here how much cable
    each pair lacks (over-tension) or has spare (slack).
    """
    from i2snake.model.tendons import TendonModel

    model = TendonModel(_platform(config_path).snake)
    rep = model.workspace_report(samples, seed)
    rep["tendons"] = model.count
    if as_json:
        echo_json(rep)
        return
    from rich.console import Console
    from rich.table import Table

    t = Table(
        title=f"{model.count} tendons, {samples} configurations "
        f"(hole depth {rep['hole_depth_m'] * 1e3:.2f} mm, rolling radius {rep['rolling_radius_m'] * 1e3:.2f} mm)"
    )
    for col in ("motor", "max over-tension [µm]", "max slack [µm]", "capstan range [°]"):
        t.add_column(col)
    for pair, (lo, hi) in zip(rep["pairs"], rep["motor_range_rad"][1:], strict=True):
        t.add_row(
            pair["motor"],
            f"{pair['max_over_tension_m'] * 1e6:.2f}",
            f"{pair['max_slack_m'] * 1e6:.2f}",
            f"{math.degrees(lo):.0f} … {math.degrees(hi):.0f}",
        )
    Console(markup=False).print(t)  # "[rad]" is a unit, not rich markup
