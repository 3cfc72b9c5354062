"""The PyBullet simulator: the only package (besides tests) that imports PyBullet.

Public API: :class:`~i2snake.sim.world.World` (build from a scene, step, ground truth,
contacts, rendering) and its :meth:`~i2snake.sim.world.World.backends` (the sim devices).
"""

from i2snake.sim.world import Contact, World

__all__ = ["Contact", "World"]
