"""``i2snake teleop --backend real --hardware FILE``: the robot path, against emulators started
on their own at the addresses a hardware file names (virtual CAN channel, 127.0.0.1 ports).

Unlike ``--emulate``, nothing here replaces an address: the drivers reach exactly what the
file says, as they would reach the robot.  The only stand-in is the pedal device (no
``/dev/uinput`` here): its event queue is passed where the evdev device would be opened.
"""

from __future__ import annotations

import logging
import os
import socket
import threading
import time
import uuid
from pathlib import Path

import numpy as np
import pytest
import yaml
from click.testing import CliRunner

from i2snake.config.hardware import default_hardware_config, load_hardware
from i2snake.config.placement import load_placement
from i2snake.config.platform import load_platform
from i2snake.runtime.session import start_configuration

PAYLOAD = (1.2, (0.004, -0.003, 0.07))  # [kg, m] what hangs on the sensor, when the test says
MARGIN = 4.0  # the timing margin of the emulated path: every device and driver in one process
FT_OFFSET = (0.8, -0.5, 1.6, 0.012, -0.02, 0.007)  # [N, N·m] what an untared sensor reads


def _free_udp_port() -> int:
    """A free UDP port for the FRI driver, below the kernel's ephemeral range.  The devices'
    emulators and the other drivers bind ephemeral ports (port 0) after it is picked, and
    one picked from that range and released can be given to one of them: "cannot bind
    127.0.0.1:42272: Address already in use" failed a run here."""
    import random

    try:
        ephemeral = Path("/proc/sys/net/ipv4/ip_local_port_range").read_text()
        first = int(ephemeral.split()[0])
    except (OSError, ValueError, IndexError):
        first = 32768  # (Linux's default; elsewhere the range is the kernel's)
    lo = max(1024, first - 12000)
    for _ in range(200):
        port = random.randrange(lo, first)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                continue
            return port
    raise AssertionError(f"no free UDP port in {lo}–{first - 1}")


