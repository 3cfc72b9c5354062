"""``i2snake calibrate … --backend real``: the real drivers, end to end.

With ``--emulate`` the drivers talk to emulators over their real transports (python-can
``virtual`` bus, OpenIGTLink and RDT on 127.0.0.1) that hold a hidden ground truth (a
simulated snake with play and gains behind the EPOS2 emulator, a hidden F/T bias, encoder
offsets and hard stops, a tracker → monitor transform); the procedures see only the drivers,
and the truth is read after the fit.  Without ``--emulate`` an absent device is a one-line
error naming it and its address.  Short sweeps keep this file to about half a minute.
"""

from __future__ import annotations

import json
import math
import uuid
from types import SimpleNamespace

import numpy as np
import pytest
import yaml
from click.testing import CliRunner

pytest.importorskip("canopen")
pytest.importorskip("pyigtl")

from i2snake.cli import calibrate_cmds, main
from i2snake.drivers import calibration_rig
from i2snake.drivers.ati import load_calibration as load_cal
from i2snake.drivers.emulated import emulated_serial
from i2snake.drivers.epos2 import codec as c

from i2snake.calibration.compensation import load_motor_compensation
from i2snake.calibration.errors import DeviceMismatch
from i2snake.calibration.files import load_calibration, load_for_devices
from i2snake.config.hardware import default_hardware_config
from i2snake.config.scene import load_scene
from i2snake.errors import ConfigError
from i2snake.model.snake import ACTUATED
from i2snake.runtime.emulated_session import JointSpaceMap

PREVIOUS = b"calibration: {version: 1}\n# previous file, must survive byte for byte\n"


def _run(*args: str):
    return CliRunner().invoke(main, list(args), catch_exceptions=False)


@pytest.fixture()
def rigs(monkeypatch):
    """Every rig the CLI builds (to inspect the drivers and emulators after a run)."""
    built = []
    original = calibrate_cmds._make_backends

    def spy(*a, **k):
        rig = original(*a, **k)
        built.append(rig)
        return rig

    monkeypatch.setattr(calibrate_cmds, "_make_backends", spy)
    return built


