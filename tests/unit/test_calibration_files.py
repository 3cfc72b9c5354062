"""The calibration file: round trip, schema errors, atomic writes, merge, device check."""

from __future__ import annotations

import dataclasses
import os

import numpy as np
import pytest
import yaml

from i2snake.calibration import files
from i2snake.calibration.errors import DeviceMismatch
from i2snake.calibration.files import (
    Calibration,
    DofEntry,
    FTSection,
    HomingSection,
    MasterSection,
    TendonSection,
)
from i2snake.errors import ConfigError


def _full():
    return Calibration(
        date="2026-12-13T09:00:00Z",
        devices={"snake": "snake-7", "force_sensor": "FT12288", "master": "trakstar-1"},
        tendons=TendonSection(
            date="2026-12-13T09:00:00Z",
            dofs=[DofEntry(name="roll", backlash_rad=0.04, gain=0.97, gain_std=1e-4)],
        ),
        ft=FTSection(date="d", bias=(1.0, 2.0, 3.0, 0.1, 0.2, 0.3)),
        master=MasterSection(
            date="d",
            T_monitor_tracker=((0, -1, 0, 0.1), (1, 0, 0, 0.2), (0, 0, 1, 0.3), (0, 0, 0, 1)),
            rms_m=4e-4,
        ),
        homing=HomingSection(date="d", offsets={"roll": 0.01}),
    )


def test_round_trip(tmp_path):
    p = files.save_calibration(tmp_path / "c.yaml", _full())
    back = files.load_calibration(p)
    assert back == _full()
    np.testing.assert_allclose(back.master.T[:3, 3], [0.1, 0.2, 0.3])
    assert back.tendons.dof("roll").gain == 0.97
    assert not list(tmp_path.glob(".*tmp"))  # no temp file left behind


@pytest.mark.parametrize(
    ("text", "key"),
    [
        ("calibration: {version: 1, colour: red}", "calibration.colour: unknown key"),
        (
            "calibration: {devices: {}, homing: {date: d, offsets: {roll: 0.1}}}",
            "calibration.devices: expected the id of the snake",
        ),
        (
            "calibration: {devices: {snake: s}, tendons: {date: d, dofs: "
            "[{name: roll, backlash_rad: -0.1, gain: 1.0}]}}",
            "calibration.tendons.dofs[0].backlash_rad: expected a number >= 0",
        ),
    ],
)
def test_schema_errors_name_the_key(tmp_path, text, key):
    p = tmp_path / "bad.yaml"
    p.write_text(text)
    with pytest.raises(ConfigError, match=key.replace("[", r"\[").replace("]", r"\]")):
        files.load_calibration(p)


def test_a_failed_write_leaves_the_previous_file_byte_identical(tmp_path, monkeypatch):
    p = files.save_calibration(tmp_path / "c.yaml", _full())
    before = p.read_bytes()

    def boom(*a, **k):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", boom)
    upd = Calibration(devices={"snake": "snake-7"}, homing=HomingSection(date="x", offsets={}))
    with pytest.raises(OSError):
        files.update_calibration(p, upd)
    assert p.read_bytes() == before
    assert not list(tmp_path.glob(".*tmp"))


def test_merge_replaces_only_the_new_section_and_drops_stale_ones(tmp_path):
    p = files.save_calibration(tmp_path / "c.yaml", _full())
    new_ft = FTSection(date="later", bias=(0.0,) * 6)
    merged = files.update_calibration(
        p, Calibration(date="later", devices={"force_sensor": "FT12288"}, ft=new_ft)
    )
    assert merged.ft == new_ft and merged.tendons == _full().tendons
    # a different snake: the old snake sections no longer apply
    merged = files.update_calibration(
        p,
        Calibration(
            devices={"snake": "snake-8"}, homing=HomingSection(date="x", offsets={"roll": 0.0})
        ),
    )
    assert merged.tendons is None and merged.homing.offsets == {"roll": 0.0}
    assert files.load_calibration(p) == merged


def test_device_mismatch_is_refused_in_one_line():
    c = _full()
    files.check_devices(c, {"snake": "snake-7", "force_sensor": "FT12288"})  # fine
    with pytest.raises(DeviceMismatch) as exc:
        files.check_devices(c, {"snake": "snake-7", "force_sensor": "FT99999"}, "c.yaml")
    msg = str(exc.value)
    assert "\n" not in msg
    assert "c.yaml: 'ft' was calibrated on force_sensor 'FT12288'" in msg
    assert "'FT99999'" in msg and "i2snake calibrate ft" in msg


