"""The PyBullet simulator: the only package (besides tests) that imports PyBullet.

Public API: :class:`~i2snake.sim.world.World` (build from a scene, step, ground truth,
contacts, rendering) and its :meth:`~i2snake.sim.world.World.backends` (the sim devices).
The pure helpers (:mod:`~i2snake.sim.phantom`, :mod:`~i2snake.sim.transmission`,
:mod:`~i2snake.sim.png`) import without PyBullet; ``World`` is imported on first use.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from i2snake.sim.world import Contact, World

__all__ = ["Contact", "World"]


def __getattr__(name: str) -> Any:
    if name in __all__:
        from i2snake.sim import world

        return getattr(world, name)
    raise AttributeError(f"module 'i2snake.sim' has no attribute {name!r}")
