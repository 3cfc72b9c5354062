"""Bad scenes fail with one line naming the file and the key or path."""

from __future__ import annotations

from pathlib import Path

import numpy as np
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


@pytest.mark.parametrize(
    ("rate", "ok"), [(240.0, False), (1e6, False), (20001.0, False), (1000.0, True), (2e4, True)]
)
def test_physics_rate_outside_1_to_20_khz_is_refused(tmp_path, rate, ok):
    """1e6 Hz loaded and then ran a thousand physics steps per iiwa period."""
    d = _ent()
    d["physics"]["rate"] = rate
    p = _write(tmp_path, d)
    if ok:
        assert load_scene(p).physics.rate == rate
        return
    with pytest.raises(ConfigError) as e:
        load_scene(p)
    assert _one_line(e.value) == (
        f"{p}: physics.rate: expected 1000 to 20000 Hz (from the iiwa link's 1 kHz to one 50 µs "
        f"admittance step per tick), got {rate:g} Hz"
    )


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


def test_duplicate_keys_are_refused_not_overridden(tmp_path):
    text = (scenes_dir() / "ent.yaml").read_text() + "\nseed: 3\n"
    p = _write(tmp_path, text)
    assert text.count("\nseed:") == 2  # ent.yaml has one
    with pytest.raises(ConfigError) as exc:
        load_scene(p)
    assert "key 'seed' appears twice" in _one_line(exc.value)


@pytest.mark.parametrize(
    ("path", "value", "words"),
    [
        (("phantom", "ring_spacing"), 1e-6, "phantom.ring_spacing: expected a number >= 0.0005"),
        (("camera", "overview", "width"), 1000000, "camera.overview.width: expected a number <="),
    ],
)
def test_values_that_would_hang_the_build_are_refused(tmp_path, path, value, words):
    data = _ent()
    node = data
    for k in path[:-1]:
        node = node[k]
    node[path[-1]] = value
    with pytest.raises(ConfigError) as exc:
        load_scene(_write(tmp_path, data))
    assert words in _one_line(exc.value)


@pytest.mark.parametrize(
    ("text", "words"),
    [
        ("v 0 0 0\ngarbage\n", "no faces (f lines): not a surface mesh"),
        # PyBullet loaded these two without a word, as a phantom with holes or none at all
        ("v 1 2\nv 0 0 0\nv 1 0 0\nf 1 2 3\n", "line 1: a vertex is x y z, got 'v 1 2'"),
        ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 99\n", "line 4: face vertex 99 names no vertex"),
        ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2\n", "line 4: a face needs 3 vertices"),
        ("v 0 0 nan\n", "line 1: a vertex is x y z"),
        (b"\x00\xa9\xff", "not UTF-8 text (byte 1): not an OBJ file?"),
    ],
)
def test_a_phantom_mesh_that_is_not_a_whole_surface_is_one_line(tmp_path, text, words):
    from i2snake.errors import InvalidInput
    from i2snake.sim import World

    obj = tmp_path / "bad.obj"
    if isinstance(text, bytes):
        obj.write_bytes(text)
    else:
        obj.write_text(text)
    data = _ent()
    data["phantom"]["mesh"] = str(obj)
    with pytest.raises(InvalidInput) as exc:
        World(_write(tmp_path, data))
    msg = _one_line(exc.value)
    assert "phantom.mesh" in msg and str(obj) in msg and words in msg, msg


def test_a_whole_user_mesh_loads_with_faces_that_name_texture_and_normal_indices(tmp_path):
    from i2snake.sim import World

    obj = tmp_path / "tube.obj"
    obj.write_text(
        "# a tetrahedron\nv 0 0 0\nv 0.1 0 0\nv 0 0.1 0\nv 0 0 0.1\nvn 0 0 1\nvt 0 0\n"
        "f 1/1/1 3/1/1 2/1/1\nf 1//1 2//1 4//1\nf -4 -1 -2\nf 2 3 4\n"
    )
    data = _ent()
    data["phantom"]["mesh"] = str(obj)
    w = World(_write(tmp_path, data))
    try:
        assert w.phantom_body >= 0
    finally:
        w.close()


