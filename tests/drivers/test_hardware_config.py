"""The typed hardware YAML."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from i2snake.config.hardware import hardware_from_dict, load_hardware
from i2snake.config.schema import to_dict
from i2snake.errors import ConfigError


def test_shipped_example_loads_with_one_bus_per_subsystem():
    hw = load_hardware()
    assert len(hw.snake.axes) == 7 and [len(g.axes) for g in hw.instruments.values()] == [6, 6]
    assert hw.snake.bus != next(iter(hw.instruments.values())).bus
    roll = hw.snake.axes[0]
    assert roll.counts_per_rad == pytest.approx(4 * 512 * 24 * 2.0 / (2 * math.pi))


@pytest.mark.parametrize(
    ("edit", "key"),
    [
        (lambda d: d["snake"]["axes"][1].update(node_id=1), "snake.axes"),
        (lambda d: d["snake"].update(bus="nope"), "snake.bus"),
        (
            lambda d: d["instruments"]["instrument_left"]["axes"][0].update(node_id=8),
            "instruments.instrument_right",
        ),
        (lambda d: d["snake"].update(heartbeat_timeout=0.012), "snake.heartbeat_timeout"),
        (lambda d: d["snake"]["axes"][0].update(sign=2), "snake.axes[0].sign"),
        (lambda d: d["snake"].update(homing_method=7), "snake.homing_method"),
        (lambda d: d["arm"].update(version=3), "arm.version"),
        (lambda d: d["arm"].update(controller_port=70000), "arm.controller_port"),
        (lambda d: d["snake"].update(master_id=3), "snake.master_id"),
        (lambda d: d["snake"]["axes"][0].update(node_id=128), "snake.axes[0].node_id"),
        (lambda d: d.update(extra=1), "extra"),
    ],
)
def test_bad_values_name_the_key(edit, key):
    d = to_dict(load_hardware())
    edit(d)
    with pytest.raises(ConfigError) as e:
        hardware_from_dict(d, "hw.yaml")
    assert f"hw.yaml: {key}" in str(e.value)


@pytest.mark.parametrize(
    ("edit", "words"),
    [
        (lambda d: d["snake"]["axes"].pop(), "snake.axes: expected 7 axes"),
        (lambda d: d["pedals"]["keys"].update({"global": "KEY_NOPE"}), "pedals.keys.global"),
    ],
)
def test_a_wrong_snake_or_pedal_key_names_the_file_when_it_loads(tmp_path, edit, words):
    """They were caught only when the drivers opened, as 'hardware: …' and '<pedals>: …'."""
    import yaml

    from i2snake.config.hardware import default_hardware_config

    d = yaml.safe_load(default_hardware_config().read_text())
    edit(d)
    p = tmp_path / "hw.yaml"
    p.write_text(yaml.safe_dump(d))
    with pytest.raises(ConfigError) as err:
        load_hardware(p)
    assert str(err.value).startswith(f"{p}: ") and words in str(err.value), str(err.value)


def test_the_controllers_port_follows_the_clients_unless_set():
    """Sunrise sends from the remote's port unless setPortOnController says otherwise: a file
    that moves ``port`` alone (30201) must not drop every datagram as foreign."""
    d = to_dict(load_hardware())
    assert d["arm"]["controller_port"] is None
    d["arm"]["port"] = 30201
    assert hardware_from_dict(d, "hw.yaml").arm.controller_source_port == 30201
    d["arm"]["controller_port"] = 30300
    assert hardware_from_dict(d, "hw.yaml").arm.controller_source_port == 30300
    d["arm"]["controller_port"] = 0  # any port of the controller's host
    assert hardware_from_dict(d, "hw.yaml").arm.controller_source_port == 0


def test_a_cal_file_is_relative_to_the_hardware_file_not_the_working_folder(tmp_path, monkeypatch):
    # `calibration: FT1234.cal` beside lab/hw.yaml was looked for in the working folder
    import yaml

    d = to_dict(load_hardware())
    d["force_sensor"]["netft"]["calibration"] = "FT1234.cal"
    d["force_sensor"]["daq"]["calibration"] = "/abs/FT9.cal"
    (tmp_path / "lab").mkdir()
    (tmp_path / "lab" / "hw.yaml").write_text(yaml.safe_dump(d))
    (tmp_path / "elsewhere").mkdir()
    monkeypatch.chdir(tmp_path / "elsewhere")
    hw = load_hardware("../lab/hw.yaml")
    assert hw.force_sensor.netft.calibration == str(Path("../lab") / "FT1234.cal")
    assert Path(hw.force_sensor.netft.calibration).resolve() == tmp_path / "lab" / "FT1234.cal"
    assert hw.force_sensor.daq.calibration == "/abs/FT9.cal"  # an absolute path as it is
    assert load_hardware().force_sensor.netft.calibration == ""  # none stays none