def test_tendons_recover_the_hidden_play_and_gain(tmp_path, rigs, monkeypatch):
    truth_reads = []
    original = calibration_rig.EmulatedSnakeTip.ground_truth

    def spy(self):  # when is the truth read: after the last set-point
        truth_reads.append(rigs[0].snake.stats.setpoints)
        return original(self)

    monkeypatch.setattr(calibration_rig.EmulatedSnakeTip, "ground_truth", spy)
    out = tmp_path / "calib.yaml"
    res = _run(
        "calibrate", "tendons", "--backend", "real", "--emulate", "--sweep", "short",
        "--json", "--out", str(out),
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    assert [d["name"] for d in doc["dofs"]] == list(ACTUATED)
    for d in doc["dofs"]:
        assert abs(d["backlash_rad"] - d["backlash_true_rad"]) <= 0.10 * d["backlash_true_rad"], d
        assert abs(d["gain"] - d["gain_true"]) <= 0.02 * d["gain_true"], d
    gains = [d["gain_true"] for d in doc["dofs"]]
    assert min(gains) >= 0.9 and max(gains) <= 0.98 and np.ptp(gains) > 0.02  # really hidden
    # the truth: the scene's play over (capstan radius × the drives' capstan ratio)
    sc = load_scene("ent")
    t = sc.load_platform().snake.tendons
    play = np.add(sc.transmission.ground_truth_backlash, sc.transmission.ground_truth_elongation)
    radius = [t.roll_pulley_radius] + [t.actuation_radius] * 6
    assert [d["backlash_true_rad"] for d in doc["dofs"]] == pytest.approx(play / radius, rel=1e-9)
    snake = rigs[0].snake
    # read once, after the sweep: the only frames after it are close()'s safe stop (a quick
    # stop and a disable per drive)
    assert truth_reads == [snake.stats.setpoints - 2 * 7] and truth_reads[0] > 500
    # the file carries the drives' serial numbers (0x1018:4), and teleop's check uses them
    calib = load_calibration(out)
    serials = [emulated_serial("snake", n) for n in range(1, 8)]
    assert calib.devices["snake"] == "EPOS2 " + " ".join(
        f"{n}:{s:08X}" for n, s in zip(range(1, 8), serials, strict=True)
    )
    assert load_for_devices(out, {"snake": snake.device_id}).tendons is not None
    # teleop's own loader, on a new connection to emulated drives: the same serials, accepted
    again = calibration_rig.make_real_rig("ent", "home", emulate=True)
    try:
        assert again.snake.device_id == snake.device_id
        comp = load_motor_compensation(out, SimpleNamespace(snake=again.snake), JointSpaceMap())
        assert callable(comp)
    finally:
        again.close()
    swapped = snake.device_id.replace(f"3:{serials[2]:08X}", "3:0BADF00D")
    with pytest.raises(DeviceMismatch, match="calibrate tendons"):
        load_for_devices(out, {"snake": swapped})


def _hardware_of(kind: str, tmp_path) -> tuple[str, ...]:
    """``--hardware FILE`` of the shipped file with ``force_sensor.kind: kind`` (none for
    the shipped netft)."""
    if kind == "netft":
        return ()
    from i2snake.resources import assets_dir

    text = (assets_dir() / "config" / "hardware.yaml").read_text()
    assert "  kind: netft" in text
    hw = tmp_path / f"hw_{kind}.yaml"
    hw.write_text(text.replace("  kind: netft", f"  kind: {kind}", 1))
    return ("--hardware", str(hw))


# daq: the paper's Mini40 on an NI USB-6009 (refused: "supports the Net F/T path only")
@pytest.mark.parametrize("kind", ["netft", "daq"])
def test_ft_bias_within_the_sensor_noise_with_the_cal_serial(tmp_path, rigs, kind):
    out = tmp_path / "calib.yaml"
    hw = _hardware_of(kind, tmp_path)
    res = _run(
        "calibrate", "ft", "--backend", "real", "--emulate", *hw, "--json", "--out", str(out)
    )
    assert res.exit_code == 0, res.output
    sensor = rigs[0].force_sensor
    assert type(sensor).__name__ == {"netft": "NetFtSensor", "daq": "DaqForceSensor"}[kind]
    doc = json.loads(res.stdout)
    err = np.abs(np.subtract(doc["bias"], doc["bias_true"]))
    noise = np.array(doc["noise_std"])
    assert np.all(noise > 0) and np.all(err < noise)
    assert max(np.abs(doc["bias_true"])) > 10 * max(noise)  # a bias far above the noise
    assert doc["gain_error"] is None and doc["axis_check"] == "skipped (sim only)"
    assert doc["cal"]["serial"] == "FT-SYNTH-0001" and doc["cal"]["rated"] == [80, 80, 240, 4, 4, 4]
    calib = load_calibration(out)
    assert calib.devices == {"force_sensor": "ATI FT-SYNTH-0001"}
    assert calib.ft.cal_file.endswith("ATI_synthetic_Mini40.cal")
    assert calib.ft.bias == pytest.approx(doc["bias"])


@pytest.mark.parametrize("kind", ["netft", "daq"])
def test_payload_through_fri_finds_the_hidden_mass_and_returns_the_arm(tmp_path, rigs, kind):
    """The wrist turned through FRI (a KUKA controller emulator) while the Net F/T emulator
    (or the NI DAQ's) reads a hidden payload's weight at the emulated arm's pose: mass,
    centre of mass and bias within a few standard uncertainties, and the arm back where it
    started."""
    from i2snake.config.placement import load_placement

    out = tmp_path / "calib.yaml"
    hw = _hardware_of(kind, tmp_path)
    res = _run(
        "calibrate", "payload", "--backend", "real", "--emulate", *hw, "--json", "--out", str(out)
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    assert (
        type(rigs[0].force_sensor).__name__
        == {"netft": "NetFtSensor", "daq": "DaqForceSensor"}[kind]
    )
    doc = json.loads(res.stdout)
    assert abs(doc["mass_kg"] - doc["mass_true_kg"]) < 5 * doc["mass_std_kg"], doc
    err = np.abs(np.subtract(doc["com_m"], doc["com_true_m"]))
    assert np.all(err < 5 * np.array(doc["com_std_m"])), (err, doc["com_std_m"])
    assert np.allclose(doc["bias"], doc["bias_true"], atol=0.01)
    calib = load_calibration(out)
    assert calib.devices == {"force_sensor": "ATI FT-SYNTH-0001"}
    assert calib.payload.poses == 7 and calib.payload.mass == pytest.approx(doc["mass_kg"])
    arm = rigs[0].extra["emulators"]["arm"]
    home = np.array(load_placement("ent").arm_home)
    moved = rigs[0].payload_config.poses  # it did turn the wrist
    assert max(abs(v) for p in moved for v in p) >= 1.0
    assert np.abs(arm.q - home).max() < 1e-3, arm.q - home


def test_a_hand_on_the_handle_mid_payload_is_refused_and_the_arm_returns(
    tmp_path, rigs, monkeypatch
):
    import threading
    import time

    from i2snake.drivers.ati.emulator import NetFtEmulator

    from i2snake.config.placement import load_placement

    touched = threading.Event()
    set_wrench = NetFtEmulator.set_wrench
    k = [0]

    def shaken(self, force, torque):  # a hand on the handle: 5 N back and forth
        if touched.is_set():
            k[0] += 1
            force = np.add(force, [5.0 * (-1) ** (k[0] // 5), 0.0, 0.0])
        set_wrench(self, force, torque)

    monkeypatch.setattr(NetFtEmulator, "set_wrench", shaken)
    threading.Timer(3.0, touched.set).start()  # the wrist is turning by then
    out = tmp_path / "c.yaml"
    out.write_bytes(PREVIOUS)
    t0 = time.monotonic()
    res = _run("calibrate", "payload", "--backend", "real", "--emulate", "--out", str(out))
    assert time.monotonic() - t0 > 3.0
    assert res.exit_code == 1, res.output
    lines = [ln for ln in res.output.splitlines() if ln.startswith("Error:")]
    assert len(lines) == 1 and "not at rest" in lines[0] and "pose " in lines[0], res.output
    assert out.read_bytes() == PREVIOUS
    arm = rigs[0].extra["emulators"]["arm"]
    assert np.abs(arm.q - np.array(load_placement("ent").arm_home)).max() < 1e-3


def test_master_registration_within_1mm_and_half_degree(tmp_path):
    res = _run(
        "calibrate", "master", "--backend", "real", "--emulate", "--json",
        "--out", str(tmp_path / "c.yaml"),
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    T, Tt = np.array(doc["T_monitor_tracker"]), np.array(doc["T_monitor_tracker_true"])
    cos = (np.trace(T[:3, :3] @ Tt[:3, :3].T) - 1) / 2
    assert math.degrees(math.acos(min(1.0, cos))) < 0.5
    p0 = np.linalg.inv(Tt)[:3, 3]
    assert np.linalg.norm(T[:3, :3] @ p0 + T[:3, 3]) < 1e-3
    assert not np.allclose(Tt, np.eye(4), atol=0.1)
    assert (
        load_calibration(tmp_path / "c.yaml")
        .devices["master"]
        .startswith("OpenIGTLink MasterToTracker@127.0.0.1:")
    )


def test_homing_finds_the_hidden_encoder_offsets(tmp_path, rigs):
    res = _run(
        "calibrate", "home", "--backend", "real", "--emulate", "--json",
        "--out", str(tmp_path / "c.yaml"),
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    axes = json.loads(res.stdout)["axes"]
    assert [a["name"] for a in axes] == list(ACTUATED)
    for a in axes:
        assert abs(a["offset_rad"] - a["offset_true_rad"]) < 1e-3
    assert max(abs(a["offset_true_rad"]) for a in axes) > 0.01
    # every drive was pressed into its stop (its current came from the drive's TxPDO)
    emu = rigs[0].extra["emulators"]["snake"]
    stops = [emu.drive(n).motor.hard_stops[0] for n in range(1, 8)]
    assert all(s > -1e9 for s in stops)  # homing_method -4: the lower stop
    assert all(emu.state(n) is c.State402.SWITCH_ON_DISABLED for n in range(1, 8))


def test_sigterm_mid_homing_stops_the_drives_as_ctrl_c_does(tmp_path, rigs):
    """SIGTERM (a service manager, `kill`) while the drives move: it killed the process with
    them enabled and turning.  Now it is Ctrl-C: the return, the safe stop and the close run,
    one line says so, and the file is not written."""
    import os
    import signal
    import threading
    import time

    def kill_when_moving():
        end = time.monotonic() + 30
        while time.monotonic() < end:
            if rigs and "snake" in rigs[0].extra.get("emulators", {}):
                emu = rigs[0].extra["emulators"]["snake"]
                if all(emu.state(n) is c.State402.OPERATION_ENABLED for n in range(1, 8)):
                    time.sleep(0.5)  # searching the stops
                    os.kill(os.getpid(), signal.SIGTERM)
                    return
            time.sleep(0.01)

    out = tmp_path / "c.yaml"
    before = signal.getsignal(signal.SIGTERM)
    threading.Thread(target=kill_when_moving, daemon=True).start()
    res = CliRunner().invoke(
        main, ["calibrate", "home", "--backend", "real", "--emulate", "--out", str(out)]
    )
    assert res.exit_code == 1, res.output
    assert "stopped by SIGTERM: the devices were brought back and closed" in res.output
    assert "Traceback" not in res.output and not out.exists()
    emu = rigs[0].extra["emulators"]["snake"]
    assert all(emu.state(n) is c.State402.SWITCH_ON_DISABLED for n in range(1, 8))
    assert signal.getsignal(signal.SIGTERM) is before  # the runner's handler again


def test_sigterm_during_the_arms_return_lets_it_get_back_then_stops(tmp_path, rigs, monkeypatch):
    """A first SIGTERM while `calibrate payload` brings the wrist back from its last pose (the
    procedure had finished): it raised in the middle of the return and left the arm turned,
    and the stop line said the devices were brought back.  The return now runs to its end."""
    import os
    import signal

    from i2snake.backends import returning
    from i2snake.calibration import procedures
    from i2snake.config.placement import load_placement

    real_ramp = procedures._ramp
    sent = []

    def ramp(*a, **k):
        if returning.shielded() and not sent:  # the return has begun
            sent.append(True)
            os.kill(os.getpid(), signal.SIGTERM)
        return real_ramp(*a, **k)

    monkeypatch.setattr(procedures, "_ramp", ramp)
    # two poses, the last with the wrist turned 1.2 rad: the return is what is under test
    monkeypatch.setattr(
        calibration_rig,
        "PayloadConfig",
        lambda **kw: procedures.PayloadConfig(poses=((0.0, 0.0, 0.0), (0.0, 0.4, 1.2)), **kw),
    )
    out = tmp_path / "c.yaml"
    res = CliRunner().invoke(
        main, ["calibrate", "payload", "--backend", "real", "--emulate", "--out", str(out)]
    )
    assert sent and res.exit_code == 1, res.output
    assert "stopped by SIGTERM: the devices were brought back and closed" in res.output
    assert "Traceback" not in res.output and not out.exists()
    arm = rigs[0].extra["emulators"]["arm"]
    home = np.array(load_placement("ent").arm_home)
    assert np.abs(arm.q - home).max() < 1e-3, arm.q - home


def test_sigterm_during_the_close_is_ignored_and_the_close_runs(tmp_path, monkeypatch, capfd):
    """The procedure done and saved, a first SIGTERM as the devices close: it raised in the
    close, which never ran, and the line said they were closed."""
    import os
    import signal

    original = calibrate_cmds._make_backends
    rigs = []

    def make(*a, **k):
        rig = original(*a, **k)
        close = rig.close

        def signalled_close():
            os.kill(os.getpid(), signal.SIGTERM)
            close()

        rig.close = signalled_close
        rigs.append(rig)
        return rig

    monkeypatch.setattr(calibrate_cmds, "_make_backends", make)
    out = tmp_path / "c.yaml"
    res = CliRunner().invoke(
        main, ["calibrate", "ft", "--backend", "real", "--emulate", "--json", "--out", str(out)]
    )
    assert res.exit_code == 0, res.output
    assert "SIGTERM ignored: stopping safely" in capfd.readouterr().err  # (to the descriptor)
    assert rigs[0].force_sensor.closed and load_calibration(out).ft is not None


# --- the ATI .cal file ----------------------------------------------------------------------

ATI_NOTE = """<!-- NOTE: To parse this file for your own software, use the "UserAxis" elements     -->
<!-- to construct the calibration matrix.  The "Axis" elements contain a scaled and  -->
<!-- transformed version of the matrix used for ATI's internal purposes only.  When  -->
<!-- you send your sensor back for recalibration, or replace your sensor with a new  -->
<!-- one, you will receive a new calibration file with a different matrix.  Make     -->
<!-- sure any custom software you write stays up to date with the latest version of  -->
<!-- the calibration matrix.                                                         -->"""


def _row(v) -> str:
    return " " + "".join(f"{x:10.5f}" for x in v) + " "


def _realistic_cal(path, rng, dz_mm: float = 4.5):
    """A synthetic calibration laid out as ATI writes them (CalFileVersion 1.1: the note,
    tab-indented elements, space-padded values, torque in N-mm, distances in mm, a tool
    offset Dz folded into the UserAxis rows), with random numbers (not a real sensor's)."""
    axis = rng.normal(0.0, 20.0, (6, 6))
    scale = np.array([8.2, 8.2, 6.9, 0.83, 0.83, 0.57])
    working = axis / scale[:, None]  # volts → N, N-mm
    disp = np.eye(6)  # ATI's DispMatrix (ftconfig.c): torque about the tool point
    disp[3, 1], disp[4, 0] = dz_mm, -dz_mm
    user = disp @ working
    names = ["Fx", "Fy", "Fz", "Tx", "Ty", "Tz"]
    maxes = [36, 36, 36, 500, 500, 500]
    lines = ['<?xml version="1.0" encoding="utf-8"?>', ATI_NOTE]
    lines.append(
        '<FTSensor  Serial="FT99001" BodyStyle="Nano43" Family="DAQ" NumGages="6" '
        'CalFileVersion="1.1">'
    )
    lines.append(
        '\t<Calibration  PartNumber="SI-36-0.5" CalDate="12/14/2025" ForceUnits="N" '
        'TorqueUnits="N-mm" DistUnits="mm" OutputMode="Ground Referenced Differential" '
        'OutputRange="20" HWTempComp="True" GainMultiplier="1" CableLossDetection="False" '
        'OutputBipolar="True">'
    )
    for n, v, m, s in zip(names, axis, maxes, scale, strict=True):
        lines.append(f'\t\t<Axis Name="{n}" values="{_row(v)}" max="{m}" scale="{s!r}"/>')
    lines.append(f'\t\t<BasicTransform Dx="0" Dy="0" Dz="{dz_mm}" Rx="0" Ry="0" Rz="0"/>')
    for n, v, m in zip(names, user, maxes, strict=True):
        lines.append(f'\t\t<UserAxis Name="{n}" values="{_row(v)}" max="{m}"/>')
    lines += ["\t</Calibration>", "</FTSensor>", ""]
    path.write_text("\r\n".join(lines), encoding="utf-8")  # ATI's files have CRLF
    return axis, scale


def test_realistic_cal_parses_to_si_with_the_tool_offset(tmp_path):
    p = tmp_path / "FT99001.cal"
    axis, scale = _realistic_cal(p, np.random.default_rng(7))
    cal = load_cal(p)
    assert (cal.serial, cal.body_style, cal.part_number, cal.gauges) == (
        "FT99001",
        "Nano43",
        "SI-36-0.5",
        6,
    )
    np.testing.assert_allclose(cal.max, [36, 36, 36, 0.5, 0.5, 0.5])  # 500 N-mm = 0.5 N·m
    # independently: ATI's C library builds the matrix from the Axis rows / scale and the
    # BasicTransform (displacement Dz in mm), here converted to SI by hand
    rng = np.random.default_rng(8)
    for _ in range(5):
        v = rng.uniform(-5, 5, 6)
        f_n = (axis[:3] / scale[:3, None]) @ v
        t_nmm = (axis[3:] / scale[3:, None]) @ v
        t_nmm = t_nmm - np.cross([0.0, 0.0, 4.5], f_n)  # about the tool point d: T − d × F
        force, torque = cal.convert(v)
        np.testing.assert_allclose(force, f_n, rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(torque, t_nmm * 1e-3, rtol=1e-5, atol=1e-8)


def test_cal_file_through_the_cli_is_the_force_sensor_id(tmp_path):
    p = tmp_path / "FT99001.cal"
    _realistic_cal(p, np.random.default_rng(7))
    out = tmp_path / "c.yaml"
    res = _run(
        "calibrate", "ft", "--backend", "real", "--emulate", "--cal", str(p), "--json",
        "--out", str(out),
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    assert doc["cal"]["serial"] == "FT99001" and doc["cal"]["rated"][3] == pytest.approx(0.5)
    assert load_calibration(out).devices == {"force_sensor": "ATI FT99001"}


@pytest.mark.parametrize(
    ("damage", "says"),
    [
        (lambda s: s[: len(s) // 2], "invalid XML"),
        (lambda s: s.replace('<UserAxis Name="Tz"', '<UserAxis Name="Tq"'), "missing the Tz row"),
    ],
)
def test_malformed_cal_is_one_line_and_keeps_the_file(tmp_path, damage, says):
    good = tmp_path / "good.cal"
    _realistic_cal(good, np.random.default_rng(7))
    bad = tmp_path / "bad.cal"
    bad.write_text(damage(good.read_text(encoding="utf-8")), encoding="utf-8")
    with pytest.raises(ConfigError, match=says):
        load_cal(bad)
    out = tmp_path / "c.yaml"
    out.write_bytes(PREVIOUS)
    res = _run(
        "calibrate", "ft", "--backend", "real", "--emulate", "--cal", str(bad), "--out", str(out)
    )
    assert res.exit_code == 1
    assert "Traceback" not in res.output
    lines = res.output.strip().splitlines()
    assert len(lines) == 1 and str(bad) in lines[0] and says in lines[0]
    assert out.read_bytes() == PREVIOUS


# --- devices that do not answer ------------------------------------------------------------


def _hardware_nowhere(tmp_path):
    """hardware.yaml with every device at an address where nothing answers (loopback only)."""
    d = yaml.safe_load(default_hardware_config().read_text())
    d["can_buses"]["snake"] = {"interface": "virtual", "channel": f"nobody-{uuid.uuid4().hex}"}
    d["force_sensor"]["netft"].update(host="127.0.0.1", port=9, bind_host="127.0.0.1")
    d["master"].update(host="127.0.0.1", port=9)
    p = tmp_path / "hardware.yaml"
    p.write_text(yaml.safe_dump(d))
    return p, d


@pytest.mark.parametrize(
    ("command", "names"),
    [
        ("home", ["snake drives", "CAN virtual:nobody-"]),
        ("ft", ["F/T sensor", "127.0.0.1:9"]),
        ("master", ["master (MasterToTracker)", "127.0.0.1:9"]),
        ("payload", ["F/T sensor", "127.0.0.1:9"]),
    ],
)
def test_absent_device_is_one_line_naming_it_and_keeps_the_file(tmp_path, command, names):
    hw, _ = _hardware_nowhere(tmp_path)
    out = tmp_path / "c.yaml"
    out.write_bytes(PREVIOUS)
    res = _run("calibrate", command, "--backend", "real", "--hardware", str(hw), "--out", str(out))
    assert res.exit_code == 1
    assert "Traceback" not in res.output
    lines = res.output.strip().splitlines()
    assert len(lines) == 1, res.output
    assert all(n in lines[0] for n in names), lines[0]
    assert out.read_bytes() == PREVIOUS


@pytest.mark.parametrize("failing", ["tip", "drive"])
def test_device_silent_mid_sweep_stops_the_motors_and_keeps_the_file(
    tmp_path, rigs, monkeypatch, failing
):
    original = calibrate_cmds._make_backends

    def with_fault(*a, **k):
        rig = original(*a, **k)
        rigs.append(rig)
        ticks = [0]
        advance = rig.advance

        def advance_then_fail():
            advance()
            ticks[0] += 1
            if ticks[0] == 150:  # in the first DOF's sweep
                emus = rig.extra["emulators"]
                if failing == "tip":
                    emus["tip"].paused = True  # the tip sensor stops streaming
                else:
                    emus["snake"].stop_heartbeat(3)  # drive 3 falls silent

        rig.advance = advance_then_fail
        return rig

    monkeypatch.setattr(calibrate_cmds, "_make_backends", with_fault)
    out = tmp_path / "c.yaml"
    out.write_bytes(PREVIOUS)
    res = _run(
        "calibrate", "tendons", "--backend", "real", "--emulate", "--sweep", "short",
        "--out", str(out),
    )  # fmt: skip
    assert res.exit_code == 1
    assert "Traceback" not in res.output
    err = [ln for ln in res.output.splitlines() if ln.startswith("Error:")]
    assert len(err) == 1
    if failing == "tip":
        port = rigs[-1].extra["emulators"]["tip"].port
        assert f"tip sensor TipToSnakeBase@127.0.0.1:{port}" in err[0] and "old" in err[0]
    else:
        assert "node 3 (proximal_B)" in err[0] and "heartbeat" in err[0]
    emu = rigs[-1].extra["emulators"]["snake"]
    for n in range(1, 8):  # every drive got the safe stop: quick stop / disable voltage
        assert emu.state(n) is c.State402.SWITCH_ON_DISABLED, n
        assert emu.drive(n).controlword in (c.CW_DISABLE_VOLTAGE, c.CW_QUICK_STOP), n
    assert out.read_bytes() == PREVIOUS
