"""Bad scenes fail with one line naming the file and the key or path."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from i2snake.config.scene import load_scene
from i2snake.errors import ConfigError, NameNotFound
from i2snake.resources import scenes_dir


def _ent() -> dict:
    return yaml.safe_load((scenes_dir() / "ent.yaml").read_text())


def _write(tmp_path: Path, data: dict | str) -> Path:
    p = tmp_path / "bad.yaml"
    p.write_text(data if isinstance(data, str) else yaml.safe_dump(data))
    return p


def _one_line(exc: Exception) -> str:
    msg = str(exc)
    assert "\n" not in msg
    return msg


def test_malformed_yaml(tmp_path):
    p = _write(tmp_path, "kind: simulator\nphantom: [1, 2\n")
    with pytest.raises(ConfigError) as e:
        load_scene(p)
    msg = _one_line(e.value)
    assert str(p) in msg and "invalid YAML" in msg


def test_unknown_key(tmp_path):
    d = _ent()
    d["phantom"]["lumen_colour"] = "pink"
    p = _write(tmp_path, d)
    with pytest.raises(ConfigError) as e:
        load_scene(p)
    msg = _one_line(e.value)
    assert str(p) in msg and "phantom.lumen_colour" in msg and "unknown key" in msg


def test_out_of_range_value(tmp_path):
    d = _ent()
    d["physics"]["rate"] = 240.0
    p = _write(tmp_path, d)
    with pytest.raises(ConfigError) as e:
        load_scene(p)
    assert "physics.rate" in _one_line(e.value)


def test_missing_mesh(tmp_path):
    d = _ent()
    d["phantom"]["mesh"] = "no_such_phantom.obj"
    p = _write(tmp_path, d)
    with pytest.raises(ConfigError) as e:
        load_scene(p)
    msg = _one_line(e.value)
    assert str(p) in msg and "phantom.mesh" in msg and str(tmp_path / "no_such_phantom.obj") in msg


@pytest.mark.sim
def test_missing_arm_mesh(tmp_path, monkeypatch):
    import shutil

    from i2snake.errors import ConfigError as CE
    from i2snake.sim import World

    assets = tmp_path / "assets"
    shutil.copytree(_assets(), assets)
    (assets / "iiwa14" / "meshes" / "link_3.obj").unlink()
    monkeypatch.setenv("I2SNAKE_ASSETS", str(assets))
    with pytest.raises(CE) as e:
        World("ent")
    msg = _one_line(e.value)
    assert "link_3.obj" in msg and "model.urdf" in msg


def _assets() -> Path:
    from i2snake.resources import assets_dir

    return assets_dir()


def test_not_a_simulator_scene(tmp_path):
    p = _write(tmp_path, {"kind": "scenario", "steps": []})
    with pytest.raises(ConfigError) as e:
        load_scene(p)
    assert "kind" in _one_line(e.value)


def test_unknown_scene_name():
    with pytest.raises(NameNotFound) as e:
        load_scene("no_such_scene")
    assert "ent" in str(e.value)
