"""The platform YAML: the paper's numbers by default, and one-line errors for bad files."""

from __future__ import annotations

import math
import re
from pathlib import Path

import pytest
import yaml

from i2snake.config.platform import load_platform
from i2snake.errors import ConfigError
from i2snake.resources import default_platform_config


def test_defaults_hold_the_papers_numbers(platform):
    s = platform.snake
    assert s.vertebrae == 13 and s.rolling_joints == 12
    assert s.outer_diameter == pytest.approx(0.016)
    assert s.straight_length == pytest.approx(0.366, abs=1e-3)
    assert len(s.channels) == 4 and all(c.diameter == pytest.approx(0.004) for c in s.channels)
    assert (s.camera.width, s.camera.height) == (640, 480)
    assert platform.instrument.count == 2 and platform.instrument.hinges == 5
    assert platform.instrument.diameter == pytest.approx(0.0038)
    deg = [math.degrees(hi) for _, hi in platform.arm.joint_limits]
    assert deg == pytest.approx([170, 120, 170, 120, 170, 120, 175])
    vel = [math.degrees(v) for v in platform.arm.velocity_limits]
    assert vel == pytest.approx([85, 85, 100, 75, 130, 135, 135])
    # the sections together must be able to bend >= 180 degrees in one plane
    assert 3 * s.section_limits[1] >= math.pi


def _write(tmp_path: Path, mutate) -> Path:
    data = yaml.safe_load(default_platform_config().read_text())
    mutate(data)
    p = tmp_path / "platform.yaml"
    p.write_text(yaml.safe_dump(data))
    return p


@pytest.mark.parametrize(
    ("mutate", "key", "words"),
    [
        (lambda d: d["snake"].update(colour="red"), "snake.colour", "unknown key"),
        (
            lambda d: d["snake"].update(rolling_radius="five"),
            "snake.rolling_radius",
            "expected a number",
        ),
        (lambda d: d["snake"].update(vertebra_pitch=-0.028), "snake.vertebra_pitch", "> 0"),
        (
            lambda d: d["snake"].update(section_limits=[1.2, 0.5]),
            "snake.section_limits",
            "lower < upper",
        ),
        (
            lambda d: d["arm"]["joint_limits"].__setitem__(2, [1.0, -1.0]),
            "arm.joint_limits[2]",
            "lower < upper",
        ),
        (
            lambda d: d["snake"]["tendons"].update(capstan_radius=0),
            "snake.tendons.capstan_radius",
            "> 0",
        ),
        (
            lambda d: d["instrument"].pop("hinge_spacing"),
            "instrument.hinge_spacing",
            "missing required key",
        ),
        (
            lambda d: d["snake"]["channels"][1].update(use="laser"),
            "snake.channels[1].use",
            "one of",
        ),
        (lambda d: d["snake"].update(vertebrae=True), "snake.vertebrae", "expected an integer"),
        (lambda d: d["arm"].update(velocity_limits=[1.0] * 6), "arm.velocity_limits", "7 values"),
        # these built a platform the simulator then failed on, deep inside (or cut silently)
        (lambda d: d["instrument"].update(hinges=8), "instrument.hinges", "only 5 hinges"),
        (lambda d: d["instrument"].update(count=3), "instrument.count", "at most 2"),
        (lambda d: d["snake"].update(vertebra_pitch=1e6), "snake.vertebra_pitch", "<= 0.1 m"),
        # millimetres for metres: taken as a 16 m body
        (lambda d: d["snake"].update(outer_diameter=16), "snake.outer_diameter", "<= 0.1 m"),
        (lambda d: d["instrument"].update(diameter=3.8), "instrument.diameter", "<= 0.02 m"),
        (lambda d: d["arm"].update(collision_torque=[30] * 6), "arm.collision_torque", "7 values"),
        (
            lambda d: d["arm"].update(collision_torque=[30] * 6 + [0]),
            "arm.collision_torque[6]",
            "> 0",
        ),
    ],
)
def test_bad_values_give_one_line_errors_naming_file_and_key(tmp_path, mutate, key, words):
    path = _write(tmp_path, mutate)
    with pytest.raises(ConfigError) as err:
        load_platform(path)
    msg = str(err.value)
    assert "\n" not in msg
    assert msg.startswith(f"{path}: {key}: "), msg
    assert words in msg


