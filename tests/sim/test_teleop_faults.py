"""Fault injection in the teleoperation runtime: a grasper that moves with nobody's hand
moving, what a pedal switch mid-motion leaves behind, pedals toggling every 10–50 ms."""

from __future__ import annotations

import numpy as np
import pytest

from i2snake.recording.mcap_log import read_recording
from i2snake.runtime import teleop
from i2snake.runtime.session import run_scenario
from i2snake.teleop.config import load_scenario

pytestmark = pytest.mark.sim


def _scenario(tmp_path, rows, duration, target="snake", scale=0.5):
    (tmp_path / "m.csv").write_text("t,x,y,z,qx,qy,qz,qw,grip,pedal\n" + "\n".join(rows) + "\n")
    yml = tmp_path / "s.yaml"
    yml.write_text(
        "scenario:\n  name: t\n  master: m.csv\n  phantom: false\n  ideal_transmission: true\n"
        f"  target: {target}\n  duration: {duration}\n  start: {{insertion: -0.20}}\n"
        f"  teleop: {{scale: {scale}}}\n"
    )
    return load_scenario(yml)


#: the tip teleoperated at 40 mm/s (scale 1), then the null-space pedal at 0.5001 s mid-motion
_TELEOP_THEN_NULLSPACE = [
    "0,0,0,0,0,0,0,1,0,none",
    "0.1,0,0,0,0,0,0,1,0,teleop",
    "0.2,0,0,0,0,0,0,1,0,teleop",
    "0.5,0.012,0,0,0,0,0,1,0,teleop",
    "0.5001,0.012,0,0,0,0,0,1,0,nullspace",
]


def _switching_target(monkeypatch, schedule):
    """``set_target`` at the given loop times (the GUI's ``t`` key, mid-run)."""
    tick = teleop.TeleopRuntime.tick

    def switching(self):
        for t, target in schedule:
            if abs(self.clock.now() - t) < 5e-4:
                self.set_target(target)
        return tick(self)

    monkeypatch.setattr(teleop.TeleopRuntime, "tick", switching)


def _grasper(rec, name):
    cmd = read_recording(rec).topic("/command")
    t = np.array([m.t for m in cmd])
    return t, np.array([m.data["instruments_rad"][name][5] for m in cmd], dtype=float)


def test_switching_instruments_with_the_grip_open_does_not_open_the_other_grasper(
    tmp_path, monkeypatch
):
    """The hand opens the grip to 0.6 rad on the left instrument, then (hand and grip still)
    switches the master to the right one, whose grasper is closed (on tissue, say).  Before,
    the right grasper opened 0 → 0.6 rad in 0.2 s with nothing at the master moving.  Now
    the grasper holds until the grip comes to its opening (grip matching), and follows
    from there."""
    _switching_target(monkeypatch, [(0.6, "instrument_right")])
    rows = [
        "0,0,0,0,0,0,0,1,0,none",
        "0.1,0,0,0,0,0,0,1,0,teleop",
        "0.2,0,0,0,0,0,0,1,0,teleop",
        "0.4,0,0,0,0,0,0,1,0.6,teleop",
        "1.2,0,0,0,0,0,0,1,0.6,teleop",  # still, open
        "1.6,0,0,0,0,0,0,1,0.0,teleop",  # closes: through the right grasper's 0
        "1.8,0,0,0,0,0,0,1,0.3,teleop",  # and opens again: the right grasper follows
        "2.0,0,0,0,0,0,0,1,0.3,teleop",
    ]
    rec = tmp_path / "r.mcap"
    summary, _ = run_scenario(_scenario(tmp_path, rows, 2.0, "instrument_left"), record=rec)
    t, left = _grasper(rec, "instrument_left")
    _, right = _grasper(rec, "instrument_right")
    assert left[np.searchsorted(t, 0.55)] == pytest.approx(0.6)  # the left one opened
    switched = (t >= 0.6) & (t < 1.2)
    assert np.abs(right[switched]).max() < 1e-9, right[switched].max()  # (before: 0.6 rad)
    assert any(e["kind"] == "grip" for e in summary.events), summary.events
    assert right[-1] == pytest.approx(0.3)  # matched at 0, it follows the grip again
    assert left[-1] == pytest.approx(0.6)  # and the left one stays where it was left