class Robot:
    """Emulators of every device, listening where ``hardware.yaml`` says the robot is."""

    def __init__(self, tmp_path, hand=None, payload=None, instruments=False) -> None:
        from i2snake.drivers.ati.emulator_process import NetFtEmulatorProcess
        from i2snake.drivers.emulated import (
            MOTOR_SPEED_MARGIN,
            emulated_serial,
            joint_limits,
        )
        from i2snake.drivers.epos2 import Epos2Emulator, MotorModel
        from i2snake.drivers.fri import FriControllerEmulator, controller_socket
        from i2snake.drivers.igtl import IgtlMasterEmulator
        from i2snake.drivers.pedals import QueueEventSource

        self.closers = []
        platform = load_platform()
        d = yaml.safe_load(default_hardware_config().read_text())
        channel = f"robot-{uuid.uuid4().hex}"
        d["can_buses"]["snake"] = {"interface": "virtual", "channel": channel}
        for k in ("heartbeat_timeout", "master_timeout"):
            d["snake"][k] *= MARGIN
        port = _free_udp_port()
        ctl = controller_socket()  # the controller's port: the driver takes no other
        self.closers.append(ctl.close)
        d["arm"].update(
            controller_host="127.0.0.1",
            controller_port=ctl.getsockname()[1],
            port=port,
            bind_host="127.0.0.1",
            send_period=0.002,
            max_age=d["arm"]["max_age"] * MARGIN,
        )
        hw0 = load_hardware(default_hardware_config())
        g = hw0.snake
        _, _, v = joint_limits(platform, "snake", g)
        motors = {a.node_id: MotorModel(max_speed=MOTOR_SPEED_MARGIN * vm * a.counts_per_rad)
                  for a, vm in zip(g.axes, v, strict=True)}  # fmt: skip
        self.can = Epos2Emulator(
            channel,
            sorted(motors),
            motors=motors,
            serials={n: emulated_serial("snake", n) for n in motors},
        )
        self.closers.append(self.can.close)
        self.instrument_can = None
        if instruments:  # the instruments' drives on a bus of their own, as in the file
            ichannel = f"robot-instruments-{uuid.uuid4().hex}"
            d["can_buses"]["instruments"] = {"interface": "virtual", "channel": ichannel}
            imotors = {}
            for name, gi in hw0.instruments.items():
                for k in ("heartbeat_timeout", "master_timeout"):
                    d["instruments"][name][k] = getattr(gi, k) * MARGIN
                _, _, vi = joint_limits(platform, name, gi)
                for a, vm in zip(gi.axes, vi, strict=True):
                    imotors[a.node_id] = MotorModel(
                        max_speed=MOTOR_SPEED_MARGIN * vm * a.counts_per_rad
                    )
            self.instrument_can = Epos2Emulator(
                ichannel,
                sorted(imotors),
                motors=imotors,
                serials={n: emulated_serial("instruments", n) for n in imotors},
            )
            self.closers.append(self.instrument_can.close)
        placement = load_placement("ent")
        self.q_arm0 = start_configuration(platform, placement, -0.33, np.zeros(7))
        self.arm = FriControllerEmulator(
            ("127.0.0.1", port),
            self.q_arm0,
            np.array(platform.arm.velocity_limits),
            version=hw0.arm.version,
            send_period=0.002,
            latency_slack=round(20 * MARGIN),
            window=round(200 * MARGIN),
            sock=ctl,
        )
        self.closers.append(self.arm.close)
        nf = hw0.force_sensor.netft
        self.ft = NetFtEmulatorProcess(
            counts_per_force=nf.counts_per_force,
            counts_per_torque=nf.counts_per_torque,
            rate=nf.rdt_rate,
            buffer=nf.rdt_buffer,
            seed=3,
        )
        self.closers.append(self.ft.close)
        self.ft.set_wrench(FT_OFFSET[:3], FT_OFFSET[3:])
        host, ft_port = self.ft.address
        d["force_sensor"]["netft"].update(
            host=host,
            port=ft_port,
            bind_host="127.0.0.1",
            max_age=d["force_sensor"]["netft"]["max_age"] * MARGIN,
        )
        self.master = IgtlMasterEmulator(hw0.master.pose_device, hw0.master.jaw_device, source=hand)
        self.closers.append(self.master.close)
        d["master"].update(
            host="127.0.0.1", port=self.master.port, max_age=d["master"]["max_age"] * MARGIN
        )
        d["pedals"]["device"] = "/dev/input/by-id/test-pedals"  # never opened: see pedals
        self.pedals = QueueEventSource()
        self.hardware = tmp_path / "robot.yaml"
        self.hardware.write_text(yaml.safe_dump(d))
        self.hw = load_hardware(self.hardware)
        self.hand_wrench = np.zeros(6)  # a hand on the handle, sensor frame (with a payload)
        self.loop_started = threading.Event()  # set by the fixture as the runtime's run begins
        if payload is not None:  # its weight, at the pose the emulated arm stands in now
            self._weigh(platform, placement, payload)

    def _weigh(self, platform, placement, payload) -> None:
        from i2snake.calibration.payload import gravity_wrench
        from i2snake.model.chain import homogeneous, rpy_matrix
        from i2snake.model.iiwa import ArmModel

        arm = ArmModel(platform)
        pb = placement.arm_base
        T_wb = homogeneous(rpy_matrix(pb.rpy), np.array(pb.xyz))
        done = threading.Event()

        def weigh():
            while not done.is_set():
                R = (T_wb @ arm.frame_pose(self.arm.q.copy(), "ft_sensor"))[:3, :3]
                w = np.array(FT_OFFSET) + gravity_wrench(R, *payload, (0, 0, -9.81))
                w = w + self.hand_wrench
                self.ft.set_wrench(w[:3], w[3:])
                time.sleep(0.004)

        th = threading.Thread(target=weigh, daemon=True)
        th.start()
        self.closers.insert(0, lambda: (done.set(), th.join()))

    def wait_for_the_loop(self, then: float = 0.2, timeout: float = 30.0) -> None:
        """Return ``then`` seconds after the run's control loop began (after connecting and
        the F/T tare, however long they took: a hand put on the handle at a fixed time after
        the drives were enabled could meet the tare on a slow machine)."""
        if not self.loop_started.wait(timeout):
            raise AssertionError(f"the control loop did not start within {timeout:g} s")
        time.sleep(then)

    def press(self, pedal: str) -> None:
        from i2snake.drivers.pedals.keys import key_code

        self.pedals.press(key_code(self.hw.pedals.keys[pedal]))

    def close(self) -> None:
        for c in reversed(self.closers):
            c()


@pytest.fixture
def robot_factory(tmp_path, monkeypatch):
    made = []

    def make(hand=None, payload=None, instruments=False):
        r = Robot(tmp_path, hand, payload, instruments)
        made.append(r)
        # the evdev device would be opened here: the robot's foot switch is this queue
        from i2snake.drivers.pedals import device

        monkeypatch.setattr(device, "EvdevSource", lambda path, grab: r.pedals)
        from i2snake.runtime.teleop import TeleopRuntime

        run = TeleopRuntime.run

        def started(self, *args, **kwargs):
            r.loop_started.set()
            return run(self, *args, **kwargs)

        monkeypatch.setattr(TeleopRuntime, "run", started)
        return r

    yield make
    for r in made:
        r.close()


