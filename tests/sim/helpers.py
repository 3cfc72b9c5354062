"""Helpers shared by the PyBullet tests."""

from __future__ import annotations

import dataclasses

from i2snake.config.scene import Scene
from i2snake.sim.run import drive_motors

__all__ = ["drive_motors", "ideal"]


def ideal(scene: Scene, *, phantom: bool = True, backlash: tuple[float, ...] = (0.0,) * 7) -> Scene:
    """The scene with an ideal transmission (no play, no stretch) except ``backlash``."""
    tr = dataclasses.replace(
        scene.transmission,
        ground_truth_backlash=backlash,
        ground_truth_elongation=(0.0,) * 7,
        ground_truth_compliance=(0.0,) * 7,
    )
    return dataclasses.replace(
        scene, transmission=tr, phantom=dataclasses.replace(scene.phantom, enabled=phantom)
    )
