"""Fixtures for the PyBullet (DIRECT) tests."""

from __future__ import annotations

import pytest

from i2snake.config.scene import Scene, load_scene


@pytest.fixture(scope="session")
def ent() -> Scene:
    return load_scene("ent")