def test_only_the_sections_a_caller_takes_are_checked_against_its_devices(tmp_path):
    # teleoperation on the robot tares the F/T sensor itself: an `ft` section made on another
    # sensor refused the file's tendons with it
    c = _full()
    other = {"snake": "snake-7", "force_sensor": "FT99999", "master": "trakstar-1"}
    files.check_devices(c, other, "c.yaml", ("tendons", "master"))  # fine
    with pytest.raises(DeviceMismatch, match="'ft' was calibrated on force_sensor"):
        files.check_devices(c, other, "c.yaml", ("tendons", "ft"))
    p = files.save_calibration(tmp_path / "c.yaml", c)
    assert files.load_for_devices(p, other, ("tendons",)).tendons is not None
    with pytest.raises(DeviceMismatch):
        files.load_for_devices(p, other)  # (all of them, by default)
    # and the sim-made sections are named as such
    sim = dataclasses.replace(c, devices={**c.devices, "force_sensor": "sim F/T sensor"})
    assert files.made_in_the_simulator(sim) == [("ft", "sim F/T sensor")]
    assert files.made_in_the_simulator(c) == []


def test_teleop_loads_a_matching_file_and_builds_the_compensator(tmp_path):
    from i2snake.calibration.deadband import DeadbandCompensator

    p = files.save_calibration(tmp_path / "c.yaml", _full())
    calib = files.load_for_devices(p, {"snake": "snake-7", "master": "trakstar-1"})
    comp = DeadbandCompensator.from_tendons(calib.tendons, ["roll"])
    u = comp.step(np.array([0.1]), 0.01)  # first call: zero velocity, so no band offset
    assert u[0] == pytest.approx(0.1 / 0.97)
    u = comp.step(np.array([0.2]), 0.01)  # 10 rad/s ≫ v0: the full half band ahead
    assert u[0] == pytest.approx(0.2 / 0.97 + 0.02, abs=1e-9)
    with pytest.raises(DeviceMismatch, match=r"c\.yaml: 'master' was calibrated on master"):
        files.load_for_devices(p, {"master": "trakstar-2"})


def test_the_shipped_example_file_loads():
    from i2snake.resources import assets_dir

    calib = files.load_calibration(assets_dir() / "config" / "calibration.example.yaml")
    assert calib.sections() == ["tendons", "ft", "master", "homing"]
    assert len(calib.tendons.dofs) == 7


@pytest.mark.parametrize(
    ("field", "value", "words"),
    [
        ("backlash_rad", 2.4, "expected a number <= 0.5 rad"),  # a value in degrees
        ("gain", 1e-6, "expected a number >= 0.2"),
        ("gain", 50.0, "expected a number <= 5"),
        ("offset_rad", 100.0, "expected a number <= 0.5 rad"),
        ("offset_rad", -0.6, "expected a number >= -0.5 rad"),
    ],
)
def test_implausible_tendon_values_are_refused_naming_the_key(tmp_path, field, value, words):
    """Values the fit itself would refuse: teleop would saturate the motors with them."""
    entry = {"name": "roll", "backlash_rad": 0.04, "gain": 0.97, field: value}
    doc = {"calibration": {"devices": {"snake": "s"}, "tendons": {"date": "d", "dofs": [entry]}}}
    p = tmp_path / "bad.yaml"
    p.write_text(yaml.safe_dump(doc))
    with pytest.raises(ConfigError) as exc:
        files.load_calibration(p)
    assert f"calibration.tendons.dofs[0].{field}: {words}" in str(exc.value)


def test_saving_keeps_the_files_mode_and_a_new_file_follows_the_umask(tmp_path):
    p = files.save_calibration(tmp_path / "c.yaml", _full())
    old = os.umask(0o022)
    try:
        q = files.save_calibration(tmp_path / "new.yaml", _full())
    finally:
        os.umask(old)
    assert q.stat().st_mode & 0o777 == 0o644  # not mkstemp's 0600
    os.chmod(p, 0o640)
    files.update_calibration(p, Calibration(devices={"snake": "snake-7"}, homing=_full().homing))
    assert p.stat().st_mode & 0o777 == 0o640


def test_a_live_master_takes_the_registration_and_the_motion_scale_of_the_master_section(tmp_path):
    import dataclasses

    from i2snake.runtime.session import _with_registration
    from i2snake.teleop.config import TeleopSettings

    calib = dataclasses.replace(_full(), master=dataclasses.replace(_full().master, scale=0.1))
    p = files.save_calibration(tmp_path / "c.yaml", calib)
    s = _with_registration(TeleopSettings(), p, {"master": "trakstar-1"}, take_scale=True)
    assert s.scale == 0.1 and TeleopSettings().scale != 0.1  # a live master: the stored scale
    np.testing.assert_array_equal(s.R_monitor_tracker, calib.master.T[:3, :3])
    scripted = TeleopSettings(scale=0.5)  # a scenario's own scale is part of the scenario
    assert _with_registration(scripted, p, {"master": "trakstar-1"}).scale == 0.5
