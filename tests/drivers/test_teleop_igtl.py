"""``i2snake teleop --master igtl://…``: the EM master over OpenIGTLink drives the simulated
snake (emulated PLUS Server on 127.0.0.1); an unreachable server is a one-line error."""

from __future__ import annotations

import socket
import threading
import time

import numpy as np
import pytest
from click.testing import CliRunner
from i2snake.cli import main

pytest.importorskip("pyigtl")  # the [hw] extra; the test extra installs it


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_unreachable_server_is_a_one_line_error():
    res = CliRunner().invoke(
        main,
        [
            "teleop",
            "--headless",
            "--master",
            f"igtl://127.0.0.1:{_free_port()}",
            "--duration",
            "0.5",
        ],
    )
    assert res.exit_code == 1
    assert "cannot connect to OpenIGTLink 127.0.0.1" in res.output and "refused" in res.output
    assert "Traceback" not in res.output


def test_igtl_master_moves_the_tip(monkeypatch):
    from i2snake.drivers.igtl.emulator import IgtlMasterEmulator

    import i2snake.runtime.session as session

    emu = IgtlMasterEmulator(rate=100.0)
    stop, started = threading.Event(), threading.Event()
    live = session.run_live_master
    # the hand's clock starts at the runtime's first tick (building the world takes a
    # machine-dependent while, during which a moving hand would be clutched in already moved)
    monkeypatch.setattr(
        session,
        "run_live_master",
        lambda *a, **kw: live(*a, **kw, progress=lambda t: started.set()),
    )

    def hand() -> None:  # 20 mm towards the monitor over 1 s, after 0.5 s held still
        started.wait(10.0)
        t0 = time.monotonic()
        while not stop.is_set():
            t = time.monotonic() - t0
            T = np.eye(4)
            T[2, 3] = 0.02 * min(max(t - 0.5, 0.0), 1.0)
            emu.set_pose(T)
            time.sleep(0.005)

    th = threading.Thread(target=hand, daemon=True)
    th.start()
    try:
        res = CliRunner().invoke(
            main,
            [
                "teleop",
                "--headless",
                "--master",
                f"igtl://127.0.0.1:{emu.port}",
                "--duration",
                "2.5",
                "--json",
            ],
        )
    finally:
        stop.set()
        th.join()
        emu.close()
    assert res.exit_code == 0, res.output
    import json

    doc = json.loads(res.stdout[res.stdout.index("{") :])
    assert doc["mode_seconds"]["teleop"] > 2.0
    assert doc["arm_travel_m"] == pytest.approx(
        0.3 * 0.02, abs=2e-3
    )  # scale 0.3: 6 mm of insertion


def test_a_live_master_drives_the_target_it_is_given():
    """--target with a live PLUS master: the instrument, from the first tick."""
    import json

    from i2snake.drivers.igtl.emulator import IgtlMasterEmulator

    emu = IgtlMasterEmulator(rate=100.0)
    try:
        res = CliRunner().invoke(
            main,
            [
                "teleop", "--headless", "--master", f"igtl://127.0.0.1:{emu.port}",
                "--target", "instrument_left", "--duration", "0.5", "--json",
            ],
        )  # fmt: skip
    finally:
        emu.close()
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout[res.stdout.index("{") :])
    assert doc["events"][0]["text"] == "master drives instrument_left", doc["events"][:3]
    assert doc["arm_travel_m"] < 1e-6  # the arm and snake hold


# -- the master registration from calibration ------------------------------------------------
R_MONITOR_TRACKER = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # 90° about z


def _registration_file(path, master_id: str):
    from i2snake.calibration.files import Calibration, MasterSection, save_calibration

    T = np.eye(4)
    T[:3, :3] = R_MONITOR_TRACKER
    T[:3, 3] = (0.1, -0.2, 0.3)  # the translation cancels in the clutched mapping
    sec = MasterSection(date="2026-12-13T10:00:00Z", T_monitor_tracker=tuple(map(tuple, T)))
    save_calibration(path, Calibration(devices={"master": master_id}, master=sec))
    return path