def test_malformed_yaml_names_the_line(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text("snake:\n  vertebrae: [13\n")
    with pytest.raises(ConfigError) as err:
        load_platform(p)
    assert str(err.value).startswith(f"{p}: invalid YAML at line")


def test_missing_file(tmp_path):
    with pytest.raises(ConfigError, match="file not found"):
        load_platform(tmp_path / "nope.yaml")


def test_a_valid_edit_is_taken(tmp_path):
    path = _write(tmp_path, lambda d: d["snake"].update(tip_length=0.030))
    assert load_platform(path).snake.straight_length == pytest.approx(0.374)
    off = _write(tmp_path, lambda d: d["arm"].update(collision_torque=None))
    assert load_platform(off).arm.collision_torque is None


@pytest.mark.parametrize(
    ("content", "words"),
    [
        (b"\xff\xfe\x00garbage\x80", "not UTF-8 text"),
        (("a: " + "[" * 3000 + "]" * 3000).encode(), "nested too deeply"),
        (b"snake:\n  vertebrae: " + b"1" * 401 + b"\n", "too large"),
    ],
)
def test_binary_deep_or_huge_files_give_one_line_errors(tmp_path, content, words):
    p = tmp_path / "bad.yaml"
    p.write_bytes(content)
    with pytest.raises(ConfigError) as err:
        load_platform(p)
    msg = str(err.value)
    assert "\n" not in msg and msg.startswith(f"{p}: ") and words in msg


def test_yaml_merge_keys_still_load_and_may_be_overridden(tmp_path):
    from i2snake.config.schema import load_yaml

    p = tmp_path / "m.yaml"
    p.write_text("base: &b {x: 1, z: 0}\na: {<<: *b, x: 3, y: 2}\n")
    assert load_yaml(p)["a"] == {"x": 3, "y": 2, "z": 0}


def test_scenarios_of_earlier_versions_still_load():
    """Recordings carry their scenario: one written with rates.ft (documentation only for a
    while, the F/T block's bound now) must still replay."""
    from i2snake.config.schema import from_dict
    from i2snake.teleop.config import Scenario

    sc = from_dict(
        Scenario,
        {"name": "old", "master": "m.csv", "duration": 1.0, "teleop": {"rates": {"ft": 8000.0}}},
        source="old recording",
    )
    assert sc.teleop.rates.ft == 8000.0


def test_numbers_with_an_exponent_and_no_dot_are_numbers(tmp_path):
    """PyYAML (YAML 1.1) reads 1e-4 as a string; a researcher's 1e-4 is a number."""
    from i2snake.config.schema import load_yaml

    p = tmp_path / "n.yaml"
    p.write_text("a: 1e-4\nb: -2E+3\nc: 1.5e3\nd: .5e2\ne: 12\nf: '1e3'\ng: 1e\nh: 1_000\n")
    assert load_yaml(p) == {
        "a": 1e-4, "b": -2000.0, "c": 1500.0, "d": 50.0, "e": 12, "f": "1e3", "g": "1e", "h": 1000
    }  # fmt: skip
    assert isinstance(load_yaml(p)["e"], int)
    assert yaml.safe_load("a: 1e-4") == {"a": "1e-4"}  # PyYAML's own loader left as it is


def test_the_arm_urdf_is_found_beside_the_platform_file_not_in_the_working_folder(
    tmp_path, monkeypatch
):
    import shutil

    from i2snake.resources import iiwa_urdf

    lab = tmp_path / "lab"
    lab.mkdir()
    shutil.copy(iiwa_urdf(), lab / "my_iiwa.urdf")
    d = yaml.safe_load(default_platform_config().read_text())
    d["arm"]["urdf"] = "my_iiwa.urdf"
    (lab / "platform.yaml").write_text(yaml.safe_dump(d))
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    p = load_platform(lab / "platform.yaml")
    assert p.arm.urdf_path == lab / "my_iiwa.urdf"
    (elsewhere / "my_iiwa.urdf").write_text("not this one")
    assert load_platform(lab / "platform.yaml").arm.urdf_path == lab / "my_iiwa.urdf"
    (lab / "my_iiwa.urdf").unlink()
    with pytest.raises(ConfigError, match=r"arm\.urdf: file not found"):
        load_platform(lab / "platform.yaml")


def test_a_key_beside_the_root_key_is_refused_not_dropped(tmp_path):
    """A section indented one level too little sat beside ``scenario:`` and was ignored."""
    from i2snake.teleop.config import load_scenario

    (tmp_path / "m.csv").write_text("t,x,y,z,qx,qy,qz,qw,grip,pedal\n0,0,0,0,0,0,0,1,0,none\n")
    p = tmp_path / "s.yaml"
    p.write_text(
        "scenario:\n  name: t\n  master: m.csv\n  duration: 1.0\ncriteria:\n  rcm_error_max: 1.0e-3\n"
    )
    with pytest.raises(
        ConfigError, match="criteria: unknown top-level key; the file holds 'scenario' only"
    ):
        load_scenario(p)


@pytest.mark.parametrize(
    ("duration", "rates", "words"),
    [
        ("1e-9", "", "got 1e-09 s"),  # 0 ticks, and every criterion passed
        ("0.005", "", "got 0.005 s"),  # 5 ticks: the master read once
        ("0.01", "", None),
        ("0.02", "\n  teleop: {rates: {master: 25}}", "(0.04 s at teleop.rates.master = 25 Hz)"),
    ],
)
def test_a_scenario_shorter_than_one_master_period_is_refused(tmp_path, duration, rates, words):
    from i2snake.teleop.config import load_scenario

    (tmp_path / "m.csv").write_text("t,x,y,z,qx,qy,qz,qw,grip,pedal\n0,0,0,0,0,0,0,1,0,none\n")
    p = tmp_path / "s.yaml"
    p.write_text(f"scenario:\n  name: t\n  master: m.csv\n  duration: {duration}{rates}\n")
    if words is None:
        assert load_scenario(p).duration == float(duration)
        return
    with pytest.raises(ConfigError) as e:
        load_scenario(p)
    msg = str(e.value)
    assert msg.startswith(f"{p}: scenario.duration: expected at least one master period (")
    assert words in msg


def test_a_text_file_given_as_a_configuration_is_named_by_its_start(tmp_path):
    """A file of plain text (a wrong path: /etc/passwd, a CSV) is one YAML string: the error
    quoted every byte of it, a 1220-character line."""
    from i2snake.config.hardware import load_hardware

    p = tmp_path / "notes.yaml"
    p.write_text("this is not a hardware file but a long note about one " * 20)
    with pytest.raises(ConfigError) as err:
        load_hardware(p)
    msg = str(err.value)
    assert re.search(r"expected a mapping, got a string of 10\d\d characters, 'this is not a", msg)
    assert len(msg) < 200 + len(str(p)), msg
    # a short one is still quoted whole
    p.write_text("hello\n")
    with pytest.raises(ConfigError, match="got the string 'hello'"):
        load_hardware(p)
