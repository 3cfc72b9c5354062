"""Shared fixtures: the default platform and its models (built once per session)."""

from __future__ import annotations

import pytest

from i2snake.config.platform import Platform, load_platform
from i2snake.model.snake import SnakeModel


@pytest.fixture(scope="session")
def platform() -> Platform:
    return load_platform()


@pytest.fixture(scope="session")
def snake(platform: Platform) -> SnakeModel:
    return SnakeModel(platform.snake)