def _rotated_tracker_run(tmp_path, registered: bool):
    """Hand 20 mm along monitor-right, seen by a tracker turned by R_MONITOR_TRACKER; returns
    the tip's displacement in the camera frame at the pedal press."""
    import dataclasses

    from i2snake.drivers.igtl.emulator import IgtlMasterEmulator
    from i2snake.drivers.igtl.master import IgtlMaster
    from sim.helpers import ideal

    from i2snake.config.hardware import load_hardware
    from i2snake.config.placement import load_placement
    from i2snake.config.platform import load_platform
    from i2snake.config.scene import load_scene
    from i2snake.model.snake import SnakeModel
    from i2snake.recording.mcap_log import read_recording
    from i2snake.runtime.session import run_live_master

    emu = IgtlMasterEmulator(rate=100.0)
    stop, started = threading.Event(), threading.Event()

    def hand() -> None:
        started.wait(10.0)  # the runtime's first tick: the hand starts still, then moves
        t0 = time.monotonic()
        while not stop.is_set():
            d_monitor = np.array([0.02 * min(max(time.monotonic() - t0 - 0.4, 0.0), 1.0), 0, 0])
            T = np.eye(4)
            T[:3, 3] = R_MONITOR_TRACKER.T @ d_monitor  # what the turned tracker measures
            emu.set_pose(T)
            time.sleep(0.005)

    th = threading.Thread(target=hand, daemon=True)
    th.start()
    rec = tmp_path / f"r{registered}.mcap"
    try:
        cfg = dataclasses.replace(load_hardware().master, port=emu.port)
        master = IgtlMaster("OpenIGTLink master", cfg, connect_timeout=2.0)
        # the registration made on this master (its id names the stream it was made on)
        calibration = (
            _registration_file(tmp_path / "calib.yaml", master.device_id) if registered else None
        )
        run_live_master(
            ideal(load_scene("ent"), phantom=False),  # no tendon play: the tip follows
            master,
            1.9,
            record=rec,
            calibration=calibration,
            progress=lambda t: started.set(),
        )
    finally:
        stop.set()
        th.join()
        emu.close()
    tip = read_recording(rec).topic("/tip")
    # from 0.35 s (settled under gravity, the hand still) to the end
    p0, p1 = np.array(tip[35].data["actual_m"]), np.array(tip[-1].data["actual_m"])
    T_base = load_placement("ent").rcm.frame()
    T_base[:3, 3] += -0.33 * T_base[:3, 2]
    R_cam = (T_base @ SnakeModel(load_platform().snake).frame_pose(np.zeros(7), "camera"))[:3, :3]
    return R_cam.T @ (p1 - p0)


def test_master_registration_turns_hand_right_into_image_right(tmp_path):
    d_reg = _rotated_tracker_run(tmp_path, True)
    d_raw = _rotated_tracker_run(tmp_path, False)
    # with the registration: to the image's right (camera +x), up to the 6 mm of scale 0.3
    # (paced to the wall clock, the run may end before the tip has quite caught up)
    assert 3e-3 < d_reg[0] < 6.5e-3
    assert abs(d_reg[1]) < 0.1 * d_reg[0] and abs(d_reg[2]) < 0.1 * d_reg[0]
    # without it the turned tracker's axes are taken for the monitor's: up the image instead
    assert -6.5e-3 < d_raw[1] < -3e-3
    assert abs(d_raw[0]) < 0.1 * abs(d_raw[1])


def test_registration_of_another_master_is_refused(tmp_path):
    from i2snake.drivers.igtl.emulator import IgtlMasterEmulator

    calib = _registration_file(tmp_path / "calib.yaml", "trakstar-2")
    emu = IgtlMasterEmulator(rate=100.0)
    try:
        res = CliRunner().invoke(
            main,
            [
                "teleop",
                "--headless",
                "--master",
                f"igtl://127.0.0.1:{emu.port}",
                "--duration",
                "0.5",
                "--calibration",
                str(calib),
            ],
        )
    finally:
        emu.close()
    assert res.exit_code == 1
    last = res.output.strip().splitlines()[-1]  # (the emulator's thread may log its hang-up)
    assert "'master' was calibrated on master 'trakstar-2'" in last
    assert "i2snake calibrate master" in last and "i2snake/runtime" not in res.output
