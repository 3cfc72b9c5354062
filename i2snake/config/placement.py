"""Where things are in the operating room: the arm base, the RCM at the mouth, the home pose.

This is the ``placement:`` section of a scene file (``scenes/ent.yaml``).  The simulator
scene, the IK benchmarks and teleoperation all read it from there, so they agree on the
geometry.  World frame: z up, x from the patient's head towards the feet, y to the patient's
left; the patient lies supine with the head at the table's −x end.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from i2snake.config.platform import Pose
from i2snake.config.schema import from_dict, load_yaml, param
from i2snake.errors import ConfigError
from i2snake.resources import scenes_dir


@dataclass(frozen=True, kw_only=True)
class Rcm:
    """The remote centre of motion: the mouth entry point and the insertion direction."""

    point: tuple[float, float, float] = param(unit="m")
    normal: tuple[float, float, float] = param(doc="insertion direction (normalised on load)")
    up: tuple[float, float, float] = param(
        (0.0, 0.0, 1.0), doc="anterior direction; the RCM frame's y axis is its part ⟂ normal"
    )

    def _problems(self) -> list[tuple[str, str]]:
        n = np.asarray(self.normal, dtype=float)
        if np.linalg.norm(n) < 1e-9:
            return [("normal", "expected a non-zero direction")]
        u = np.asarray(self.up, dtype=float)
        if np.linalg.norm(np.cross(n, u)) < 1e-6 * np.linalg.norm(n) * max(
            np.linalg.norm(u), 1e-12
        ):
            return [("up", "expected a direction not parallel to normal")]
        return []

    def frame(self) -> np.ndarray:
        """``T_world_rcm``: origin at the mouth entry, z along the insertion, y anterior [4×4]."""
        z = np.asarray(self.normal, dtype=float)
        z = z / np.linalg.norm(z)
        y = np.asarray(self.up, dtype=float)
        y = y - z * (y @ z)
        y /= np.linalg.norm(y)
        T = np.eye(4)
        T[:3, 0], T[:3, 1], T[:3, 2] = np.cross(y, z), y, z
        T[:3, 3] = self.point
        return T


@dataclass(frozen=True, kw_only=True)
class Placement:
    """The arm base in the world, the RCM, and the configuration the platform starts in."""

    arm_base: Pose = field(default_factory=Pose)
    rcm: Rcm
    arm_home: tuple[float, ...] = param(unit="rad", doc="initial iiwa joint positions")
    snake_home: tuple[float, ...] = param((0.0,) * 7, unit="rad")
    insertion_home: float = param(-0.03, unit="m", doc="snake base along the RCM normal at home")

    def _problems(self) -> list[tuple[str, str]]:
        out = []
        if len(self.arm_home) != 7:
            out.append(("arm_home", f"expected 7 joint values, got {len(self.arm_home)}"))
        if len(self.snake_home) != 7:
            out.append(("snake_home", f"expected 7 snake coordinates, got {len(self.snake_home)}"))
        return out


def scene_path(name_or_path: str | Path) -> Path:
    """``ent`` → ``scenes/ent.yaml``; a path (a ``.yaml``/``.yml`` name, or a file) is returned
    as it is — a folder called ``ent`` in the working directory is not a scene.  A bare name
    that is not shipped is ``NAME.yaml`` (or ``.yml``) in the working folder if there is one
    (the rule ``simulate NAME`` follows for scenarios); else the shipped path, which the
    loader reports as an unknown scene."""
    p = Path(name_or_path)
    if p.suffix in (".yaml", ".yml") or p.is_file():
        return p
    shipped = scenes_dir() / f"{name_or_path}.yaml"
    if not shipped.is_file() and len(p.parts) == 1:
        for local in (Path(f"{name_or_path}.yaml"), Path(f"{name_or_path}.yml")):
            if local.is_file():
                return local
    return shipped


@dataclass(frozen=True)
class _PlacementOnly:
    placement: Placement


def load_placement(scene: str | Path = "ent") -> Placement:
    """The ``placement:`` section of a scene (other sections are validated by the scene
    loader, not here)."""
    path = scene_path(scene)
    data = load_yaml(path)
    if not isinstance(data, dict) or "placement" not in data:
        raise ConfigError(str(path), "placement", "missing section")
    return from_dict(Placement, data["placement"], source=str(path), key="placement")
