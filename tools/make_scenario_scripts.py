"""Writes the master and wrench CSVs of the shipped scenarios (scenarios/*.csv).

Run from the repository root: ``python tools/make_scenario_scripts.py``.  The scripts are
plain CSV so that users can read them and write their own the same way.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

OUT = Path(__file__).resolve().parents[1] / "scenarios"
HEADER_M = "t,x,y,z,qx,qy,qz,qw,grip,pedal"
HEADER_W = "t,fx,fy,fz,tx,ty,tz"


def master_rows(keys):
    """keys: (t, xyz, rotation angle about x [rad], pedal); linear in between (the runtime
    interpolates, so few rows are needed)."""
    rows = [HEADER_M]
    for t, xyz, ax, pedal in keys:
        q = (math.sin(ax / 2), 0.0, 0.0, math.cos(ax / 2))
        rows.append(
            f"{t:.3f},{xyz[0]:.5f},{xyz[1]:.5f},{xyz[2]:.5f},{q[0]:.7f},{q[1]:.7f},{q[2]:.7f},{q[3]:.7f},0.0,{pedal}"
        )
    return "\n".join(rows) + "\n"


def wrench_rows(keys):
    rows = [HEADER_W] + [",".join(f"{v:.4f}" for v in (t, *w)) for t, w in keys]
    return "\n".join(rows) + "\n"


def write(name, text):
    (OUT / name).write_text(text)
    print("wrote", OUT / name)


Z = (0.0, 0.0, 0.0)

# insertion into the oesophagus: hand forward towards the monitor 0.30 m in 6 s (scale 0.5)
write(
    "insertion_oesophagus_master.csv",
    master_rows(
        [
            (0.0, Z, 0.0, "none"),
            (0.3, Z, 0.0, "teleop"),
            (6.3, (0.0, 0.0, 0.30), 0.0, "teleop"),
            (7.0, (0.0, 0.0, 0.30), 0.0, "teleop"),
            (7.2, (0.0, 0.0, 0.30), 0.0, "none"),
        ]
    ),
)


# look back in free space: insert 4 cm, then follow the tip along a retroflexion of the three
# sections (40° each in plane A, base held): the hand moves along that arc and turns 120° about
# the monitor's x axis, as a surgeon curling the view back would.
def lookback_rows(scale=0.5, insert=0.04, start_insertion=-0.20, bend_deg=120.0, n=60):
    import pinocchio as pin

    from i2snake.config.placement import load_placement
    from i2snake.config.platform import load_platform
    from i2snake.model.snake import SnakeModel

    bend = math.radians(bend_deg)
    platform, placement = load_platform(), load_placement("ent")
    snake = SnakeModel(platform.snake)
    T_world_base = placement.rcm.frame() @ np.diag([1.0, 1.0, 1.0, 1.0])
    T_world_base[:3, 3] += (start_insertion + insert) * T_world_base[:3, 2]
    T_cam0 = T_world_base @ snake.frame_pose(np.zeros(7), "camera")
    T_tip0 = T_world_base @ snake.frame_pose(np.zeros(7), "tip")
    R_c = T_cam0[:3, :3]
    keys = [
        (0.0, Z, None, "none"),
        (0.3, Z, None, "teleop"),
        (2.3, (0.0, 0.0, insert / scale), None, "teleop"),
    ]
    for i in range(1, n + 1):
        a = bend * i / n / 3
        T = T_world_base @ snake.frame_pose(np.array([0, a, 0, a, 0, a, 0.0]), "tip")
        dp = R_c.T @ (T[:3, 3] - T_tip0[:3, 3]) / scale  # hand motion in monitor = camera axes
        dR = R_c.T @ (T[:3, :3] @ T_tip0[:3, :3].T) @ R_c
        keys.append((2.3 + 6.0 * i / n, (dp[0], dp[1], insert / scale + dp[2]), dR, "teleop"))
    keys.append((9.0, keys[-1][1], keys[-1][2], "teleop"))
    rows = [HEADER_M]
    for t, xyz, R, pedal in keys:
        qx, qy, qz, qw = (0.0, 0.0, 0.0, 1.0)
        if R is not None:
            qu = pin.Quaternion(R)
            qx, qy, qz, qw = qu.x, qu.y, qu.z, qu.w
        rows.append(
            f"{t:.3f},{xyz[0]:.6f},{xyz[1]:.6f},{xyz[2]:.6f},{qx:.7f},{qy:.7f},{qz:.7f},{qw:.7f},0.0,{pedal}"
        )
    return "\n".join(rows) + "\n"


write("lookback_master.csv", lookback_rows())

# global positioning: the global pedal held while the hand pushes the handle towards the mouth
write(
    "global_master.csv",
    master_rows(
        [
            (0.0, Z, 0.0, "none"),
            (0.2, Z, 0.0, "global"),
            (2.0, Z, 0.0, "global"),
            (2.2, Z, 0.0, "none"),
        ]
    ),
)
write(
    "global_wrench.csv",
    wrench_rows(
        [
            (0.0, (0, 0, 0, 0, 0, 0)),
            (0.30, (0, 0, 0, 0, 0, 0)),
            (
                0.35,
                (0, 0, 1.5, 0, 0, 0.2),
            ),  # 1.5 N along the sensor z (the insertion axis), 0.2 N·m roll
            (0.90, (0, 0, 1.5, 0, 0, 0.2)),
            (0.95, (0, 0, 0, 0, 0, 0)),
            (2.2, (0, 0, 0, 0, 0, 0)),
        ]
    ),
)


def nullspace_force_in_sensor(newtons):
    """The handle force (sensor frame) that drives the elbow along its null-space direction
    at the scenario's start configuration."""
    from i2snake.config.placement import load_placement
    from i2snake.config.platform import load_platform
    from i2snake.control import ArmIK
    from i2snake.control.nullspace import elbow_force_map
    from i2snake.model.iiwa import ArmModel
    from i2snake.runtime.session import start_configuration

    platform, placement = load_platform(), load_placement("ent")
    q = start_configuration(platform, placement, -0.03, np.zeros(7))
    arm = ArmModel(platform)
    T_fm = elbow_force_map(ArmIK(arm, "snake_base"), q, 2)[0]  # unit, arm base axes
    R_base_ft = arm.frame_pose(q, "ft_sensor")[:3, :3]
    return R_base_ft.T @ (newtons * T_fm)


