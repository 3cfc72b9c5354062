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


@pytest.fixture
def payload_scene(tmp_path):
    """``payload_scene(mass, com)``: the path of the ent scene on a platform whose
    ``mount.payload`` (what hangs on the F/T sensor) is ``mass`` [kg] at ``com`` [m]."""
    import yaml

    from i2snake.resources import default_platform_config, scenes_dir

    def make(mass: float, com=(0.0, 0.0, 0.0)):
        p = yaml.safe_load(default_platform_config().read_text())
        p["mount"]["payload"] = {"mass": float(mass), "com": [float(c) for c in com]}
        (tmp_path / "payload_platform.yaml").write_text(yaml.safe_dump(p))
        sc = yaml.safe_load((scenes_dir() / "ent.yaml").read_text())
        sc["platform"] = str(tmp_path / "payload_platform.yaml")
        path = tmp_path / "payload_scene.yaml"
        path.write_text(yaml.safe_dump(sc))
        return path

    return make