def test_a_grip_changed_while_clutched_does_not_move_the_grasper_at_the_press(tmp_path):
    """Teleoperation of the left instrument with the grip closed; the pedal is released and
    the fingers open to 0.5 rad, the pedal pressed again with the hand still.  Before, the
    grasper opened 0 → 0.5 rad at the press (0.17 s, nothing at the master moving); now it
    waits for the grip to come back to it."""
    rows = [
        "0,0,0,0,0,0,0,1,0,none",
        "0.1,0,0,0,0,0,0,1,0,teleop",
        "0.4,0,0,0,0,0,0,1,0,none",
        "0.6,0,0,0,0,0,0,1,0.5,none",
        "0.8,0,0,0,0,0,0,1,0.5,teleop",
        "1.1,0,0,0,0,0,0,1,0.5,teleop",
        "1.2,0,0,0,0,0,0,1,0.0,teleop",  # closed again: the grasper's opening
        "1.4,0,0,0,0,0,0,1,0.3,teleop",
        "1.6,0,0,0,0,0,0,1,0.3,teleop",
    ]
    rec = tmp_path / "r.mcap"
    run_scenario(_scenario(tmp_path, rows, 1.6, "instrument_left"), record=rec)
    t, jaw = _grasper(rec, "instrument_left")
    before = jaw[t < 1.2]
    assert np.abs(before).max() < 1e-9, before.max()  # (before: 0.5 rad)
    assert jaw[-1] == pytest.approx(0.3)  # then it follows


@pytest.mark.parametrize("grip_rate", [0.5, 4.0])
def test_a_pedal_tapped_at_50_hz_with_the_grip_moving(tmp_path, grip_rate):
    """The teleop pedal toggles every 20 ms while the hand moves the left instrument and the
    grip opens at ``grip_rate`` [rad/s] to 0.8 rad.  Slowly (0.01 rad per release) the grasper
    keeps following the grip through every press; fast (0.08 rad per release, beyond the
    0.05 rad match) it waits at its opening, said at most once a second, not at every press."""
    rows = ["0,0,0,0,0,0,0,1,0,none"]
    t, k = 0.1, 0
    while t < 2.0:
        g = min(max((t - 0.2) * grip_rate, 0.0), 0.8)
        x = 0.01 * min(max((t - 0.1) / 1.8, 0.0), 1.0)
        rows.append(f"{t:.4f},{x:.6f},0,0,0,0,0,1,{g:.5f},{'teleop' if k % 2 == 0 else 'none'}")
        t, k = t + 0.02, k + 1
    rec = tmp_path / "r.mcap"
    summary, _ = run_scenario(_scenario(tmp_path, rows, 2.0, "instrument_left"), record=rec)
    assert summary.holds == 0 and summary.limit_violations == 0, summary.events
    grip_events = [e for e in summary.events if e["kind"] == "grip"]
    _, jaw = _grasper(rec, "instrument_left")
    if grip_rate < 1.0:
        assert jaw[-1] == pytest.approx(0.8) and not grip_events, grip_events
    else:
        assert jaw[-1] < 0.15 and 1 <= len(grip_events) <= 2, grip_events


def test_switching_from_teleop_to_nullspace_mid_motion_does_not_turn_the_motors_back(tmp_path):
    """The hand moves the snake tip at 40 mm/s and the null-space pedal takes over mid-motion
    (hand still from then on).  The motors had been sent the set-point one 10 ms cycle ahead
    (the snake lead), and the next set-point sent was the command left behind: the motors
    turned back (2.7 mrad), the tip ran on 0.40 mm and was pulled back 0.49 mm.  Now the
    hold is where the motors were sent: no motor reverses, and once the sections have caught
    up with their motors (their servo lag) collision prevention holds the tip still."""
    rows = [
        *_TELEOP_THEN_NULLSPACE,
        "0.8,0.012,0,0,0,0,0,1,0,nullspace",
    ]
    rec = tmp_path / "r.mcap"
    run_scenario(_scenario(tmp_path, rows, 0.8, scale=1.0), record=rec)
    r = read_recording(rec)
    phi = np.array([m.data["motors_rad"] for m in r.topic("/command")])
    steps = np.diff(phi, axis=0)
    reversals = int(((steps[1:] * steps[:-1]) < -1e-12).sum())
    assert reversals == 0, reversals
    tip = np.array([m.data["actual_m"] for m in r.topic("/tip") if m.t >= 0.6])
    assert len(tip) > 15 and np.linalg.norm(tip - tip[0], axis=1).max() < 1e-5


