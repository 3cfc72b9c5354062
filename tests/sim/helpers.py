"""Helpers shared by the PyBullet tests."""

from __future__ import annotations

import dataclasses

import numpy as np

from i2snake.config.scene import Scene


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


def drive_motors(world, target: np.ndarray) -> None:
    """Command the snake motors to ``target`` [rad] through the backend, at its command rate
    and within its velocity limit, then let the joints settle."""
    snake = world.backends().snake
    per = round(snake.command_period * world.rate)
    phi = snake.read().position.copy()
    step = snake.velocity_limit * snake.command_period * 0.99
    while np.any(phi != target):
        phi = phi + np.clip(target - phi, -step, step)
        snake.command(phi)
        world.step(per)
    world.step(300)