def _hand(dx: float, period: float):
    """A hand moving back and forth ``dx`` metres along the tracker's x, from whenever the
    run starts (connecting and taring take a few seconds that a test cannot time)."""
    t0 = time.monotonic()

    def pose():
        T = np.eye(4)
        T[0, 3] = dx * np.sin(2 * np.pi * (time.monotonic() - t0) / period)
        return T, 0.0

    return pose


def _no_traceback_of_ours(output: str) -> None:
    """No traceback through this project's code.  (The stand-in PLUS Server, pyigtl's, prints
    one of its own when the client hangs up; a real PLUS Server is another process.)"""
    import i2snake.cli
    import i2snake.drivers

    import i2snake

    # where this project's modules are (an editable install keeps cli/ and drivers/ apart);
    # "i2snake" in a path said nothing: a checkout named i2snake holds the venv and pyigtl too
    roots = {
        str(Path(m.__file__).resolve().parent) + os.sep
        for m in (i2snake, i2snake.cli, i2snake.drivers)
    }
    frames = [ln.strip() for ln in output.splitlines() if ln.strip().startswith('File "')]
    files = [str(Path(f.split('"')[1]).resolve()) for f in frames]
    ours = [f for f in files if any(f.startswith(r) for r in roots)]
    assert not ours, output


def test_the_traceback_check_tells_our_frames_from_a_librarys(tmp_path):
    """A checkout named i2snake (git clone's default) holds the venv: pyigtl's own traceback
    from the stand-in PLUS Server was taken for ours, and six robot tests failed there."""
    import i2snake.runtime.teleop as ours

    lib = tmp_path / "i2snake" / ".venv" / "lib" / "site-packages" / "pyigtl" / "comm.py"
    theirs = f'Traceback (most recent call last):\n  File "{lib}", line 279, in handle\n'
    _no_traceback_of_ours(theirs)
    with pytest.raises(AssertionError):
        _no_traceback_of_ours(theirs + f'  File "{ours.__file__}", line 1, in run\n')


def _teleop(*args):
    from i2snake.cli import main

    return CliRunner().invoke(main, ["teleop", "--backend", "real", *args])