def test_a_global_pedal_tapped_on_a_joint_limit_does_not_walk_the_handle(tmp_path):
    """0.3 N·m about the sensor's x turns the handle until joint 6 meets its limit (1.87 s);
    from 2.0 s to 3.2 s, the twist held, the global pedal is tapped every 20 ms (a foot on
    the pedal's edge, a bouncing contact).  On the limit the IK leaves the handle up to the
    anti-windup's 0.5 mm off the admittance (position traded for the orientation it cannot
    reach), and a press that restarted the admittance at the handle took that trade for the
    hand's wish: the handle walked 4.1–4.6 mm in 1.2 s, and the limit was said at all 61
    presses.  With the pedal held down it moves 0.05 mm."""
    from i2snake.config.platform import load_platform
    from i2snake.model.iiwa import ArmModel

    rows = ["0,0,0,0,0,0,0,1,0,none", "0.1,0,0,0,0,0,0,1,0,global"]
    rows += [
        f"{2.0 + 0.01 * k:.2f},0,0,0,0,0,0,1,0,{'global' if k % 2 else 'none'}" for k in range(120)
    ]
    rows.append("4.2,0,0,0,0,0,0,1,0,global")
    (tmp_path / "m.csv").write_text("t,x,y,z,qx,qy,qz,qw,grip,pedal\n" + "\n".join(rows) + "\n")
    (tmp_path / "w.csv").write_text(
        "t,fx,fy,fz,tx,ty,tz\n0,0,0,0,0,0,0\n0.2,0,0,0,0,0,0\n0.21,0,0,0,0.3,0,0\n"
        "3.21,0,0,0,0.3,0,0\n3.22,0,0,0,0,0,0\n4.2,0,0,0,0,0,0\n"
    )
    (tmp_path / "s.yaml").write_text(
        "scenario:\n  name: t\n  master: m.csv\n  wrench: w.csv\n  phantom: false\n"
        "  duration: 4.2\n  start: {insertion: -0.20}\n"
    )
    rec = tmp_path / "r.mcap"
    summary, _ = run_scenario(load_scenario(tmp_path / "s.yaml"), record=rec)
    presses = [e for e in summary.events if e["text"] == "none → global"]
    assert len(presses) > 50, len(presses)  # the taps were taken as presses
    arm = read_recording(rec).field("/command", "arm_rad", 7)  # 100 Hz
    model = ArmModel(load_platform())
    p = np.array([model.frame_pose(q, "handle")[:3, 3] for q in arm[200:]])
    walk = np.linalg.norm(p - p[0], axis=1).max()
    assert walk < 2e-4, walk
    limits = [e for e in summary.events if "joint_6 on its limit" in e["text"]]
    assert 1 <= len(limits) <= 3, [(e["t"], e["text"]) for e in limits]


@pytest.mark.parametrize("deadband", [None, 0.0])
def test_a_biased_sensor_with_the_hands_off_does_not_move_the_elbow(tmp_path, deadband):
    """The null-space pedal held, nobody at the handle, the F/T reading 0.05 N off zero (a
    bias drifted since the tare) along the force that drives the elbow.  Eq. 16 as the paper
    states it (``nullspace_deadband: 0``) turns joint 3 with it; the default deadband (0.1 N,
    the admittance's f_c) holds the arm."""
    (tmp_path / "m.csv").write_text(
        "t,x,y,z,qx,qy,qz,qw,grip,pedal\n0,0,0,0,0,0,0,1,0,none\n0.1,0,0,0,0,0,0,1,0,nullspace\n"
        "2.0,0,0,0,0,0,0,1,0,nullspace\n"
    )
    f = 0.05 * np.array([-3.9672, -0.0065, 0.511]) / np.linalg.norm([-3.9672, -0.0065, 0.511])
    w = ",".join(f"{x:.6f}" for x in f)
    (tmp_path / "w.csv").write_text(f"t,fx,fy,fz,tx,ty,tz\n0,{w},0,0,0\n2.0,{w},0,0,0\n")
    teleop_yaml = "{nullspace_gain: 0.3}"
    if deadband is not None:
        teleop_yaml = f"{{nullspace_gain: 0.3, nullspace_deadband: {deadband}}}"
    (tmp_path / "s.yaml").write_text(
        "scenario:\n  name: bias\n  master: m.csv\n  wrench: w.csv\n  phantom: false\n"
        f"  duration: 2.0\n  start: {{insertion: -0.03}}\n  teleop: {teleop_yaml}\n"
    )
    rec = tmp_path / "r.mcap"
    run_scenario(load_scenario(tmp_path / "s.yaml"), record=rec)
    arm = read_recording(rec).field("/command", "arm_rad", 7)
    moved = np.abs(arm - arm[0]).max()
    if deadband is None:
        assert moved < 1e-9, moved
    else:
        assert moved > 1e-2, moved


