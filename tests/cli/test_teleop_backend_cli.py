"""``--backend sim|real``, ``--emulate`` and ``--hardware`` of ``teleop`` and ``simulate``."""

from __future__ import annotations

import pytest
from click.testing import CliRunner
from i2snake.cli import main


@pytest.mark.parametrize("command", ["teleop", "simulate"])
def test_help_lists_the_backend_options(command):
    r = CliRunner().invoke(main, [command, "--help"])
    assert r.exit_code == 0
    for opt in ("--backend", "--emulate", "--hardware"):
        assert opt in r.output


def test_real_backend_has_no_gui_and_names_a_missing_hardware_file(tmp_path):
    r = CliRunner().invoke(main, ["teleop", "--backend", "real", "--emulate", "--gui"])
    assert r.exit_code != 0
    assert [ln for ln in r.output.splitlines() if ln.strip()] == [
        "Error: --backend real --emulate runs headless (no --gui)"
    ]
    missing = tmp_path / "nope.yaml"
    r = CliRunner().invoke(
        main,
        [
            "simulate",
            "global_positioning",
            "--backend",
            "real",
            "--emulate",
            "--hardware",
            str(missing),
        ],
    )
    assert r.exit_code != 0
    lines = [ln for ln in r.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and "nope.yaml" in lines[0], r.output


@pytest.mark.parametrize(
    "args",
    [
        ["simulate", "nullspace_elbow", "--emulate"],
        ["simulate", "nullspace_elbow", "--hardware", "hw.yaml"],
        ["teleop", "--headless", "--duration", "0.1", "--emulate"],
        ["teleop", "--headless", "--duration", "0.1", "--hardware", "hw.yaml"],
    ],
)
def test_real_driver_options_without_the_real_backend_are_refused(args, monkeypatch):
    """They were ignored: the run was the simulator's, as if they had not been given."""
    from i2snake.runtime import session

    def must_not_run(*a, **k):
        raise AssertionError("ran in the simulator with a real-driver option")

    monkeypatch.setattr(session, "run_scenario", must_not_run)
    r = CliRunner().invoke(main, args)
    assert r.exit_code == 1 and "goes with --backend real" in r.output, r.output


def test_teleop_calibration_option(tmp_path):
    assert "--calibration" in CliRunner().invoke(main, ["teleop", "--help"]).output
    calib = tmp_path / "c.yaml"
    calib.write_text("calibration: {version: 1}\n")
    r = CliRunner().invoke(main, ["teleop", "--gui", "--calibration", str(calib)])
    assert r.exit_code == 1
    lines = [ln for ln in r.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and "--calibration is not used with --gui" in lines[0]
    # a file made on another snake is refused in one line before anything runs
    calib.write_text(
        "calibration:\n  version: 1\n  devices: {snake: other-snake}\n  homing:\n"
        "    date: '2026-12-13T10:00:00Z'\n    offsets: {roll: 0.0}\n"
    )
    r = CliRunner().invoke(main, ["teleop", "--headless", "--calibration", str(calib)])
    assert r.exit_code == 1
    lines = [ln for ln in r.output.splitlines() if ln.strip()]
    assert "calibrated on snake 'other-snake'" in lines[-1] and "Traceback" not in r.output


def test_emulated_real_backend_runs_its_loop_without_a_device_fault():
    """The real drivers against the emulators, as a user starts them, run to the end."""
    import json

    r = CliRunner().invoke(
        main,
        ["teleop", "--backend", "real", "--emulate", "--headless", "--duration", "1", "--json"],
    )
    assert r.exit_code == 0, r.output
    summary = json.loads(r.output[r.output.index("{") : r.output.rindex("}") + 1])
    assert summary["fault"] == ""
    assert summary["duration_s"] == pytest.approx(1.0)
    assert summary["gc_collections"] >= 0 and summary["gc_pause_max_s"] < 1.0


@pytest.mark.parametrize(
    ("calibration", "words"),
    [
        ("calibration: [unclosed\n", "c.yaml"),
        ("calibration: {version: 1, homing: {offsets: 3}}\n", "homing"),
    ],
)
def test_a_robot_run_refused_for_its_files_never_said_it_was_connecting(
    tmp_path, monkeypatch, calibration, words
):
    """'connecting; then the F/T sensor is tared…' came before the calibration was read."""
    from i2snake.drivers import connect

    from i2snake.resources import assets_dir

    def must_not_connect(*a, **k):
        raise AssertionError("connected with a file that is refused")

    monkeypatch.setattr(connect, "connect_platform", must_not_connect)
    calib = tmp_path / "c.yaml"
    calib.write_text(calibration)
    r = CliRunner().invoke(
        main,
        [
            "teleop",
            "--backend",
            "real",
            "--hardware",
            str(assets_dir() / "config" / "hardware.yaml"),
            "--calibration",
            str(calib),
            "--duration",
            "1",
        ],
    )
    lines = [ln for ln in r.output.splitlines() if ln.strip()]
    assert r.exit_code == 1 and len(lines) == 1, r.output
    assert lines[0].startswith("Error: ") and words in lines[0], r.output


def test_teleop_target_drives_an_instrument_headless_and_is_refused_with_the_gui():
    import json

    r = CliRunner().invoke(
        main, ["teleop", "--headless", "--target", "instrument_right", "--duration", "3", "--json"]
    )
    assert r.exit_code == 0, r.output
    out = json.loads(r.stdout)
    assert out["events"][0]["text"] == "master drives instrument_right", out["events"][:3]
    assert out["tip_tracking_samples"] > 50 and out["fault"] == ""
    r = CliRunner().invoke(main, ["teleop", "--gui", "--target", "instrument_left"])
    lines = [ln for ln in r.output.splitlines() if ln.strip()]
    assert r.exit_code == 1 and len(lines) == 1 and "the T key switches" in lines[0]