f = nullspace_force_in_sensor(4.0)
write(
    "nullspace_master.csv",
    master_rows(
        [
            (0.0, Z, 0.0, "none"),
            (0.2, Z, 0.0, "nullspace"),
            (7.0, Z, 0.0, "nullspace"),
            (7.2, Z, 0.0, "none"),
        ]
    ),
)
write(
    "nullspace_wrench.csv",
    wrench_rows(
        [
            (0.0, (0, 0, 0, 0, 0, 0)),
            (0.3, (0, 0, 0, 0, 0, 0)),
            (0.8, (*f, 0, 0, 0)),
            (6.3, (*f, 0, 0, 0)),
            (6.8, (0, 0, 0, 0, 0, 0)),
            (7.2, (0, 0, 0, 0, 0, 0)),
        ]
    ),
)

# the headless demo of `i2snake teleop`: push to the mouth, insert, move the elbow
write(
    "demo_master.csv",
    master_rows(
        [
            (0.0, Z, 0.0, "none"),
            (0.2, Z, 0.0, "global"),
            (1.6, Z, 0.0, "global"),
            (1.8, Z, 0.0, "none"),
            (2.0, Z, 0.0, "teleop"),
            (5.0, (0.0, 0.0, 0.15), 0.0, "teleop"),
            (5.3, (0.0, 0.0, 0.15), 0.0, "none"),
            (5.5, (0.0, 0.0, 0.15), 0.0, "nullspace"),
            (7.5, (0.0, 0.0, 0.15), 0.0, "nullspace"),
            (7.7, (0.0, 0.0, 0.15), 0.0, "none"),
        ]
    ),
)
write(
    "demo_wrench.csv",
    wrench_rows(
        [
            (0.0, (0, 0, 0, 0, 0, 0)),
            (0.30, (0, 0, 0, 0, 0, 0)),
            (0.35, (0, 0, 1.5, 0, 0, 0)),
            (0.80, (0, 0, 1.5, 0, 0, 0)),
            (0.85, (0, 0, 0, 0, 0, 0)),
            (5.6, (0, 0, 0, 0, 0, 0)),
            (5.8, (*f, 0, 0, 0)),
            (7.2, (*f, 0, 0, 0)),
            (7.4, (0, 0, 0, 0, 0, 0)),
        ]
    ),
)