def test_a_null_space_press_shorter_than_the_evaluation_period_is_measured(tmp_path):
    """The null-space pedal pressed for 4 ms, between two of the 100 Hz evaluations, while the
    tip still coasts from teleoperation at 40 mm/s: the tip moved 0.2 mm in that press.  The
    drift was measured only at the evaluations, so it read 0, and a 10 µm criterion passed;
    the press's end is measured now."""
    rows = [
        *_TELEOP_THEN_NULLSPACE,
        "0.5041,0.012,0,0,0,0,0,1,0,none",
        "0.7,0.012,0,0,0,0,0,1,0,none",
    ]
    summary, _ = run_scenario(_scenario(tmp_path, rows, 0.7, scale=1.0))
    assert 0.0 < summary.mode_seconds["nullspace"] < 0.01, summary.mode_seconds
    assert summary.ee_drift_nullspace_max_m > 1e-5, summary.ee_drift_nullspace_max_m


def test_a_null_space_press_held_at_the_end_of_the_run_is_measured(tmp_path):
    """The null-space pedal pressed 3 ms before the run ends, after its last 100 Hz evaluation,
    while the tip still coasts from teleoperation at 40 mm/s.  Measured at the evaluations and
    at a release only, the press read a drift of 0 and passed a 10 µm criterion; the run's end
    is measured now (0.2 mm)."""
    import dataclasses

    rows = [
        *_TELEOP_THEN_NULLSPACE,
        "0.6,0.012,0,0,0,0,0,1,0,nullspace",
    ]
    sc = _scenario(tmp_path, rows, 0.505, scale=1.0)
    sc = dataclasses.replace(
        sc, criteria=dataclasses.replace(sc.criteria, ee_drift_nullspace_max=1e-5)
    )
    summary, verdict = run_scenario(sc)
    assert 0.0 < summary.mode_seconds["nullspace"] < 0.01, summary.mode_seconds
    assert summary.ee_drift_nullspace_max_m > 1e-4, summary.ee_drift_nullspace_max_m
    assert not verdict.passed, verdict.checks


def test_the_tip_error_of_the_measured_motors_is_measured_at_every_phase_of_their_cycle(
    tmp_path, monkeypatch
):
    """A fast straight hand move (the tip at its speed limit).  The motors are sent, each
    10 ms, the set-point for the end of the coming cycle (``teleop.snake_lead``), so between
    set-points they stand ahead of the commanded tip, by most just after one is sent.  The
    error of the tip from the measured motors, measured only on the tick a set-point is sent,
    read 0.165 mm where every tick's largest is 0.236 mm (phases 1–2 of the cycle); on the
    robot, with no observer, that is the tip criterion's measure.  Measured one tick later
    each period, it meets every phase."""
    every_tick = [0.0]
    tick = teleop.TeleopRuntime.tick

    def measured(self):  # the reference: the same error, every tick
        tick(self)
        if (
            self.modes.mode is teleop.Mode.TELEOP
            and self.T_tip_des is not None
            and self.mapping.engaged
        ):
            e = np.linalg.norm(self._measured_tip_fk()[:3, 3] - self.T_tip_des[:3, 3])
            every_tick[0] = max(every_tick[0], float(e))

    monkeypatch.setattr(teleop.TeleopRuntime, "tick", measured)
    rows = [
        "0,0,0,0,0,0,0,1,0,none",
        "0.1,0,0,0,0,0,0,1,0,teleop",
        "0.2,0,0,0,0,0,0,1,0,teleop",
        "0.5,0.03,0,0,0,0,0,1,0,teleop",  # 0.1 m/s at scale 1
        "1.0,0.03,0,0,0,0,0,1,0,teleop",
    ]
    summary, _ = run_scenario(_scenario(tmp_path, rows, 0.8, scale=1.0))
    assert every_tick[0] > 1e-4  # the motors do lead the command
    fk = summary.tip_tracking_error_fk_max_m
    assert 0.95 * every_tick[0] <= fk <= every_tick[0] + 1e-12, (fk, every_tick[0])