def test_teleoperation_on_the_robot_moves_the_tip_through_the_drivers(robot_factory, tmp_path):
    from i2snake.recording.mcap_log import read_recording

    robot = robot_factory(_hand(dx=0.02, period=2.0))
    robot.press("teleop")
    rec = tmp_path / "robot.mcap"
    res = _teleop(
        "--hardware", str(robot.hardware), "--duration", "3", "--record", str(rec), "--json",
        "--ft-samples",
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    import json

    summary = json.loads(res.stdout)
    assert summary["fault"] == "", summary["fault"]
    assert summary["mode_seconds"]["teleop"] > 2.0
    r = read_recording(rec)
    assert r.metadata["backend"] == "real (robot)"
    tips = r.field("/tip", "actual_m", 3)
    moved = float(np.max(np.linalg.norm(tips - tips[0], axis=1)))
    # the hand swings ±2 cm: at the default motion scale the tip follows by a fraction of
    # it, through the drives and the arm, with the shaft through the mouth
    assert 2e-3 < moved < 0.03, moved
    assert summary["rcm_error_max_m"] < 1e-3, summary["rcm_error_max_m"]
    # the KUKA moved through FRI (measured: the emulated controller's joints, as it reported
    # them); the hand swings back and forth, so the arm's last pose may be its first
    arm = r.field("/measured", "arm_rad", 7)
    assert np.max(np.abs(arm - robot.q_arm0)) > 1e-4
    # every Net F/T record the loop read, on the loop's clock, in order (the driver's stream
    # clock may put a late record 1 ulp after the one before it: at the recording's 0.1 µs
    # the two share a time)
    t_ft = np.concatenate([m.data["t"] for m in r.topic("/wrench_samples")])
    assert t_ft.size == summary["ft_samples"] > 0.5 * 7000 * 3
    assert np.all(np.diff(t_ft) >= 0) and -0.1 < t_ft[0] and t_ft[-1] <= summary["duration_s"]
    assert np.median(np.diff(t_ft)) == pytest.approx(1 / 7000, rel=0.01)
    # the tare: what the untared sensor read as a push is the recorded bias
    assert np.allclose(r.metadata["ft_bias"], FT_OFFSET, atol=0.05)
    assert r.metadata["payload"] == {"mass": 0.0, "com": [0.0, 0.0, 0.0]}  # the platform's
    # the safe stop at the end: every drive disabled
    from i2snake.drivers.epos2.codec import State402

    assert all(robot.can.state(n) is State402.SWITCH_ON_DISABLED for n in range(1, 8))
    from i2snake.cli import main

    again = CliRunner().invoke(main, ["replay", str(rec)])  # no script: nothing to re-run
    assert again.exit_code == 1 and "recorded from the robot" in again.output, again.output


def test_global_positioning_stays_still_with_an_untouched_handle(robot_factory):
    """The sensor's offset (about 1.9 N) is well above f_c = 0.1 N: untared, the arm would
    drift away in global positioning with nobody at the handle."""
    robot = robot_factory()
    robot.press("global")
    res = _teleop("--hardware", str(robot.hardware), "--duration", "1.5", "--json")
    assert res.exit_code == 0, res.output
    import json

    summary = json.loads(res.stdout)
    assert summary["mode_seconds"]["global"] > 1.0
    assert np.max(np.abs(robot.arm.q - robot.q_arm0)) < 1e-4, robot.arm.q - robot.q_arm0


@pytest.mark.parametrize("compensated", [True, False])
def test_a_turned_handle_comes_to_rest_when_its_weight_is_taken_out(
    robot_factory, payload_scene, compensated, tmp_path
):
    """1.2 kg hang on the sensor.  In global positioning a hand turns the handle by a few
    degrees and lets go.  The tare took the weight out only at the pose it was taken in;
    turned, the weight's new direction reads as a push (1.2 kg × 9.81 × sin 4° ≈ 0.8 N, 8×
    f_c).  With the platform's payload the runtime takes the weight out at every pose and the
    arm comes to rest; with none (the single tare) it goes on moving after the hand is gone."""

    robot = robot_factory(payload=PAYLOAD)
    robot.press("global")
    moves: dict[str, float] = {}

    def hand():  # once the loop runs (after the tare), 0.4 s of a twist
        robot.wait_for_the_loop()
        robot.hand_wrench = np.array([0.0, 0.0, 0.0, 0.15, 0.0, 0.0])
        q0 = robot.arm.q.copy()
        time.sleep(0.4)
        robot.hand_wrench = np.zeros(6)
        moves["twist"] = float(np.max(np.abs(robot.arm.q - q0)))
        time.sleep(0.8)  # the admittance's time constant is 62 ms: at rest by now, or not
        q1 = robot.arm.q.copy()
        time.sleep(0.8)
        moves["after"] = float(np.max(np.abs(robot.arm.q - q1)))

    th = threading.Thread(target=hand, daemon=True)
    th.start()
    scene = str(payload_scene(*(PAYLOAD if compensated else (0.0,))))
    rec = tmp_path / "twist.mcap"
    res = _teleop(
        "--hardware", str(robot.hardware), "--scene", scene, "--duration", "3.5", "--json",
        "--record", str(rec),
    )  # fmt: skip
    th.join(timeout=10)
    assert res.exit_code == 0, res.output
    assert moves["twist"] > 5e-3, moves  # the hand turned it
    if compensated:
        if moves["after"] >= 1e-5:  # (it did once in ~20 full runs: say how)
            pytest.fail(f"{moves}\n" + _after_the_twist(rec, payload_scene(*PAYLOAD)))
    else:
        assert moves["after"] > 5e-3, moves


def _after_the_twist(rec, scene) -> str:
    """How the arm moved once the hand had let go (0.8 s after the last reading of its
    twist), and what the runtime was given then: a failure's message."""
    from i2snake.recording.mcap_log import read_recording

    from .conftest import arm_motion_report, payload_weigher, wrench_readings

    weigh = payload_weigher(scene, *PAYLOAD)
    tw, _, left = wrench_readings(read_recording(rec), weigh)
    twisted = np.flatnonzero(np.abs(left[:, 3]) > 0.05)
    since = float(tw[twisted[-1]]) + 0.8 if twisted.size else 0.0
    return arm_motion_report(rec, weigh, since=since)


def test_a_late_loop_runs_for_the_duration_asked_not_longer(robot_factory, monkeypatch):
    """Every tick of the robot's 2 ms loop made 1.5 ms longer (a loaded interpreter): the
    run is ``--duration`` of wall time, with the late ticks counted as misses.  It had run
    ``duration / tick`` ticks, however late: 1.5 s asked, 1.93 s run here."""
    import json

    from i2snake.runtime.teleop import TeleopRuntime

    robot = robot_factory()
    tick = TeleopRuntime.tick

    def slow(self):
        tick(self)
        time.sleep(0.0015)

    monkeypatch.setattr(TeleopRuntime, "tick", slow)
    res = _teleop("--hardware", str(robot.hardware), "--duration", "1.5", "--json")
    assert res.exit_code == 0, res.output
    summary = json.loads(res.stdout)
    assert summary["deadline_misses"] > 100, summary  # the loop was late
    assert 1.49 <= summary["duration_s"] < 1.52, summary["duration_s"]


def test_a_touched_handle_refuses_the_tare_and_nothing_moves(robot_factory):
    robot = robot_factory()
    noisy = threading.Event()

    def shake():  # a hand on the handle: 5 N back and forth
        k = 0
        while not noisy.is_set():
            robot.ft.set_wrench([5.0 * (-1) ** k, 0.0, 0.0], [0.0, 0.0, 0.0])
            k += 1
            time.sleep(0.02)

    th = threading.Thread(target=shake, daemon=True)
    th.start()
    try:
        robot.press("global")
        res = _teleop("--hardware", str(robot.hardware), "--duration", "1")
    finally:
        noisy.set()
        th.join()
    assert res.exit_code == 1, res.output
    lines = [ln for ln in res.output.splitlines() if ln.startswith("Error:")]
    assert len(lines) == 1 and "not at rest" in lines[0], res.output
    _no_traceback_of_ours(res.output)
    assert np.max(np.abs(robot.arm.q - robot.q_arm0)) < 1e-9


def _warnings(caplog) -> list[str]:
    return [r.getMessage() for r in caplog.records if r.levelno >= logging.WARNING]


def test_a_device_that_does_not_answer_is_one_line_naming_it(robot_factory, tmp_path, caplog):
    robot = robot_factory()
    d = yaml.safe_load(robot.hardware.read_text())
    d["can_buses"]["snake"]["channel"] = f"nobody-{uuid.uuid4().hex}"
    bad = tmp_path / "no-drives.yaml"
    bad.write_text(yaml.safe_dump(d))
    res = _teleop("--hardware", str(bad), "--duration", "1")
    assert res.exit_code == 1, res.output
    err = [ln for ln in res.output.splitlines() if ln.startswith("Error:")]
    assert len(err) == 1 and "EPOS2 drives" in err[0] and "nobody-" in err[0], res.output
    # the error is the one line: the drives' close had added a warning (and 1 s) per drive
    assert not [w for w in _warnings(caplog) if "SDO" in w], _warnings(caplog)
    assert np.max(np.abs(robot.arm.q - robot.q_arm0)) < 1e-9


def test_the_master_drives_an_instrument_on_the_robot(robot_factory, tmp_path):
    """teleop --backend real --target instrument_left: the instrument's EPOS2 drives open and
    follow the hand, the snake's hold (the robot path drove the snake only: no option chose
    an instrument, and its drives were never opened)."""
    from i2snake.recording.mcap_log import read_recording

    robot = robot_factory(_hand(dx=0.02, period=2.0), instruments=True)
    robot.press("teleop")
    rec = tmp_path / "robot.mcap"
    res = _teleop(
        "--hardware", str(robot.hardware), "--target", "instrument_left", "--duration", "2",
        "--record", str(rec),
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    r = read_recording(rec)
    events = [m.data for m in r.topic("/events")]
    assert {"kind": "target", "text": "master drives instrument_left"}.items() <= events[0].items()
    cmds = r.topic("/command")
    left = np.array([m.data["instruments_rad"]["instrument_left"][:5] for m in cmds])
    right = np.array([m.data["instruments_rad"]["instrument_right"][:5] for m in cmds])
    snake = np.array([m.data["snake_rad"] for m in cmds])
    assert np.abs(left - left[0]).max() > 0.05  # the hinges followed the hand
    assert np.abs(right - right[0]).max() < 1e-9 and np.abs(snake - snake[0]).max() < 1e-9
    # through the drives: the emulated left hinges turned, and were disabled at the end
    emu = robot.instrument_can
    assert max(abs(emu.position(n)) for n in range(1, 6)) > 0
    from i2snake.drivers.epos2.codec import State402

    assert all(emu.state(n) is State402.SWITCH_ON_DISABLED for n in range(1, 13))


def test_a_hardware_file_without_pedals_is_refused_naming_the_key(robot_factory, tmp_path):
    # its doc said "empty: none", and the robot path said "pedals at (no pedals.device) did
    # not answer" after the master had opened
    robot = robot_factory()
    d = yaml.safe_load(robot.hardware.read_text())
    d["pedals"]["device"] = ""
    bad = tmp_path / "no-pedals.yaml"
    bad.write_text(yaml.safe_dump(d))
    res = _teleop("--hardware", str(bad), "--duration", "1")
    assert res.exit_code == 1, res.output
    # one line, naming the file: it came after "connecting; then the F/T sensor is tared…"
    (err,) = [ln for ln in res.output.splitlines() if ln.strip()]
    assert err.startswith(f"Error: {bad}: pedals.device: empty, but the robot's three modes")


@pytest.mark.parametrize(
    ("kind", "cal", "words"),
    [
        ("daq", "", "force_sensor.daq.calibration: empty"),
        ("daq", "nope.cal", "force_sensor.daq.calibration: "),
        # the Net F/T's driver read it as it opened: "F/T sensor (ATI Net F/T) at … did not
        # answer: FT9.cal: file not found", the box blamed for a file
        ("netft", "FT9.cal", "force_sensor.netft.calibration: "),
    ],
)
def test_a_file_without_its_cal_is_refused_before_any_device_opens(
    robot_factory, tmp_path, monkeypatch, kind, cal, words
):
    """force_sensor.kind: daq with no (or no readable) .cal: refused only once the master and
    the pedals had opened, after "connecting"."""
    from i2snake.drivers import connect

    opened = []
    real_open = connect.open_device
    monkeypatch.setattr(
        connect, "open_device", lambda *a, **k: opened.append(a[0]) or real_open(*a, **k)
    )
    robot = robot_factory()
    d = yaml.safe_load(robot.hardware.read_text())
    d["force_sensor"]["kind"] = kind
    d["force_sensor"][kind]["calibration"] = cal
    bad = tmp_path / "daq.yaml"
    bad.write_text(yaml.safe_dump(d))
    res = _teleop("--hardware", str(bad), "--duration", "1")
    assert res.exit_code == 1, res.output
    (err,) = [ln for ln in res.output.splitlines() if ln.strip()]
    assert err.startswith(f"Error: {bad}: ") and words in err, res.output
    assert cal == "" or "no such file" in err
    assert opened == []  # nothing opened


def test_a_bus_that_dies_mid_run_is_closed_at_once(robot_factory, caplog):
    """The snake's whole CAN bus dies mid-run: the run ends on the stale feedback (50 ms),
    and the drives' close, before the arm's and the sensors', is bounded by the consumer time.
    It had tried an SDO on each of the 7 silent drives, 1 s each: run_on_robot returned 7.7 s
    after the fault, with 14 log lines."""
    robot = robot_factory(_hand(dx=0.02, period=2.0))
    robot.press("teleop")
    from i2snake.drivers.epos2.codec import State402

    died: list[float] = []

    def kill_the_bus():  # 1 s after the drives are enabled: mid-run, whatever the start took
        end = time.monotonic() + 30
        while robot.can.state(1) is not State402.OPERATION_ENABLED and time.monotonic() < end:
            time.sleep(0.01)
        time.sleep(1.0)
        robot.can.close()
        died.append(time.monotonic())

    threading.Thread(target=kill_the_bus, daemon=True).start()
    res = _teleop("--hardware", str(robot.hardware), "--duration", "8")
    returned = time.monotonic()
    assert res.exit_code == 1, res.output
    assert "snake" in res.output, res.output
    _no_traceback_of_ours(res.output)
    assert died and returned - died[0] < 3.0, returned - died[0]  # had been 7.7 s
    drives = [w for w in _warnings(caplog) if "snake" in w]
    assert len(drives) == 1 and "CAN bus is silent" in drives[0], _warnings(caplog)


def test_a_drive_that_dies_mid_run_stops_the_run_and_keeps_the_recording(robot_factory, tmp_path):
    from i2snake.recording.mcap_log import read_recording

    robot = robot_factory(_hand(dx=0.02, period=2.0))
    robot.press("teleop")
    from i2snake.drivers.epos2.codec import State402

    def kill_drive_4():  # 1 s after the drives are enabled: mid-run, whatever the start took
        end = time.monotonic() + 30
        while robot.can.state(4) is not State402.OPERATION_ENABLED and time.monotonic() < end:
            time.sleep(0.01)
        time.sleep(1.0)
        robot.can.stop_heartbeat(4)

    threading.Thread(target=kill_drive_4, daemon=True).start()
    rec = tmp_path / "r.mcap"
    res = _teleop("--hardware", str(robot.hardware), "--duration", "6", "--record", str(rec))
    assert res.exit_code == 1, res.output
    assert "node 4" in res.output, res.output
    _no_traceback_of_ours(res.output)
    r = read_recording(rec)
    assert not r.truncated and r.topic("/tip")
    faults = [m for m in r.topic("/events") if m.data.get("kind") == "fault"]
    assert faults and "node 4" in faults[0].data["text"]
    assert r.topic("/tip")[-1].t > 0.5  # it ran before the drive died
    others = [n for n in range(1, 8) if n != 4]
    assert all(robot.can.state(n) is State402.SWITCH_ON_DISABLED for n in others)


def test_the_robot_path_needs_its_own_hardware_file():
    res = _teleop("--duration", "1")
    assert res.exit_code != 0
    assert "--hardware" in res.output
    _no_traceback_of_ours(res.output)


def _signalled(tmp_path, signals, *, after_enabled=None, gap=0.0):
    """``i2snake teleop --backend real`` in a child process (``robot_process.py``) with every
    device emulated, sent ``signals`` (each ``gap`` s after the previous one reached the
    handler) ``after_enabled`` s after the drives are enabled (the F/T tare runs then), else
    1 s after the recording opened (the loop runs).
    Returns the finished process, its stderr, the closes it traced and the drives' states."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    rec = tmp_path / "run.mcap"
    child = subprocess.Popen(
        [sys.executable, str(Path(__file__).parent / "robot_process.py"), str(tmp_path),
         "teleop", "--duration", "30", "--record", str(rec)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        ready = tmp_path / "enabled" if after_enabled is not None else rec
        end = time.monotonic() + 90
        while not ready.exists() and child.poll() is None and time.monotonic() < end:
            time.sleep(0.005)
        assert ready.exists(), child.communicate(timeout=30)
        time.sleep(after_enabled if after_enabled is not None else 1.0)
        for k, sig in enumerate(signals):
            if k:  # after the previous one reached the handler: signals sent closer than the
                # process is scheduled merge into one (a pending signal is not queued twice)
                handled = tmp_path / "signalled"
                end = time.monotonic() + 30
                while (
                    time.monotonic() < end
                    and child.poll() is None
                    and (not handled.exists() or len(handled.read_text().split()) < k)
                ):
                    time.sleep(0.0005)
                time.sleep(gap)
            os.kill(child.pid, sig)
        _, err = child.communicate(timeout=60)
    finally:
        if child.poll() is None:
            child.kill()
            child.communicate()
    closes = (tmp_path / "closes").read_text().split()
    states = (tmp_path / "states").read_text().split() if (tmp_path / "states").exists() else []
    return child, err, closes, states


#: the drive group's close ran to its end before the FRI session's (the safe stop's order)
SAFE_ORDER = ["EPOS2", "start", "EPOS2", "done", "FRI", "start", "FRI", "done"]


def test_sigterm_while_taring_stops_every_device_as_ctrl_c_does(tmp_path):
    """SIGTERM after the drives are enabled, during the 0.5 s tare: the handler for it was
    installed only around the loop, so the process died at once (exit -15) with the drives
    enabled and neither their close nor the FRI session's run."""
    import signal

    child, err, closes, states = _signalled(tmp_path, [signal.SIGTERM], after_enabled=0.1)
    assert child.returncode == 1, err
    errors = [ln for ln in err.splitlines() if ln.startswith("Error:")]
    assert len(errors) == 1 and "stopped by SIGTERM before the run started" in errors[0], err
    assert closes == SAFE_ORDER, closes
    assert states == ["SWITCH_ON_DISABLED"] * 7, states
    _no_traceback_of_ours(err)


@pytest.mark.parametrize(("name", "gap"), [("SIGTERM", 0.002), ("SIGINT", 0.03)])
def test_a_second_stop_signal_cuts_neither_the_safe_stop_nor_the_recording(tmp_path, name, gap):
    """Two stop signals mid-run: the first ends the run (hold, then the safe stop), the second
    came during the cleanup, where the handlers were Python's again: SIGTERM killed the
    process in the drives' close (exit -15, the FRI session never closed), SIGINT cut the
    recording short before its last ~0.5 s and the fault event."""
    import signal

    from i2snake.recording.mcap_log import read_recording

    sig = getattr(signal, name)
    child, err, closes, states = _signalled(tmp_path, [sig, sig], gap=gap)
    assert child.returncode == 1, err
    assert f"{name} ignored: stopping safely" in err, err
    assert closes == SAFE_ORDER, closes
    assert states == ["SWITCH_ON_DISABLED"] * 7, states
    r = read_recording(tmp_path / "run.mcap")
    assert not r.truncated
    faults = [m.data["text"] for m in r.topic("/events") if m.data.get("kind") == "fault"]
    assert len(faults) == 1 and f"stopped by {name}" in faults[0], faults
    assert r.topic("/tip")[-1].t > 0.5  # the loop ran until the first signal
    _no_traceback_of_ours(err)


def test_the_homing_of_a_calibration_file_is_the_snake_drives_zero(robot_factory, tmp_path):
    """``calibrate home``'s offsets in teleoperation: the driver reads q_true = q_measured −
    offset (the emulated motors stand at 0 qc, so each joint reads minus its offset and is
    held there).  A homing section was saved and never taken: the snake's zero stayed where
    its encoders powered up.  Beside a tendon fit (swept un-homed: it holds that zero) it is
    not applied on top.  Made on other drives, the file is refused before anything moves."""
    from i2snake.drivers.emulated import emulated_serial
    from i2snake.drivers.epos2.driver import device_id_of

    from i2snake.calibration.files import Calibration, HomingSection, save_calibration
    from i2snake.recording.mcap_log import read_recording

    robot = robot_factory()
    offsets = {"roll": 0.03, "proximal_A": -0.02, "distal_B": 0.01}
    cal = tmp_path / "cal.yaml"
    snake = device_id_of({n: emulated_serial("snake", n) for n in range(1, 8)})
    home = HomingSection(date="2026-12-25T03:00:00Z", offsets=offsets)
    save_calibration(cal, Calibration(devices={"snake": snake}, homing=home))
    rec = tmp_path / "homed.mcap"
    res = _teleop(
        "--hardware", str(robot.hardware), "--calibration", str(cal), "--duration", "0.5",
        "--record", str(rec), "--json",
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    r = read_recording(rec)
    q = r.field("/measured", "motors_rad", 7)  # the drives' joint angles (joint space)
    names = [a.name for a in load_hardware(robot.hardware).snake.axes]
    want = np.array([-offsets.get(n, 0.0) for n in names])
    np.testing.assert_allclose(q[0], want, atol=1e-3)
    np.testing.assert_allclose(q[-1], want, atol=1e-3)
    np.testing.assert_allclose(r.field("/command", "snake_rad", 7)[-1], want, atol=1e-3)
    # with a tendon fit beside it, made on the drives as they count (its offsets hold their
    # zero already), the homing is not applied on top: the joints read as the drives count
    from i2snake.calibration.files import DofEntry, TendonSection
    from i2snake.model.snake import ACTUATED

    fit = TendonSection(
        date=home.date, dofs=[DofEntry(name=n, backlash_rad=0.0, gain=1.0) for n in ACTUATED]
    )
    save_calibration(cal, Calibration(devices={"snake": snake}, homing=home, tendons=fit))
    res = _teleop(
        "--hardware", str(robot.hardware), "--calibration", str(cal), "--duration", "0.5",
        "--record", str(rec), "--overwrite",
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    q = read_recording(rec).field("/measured", "motors_rad", 7)
    np.testing.assert_allclose(q[0], np.zeros(7), atol=1e-3)
    # an `ft` section made on another sensor is no reason to refuse the file (the robot tares
    # the sensor itself): it was refused whole
    from i2snake.calibration.files import FTSection

    ft = FTSection(date=home.date, bias=(0.0,) * 6)
    # made on another sensor, or in the simulator (`calibrate ft --backend sim`: that too
    # refused the whole file, as "'ft' was made in the simulator")
    for sensor in ("ATI FT-OTHER-0001", "sim F/T sensor"):
        other = {"snake": snake, "force_sensor": sensor}
        save_calibration(cal, Calibration(devices=other, homing=home, ft=ft))
        res = _teleop(
            "--hardware", str(robot.hardware), "--calibration", str(cal), "--duration", "0.5"
        )  # fmt: skip
        assert res.exit_code == 0, res.output
    save_calibration(cal, Calibration(devices={"snake": "EPOS2 1:00000001"}, homing=home))
    res = _teleop("--hardware", str(robot.hardware), "--calibration", str(cal), "--duration", "0.5")
    assert res.exit_code == 1 and "'homing' was calibrated on snake" in res.output, res.output
    # made in the simulator (its motors' names): said so, before any device opens; it was
    # refused as "an offset for 'motor_distal_A', which is no axis of the hardware file's snake"
    sim = HomingSection(date=home.date, offsets={"motor_distal_A": 0.01})
    save_calibration(cal, Calibration(devices={"snake": "sim snake motors (homing)"}, homing=sim))
    res = _teleop("--hardware", str(robot.hardware), "--calibration", str(cal), "--duration", "0.5")
    assert res.exit_code == 1, res.output
    assert (
        "'homing' was made in the simulator (snake 'sim snake motors (homing)'), not on this "
        "robot; run `i2snake calibrate home --backend real --hardware FILE`" in res.output
    )