def test_gui_without_a_display_is_refused_before_pybullet_exits_the_process(monkeypatch):
    import sys

    from i2snake.errors import InvalidInput
    from i2snake.sim import World, world

    monkeypatch.setattr(sys, "platform", "linux")  # the X display check (other systems: none)
    monkeypatch.delenv("DISPLAY", raising=False)
    assert not world.display_available()
    monkeypatch.setenv("DISPLAY", ":987")  # no such server
    assert not world.display_available()
    with pytest.raises(InvalidInput, match="--gui needs a display"):
        World("ent", gui=True)


def test_an_arm_home_that_does_not_hold_the_snake_where_the_placement_says_is_refused(tmp_path):
    """An edited insertion_home (or rcm) left the world starting at the old arm_home: the
    error gives the arm_home that fits, and with it the world starts where it should."""
    import re

    import numpy as np

    from i2snake.errors import InvalidInput
    from i2snake.sim import World

    data = _ent()
    data["placement"]["insertion_home"] = -0.25
    with pytest.raises(InvalidInput) as exc:
        World(_write(tmp_path, data))
    msg = _one_line(exc.value)
    assert "placement.arm_home puts the snake base 220.00 mm and 0.00° from" in msg
    data["placement"]["arm_home"] = [float(v) for v in re.findall(r"-?\d\.\d+", msg.split("[")[1])]
    with World(_write(tmp_path, data)) as w:  # PyBullet's own link frame
        base = w.link_frame("snake_base").position
    rcm = np.array(data["placement"]["rcm"]["point"])
    normal = np.array(data["placement"]["rcm"]["normal"])
    np.testing.assert_allclose(base, rcm - 0.25 * normal, atol=1e-6)
    data["placement"]["arm_home"][0] = 5.0
    with pytest.raises(InvalidInput, match=r"arm_home: joint 'lbr_iiwa_joint_1' = 5 is outside"):
        World(_write(tmp_path, data))


def test_a_phantom_the_home_pose_cuts_into_is_warned_about(tmp_path, caplog):
    from i2snake.sim import World

    with caplog.at_level("WARNING", logger="i2snake.sim.world"), World("ent"):
        pass
    assert "cuts" not in caplog.text  # the shipped scene starts clear
    data = _ent()
    data["phantom"]["oesophagus_curvature"] = 10.0  # within its range; the snake is straight
    with caplog.at_level("WARNING", logger="i2snake.sim.world"), World(_write(tmp_path, data)):
        pass
    assert "at its home pose the robot cuts" in caplog.text and "into the phantom" in caplog.text


@pytest.mark.parametrize(("compliance", "refused"), [(1.5e-5, False), (5e-5, True)])
def test_a_tendon_compliance_the_simulator_cannot_hold_is_refused(tmp_path, compliance, refused):
    """Stiffer tendons than about 1.7e-5 m/N per pair start; softer ones would make a snake
    that does not come to rest, and are one line naming the key and the limit."""
    from i2snake.sim import World

    d = _ent()
    d["transmission"]["ground_truth_compliance"] = [0.0] + [compliance] * 6
    d["phantom"]["enabled"] = False
    p = _write(tmp_path, d)
    if not refused:
        with World(load_scene(p)) as w:
            tip = w.link_frame("snake_tip").position
            w.run(0.2)
            assert np.linalg.norm(w.link_frame("snake_tip").position - tip) < 1e-6
        return
    with pytest.raises(ConfigError) as e:
        World(load_scene(p))
    msg = _one_line(e.value)
    assert msg.startswith(f"{p}: transmission.ground_truth_compliance: at most 1.7e-05 m/N")
    assert "got up to 5e-05" in msg and "gain 24.1" in msg


def test_a_bare_scene_name_is_shipped_else_name_yaml_in_the_working_folder(tmp_path, monkeypatch):
    from i2snake.config.placement import scene_path

    monkeypatch.chdir(tmp_path)
    sc = yaml.safe_load((scenes_dir() / "ent.yaml").read_text())
    sc["seed"] = 1234
    (tmp_path / "mine.yaml").write_text(yaml.safe_dump(sc))
    (tmp_path / "ent.yaml").write_text(yaml.safe_dump(sc))  # a shipped name still wins
    assert scene_path("mine") == Path("mine.yaml") and load_scene("mine").seed == 1234
    assert scene_path("ent") == scenes_dir() / "ent.yaml" and load_scene("ent").seed != 1234
    (tmp_path / "box").mkdir()  # a folder sharing a name is not a scene
    with pytest.raises(NameNotFound, match=r"unknown scene 'box'.*box\.yaml in the working"):
        load_scene("box")
