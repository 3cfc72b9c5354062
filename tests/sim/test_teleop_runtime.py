"""The teleoperation runtime in the simulator: the shipped scenarios, engagement without a
jump, the camera-frame mapping, the stale-master hold, latency and replay determinism."""

from __future__ import annotations

import dataclasses
import gc
import itertools
import json
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from click.testing import CliRunner
from i2snake.cli import main

from i2snake.recording.mcap_log import read_recording
from i2snake.resources import scenarios_dir
from i2snake.runtime.replay import replay_recording
from i2snake.runtime.session import run_scenario
from i2snake.teleop.config import load_scenario

pytestmark = pytest.mark.sim

SHIPPED = sorted(p.stem for p in scenarios_dir().glob("*.yaml") if p.stem != "demo")


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_scenarios_pass(name):
    summary, verdict = run_scenario(load_scenario(scenarios_dir() / f"{name}.yaml"))
    assert verdict.checks, "a scenario must check something"
    failed = [c for c in verdict.checks if not c[1]]
    assert not failed, failed
    # no safety hold in a shipped scenario: each is a clean run of what it shows
    assert summary.holds == 0, [e["text"] for e in summary.events if e["kind"] == "hold"]


def _scenario(tmp_path, rows, duration, **kw):
    """A free-space, ideal-transmission scenario driven by the given master rows."""
    csv = tmp_path / "m.csv"
    csv.write_text("t,x,y,z,qx,qy,qz,qw,grip,pedal\n" + "\n".join(rows) + "\n")
    yml = tmp_path / "s.yaml"
    start = kw.pop("start", -0.20)
    scale = kw.pop("scale", 0.5)
    yml.write_text(
        "scenario:\n  name: t\n  master: m.csv\n  phantom: false\n  ideal_transmission: true\n"
        f"  duration: {duration}\n  start: {{insertion: {start}}}\n  teleop: {{scale: {scale}}}\n"
    )
    return load_scenario(yml)


def test_engaging_teleop_with_a_still_hand_moves_nothing(tmp_path, monkeypatch):
    sc = _scenario(
        tmp_path,
        [
            "0,0,0,0,0,0,0,1,0,none",
            "0.2,0,0,0,0,0,0,1,0,teleop",
            "0.6,0,0,0,0,0,0,1,0,none",
            "0.8,0,0,0,0,0,0,1,0,teleop",
        ],
        1.0,
    )
    rec = tmp_path / "r.mcap"
    frozen, collects = [], []
    real_collect = gc.collect
    monkeypatch.setattr(gc, "collect", lambda *a: collects.append(a) or real_collect(*a))
    summary, _ = run_scenario(
        sc, record=rec, progress=lambda t: frozen.append(gc.get_freeze_count())
    )
    # the loop runs on a frozen heap (the world and models built before it are not traversed
    # by the collector: a full collection of them stopped the drivers' threads for 130–280 ms)
    assert frozen and min(frozen) > 10_000
    # and no full collection before it: with devices streaming, that is the very pause (on
    # the emulated platform, 100 ms before the first tick: the arm's feedback was stale)
    assert collects == []
    assert gc.get_freeze_count() == 0  # unfrozen after
    cmds = np.array(
        [m.data["arm_rad"] + m.data["snake_rad"] for m in read_recording(rec).topic("/command")]
    )
    # through two engagements and a release the commanded joints stay where they were
    assert np.abs(cmds - cmds[0]).max() < 1e-9
    assert summary.mode_seconds["teleop"] == pytest.approx(0.6, abs=0.002)


def test_hand_to_the_right_moves_the_view_to_the_right(tmp_path):
    """Monitor x (the image's right) → the tip moves along +x of the camera frame at the press."""
    sc = _scenario(
        tmp_path,
        [
            "0,0,0,0,0,0,0,1,0,none",
            "0.1,0,0,0,0,0,0,1,0,teleop",
            "1.1,0.02,0,0,0,0,0,1,0,teleop",
            "1.5,0.02,0,0,0,0,0,1,0,teleop",
        ],
        1.5,
    )
    rec = tmp_path / "r.mcap"
    run_scenario(sc, record=rec)
    tip = read_recording(rec).topic("/tip")
    p0 = np.array(tip[5].data["actual_m"])
    p1 = np.array(tip[-1].data["actual_m"])
    from i2snake.config.placement import load_placement
    from i2snake.config.platform import load_platform
    from i2snake.model.snake import SnakeModel

    T_base = load_placement("ent").rcm.frame()
    T_base[:3, 3] += -0.20 * T_base[:3, 2]
    R_cam = (T_base @ SnakeModel(load_platform().snake).frame_pose(np.zeros(7), "camera"))[:3, :3]
    d_cam = R_cam.T @ (p1 - p0)
    assert d_cam[0] == pytest.approx(0.5 * 0.02, abs=0.5e-3)  # scaled, to the image's right
    assert abs(d_cam[1]) < 0.5e-3 and abs(d_cam[2]) < 0.5e-3


def test_stale_master_holds_then_reengages_without_a_jump(tmp_path):
    sc = _scenario(
        tmp_path,
        ["0,0,0,0,0,0,0,1,0,none", "0.1,0,0,0,0,0,0,1,0,teleop", "2.0,0,0,0.1,0,0,0,1,0,teleop"],
        2.0,
    )
    rec = tmp_path / "r.mcap"
    summary, _ = run_scenario(sc, record=rec, master_dropout=(0.8, 1.2))
    assert any(e["kind"] == "hold" and "stale master" in e["text"] for e in summary.events)
    r = read_recording(rec)
    cmd = {round(m.t, 3): np.array(m.data["arm_rad"]) for m in r.topic("/command")}
    # while the master is silent (it goes stale 50 ms after its last sample) nothing moves
    held = [cmd[t] for t in sorted(cmd) if 0.86 <= t <= 1.19]
    assert len(held) > 20 and np.abs(np.array(held) - held[0]).max() < 1e-12
    # afterwards it moves again, and every step stays within one tick of the velocity limits
    assert np.abs(cmd[1.9] - held[-1]).max() > 1e-4
    steps = np.abs(np.diff(np.array([cmd[t] for t in sorted(cmd)]), axis=0)).max(axis=0)
    assert np.all(steps <= np.radians([85, 85, 100, 75, 130, 135, 135]) * 0.01 + 1e-12)


def _hand_right(tmp_path, t_end: float, duration: float):
    """Teleop with the hand moving 0.3 m to the right from 0.1 s to ``t_end`` (scale 1)."""
    rows = [
        "0,0,0,0,0,0,0,1,0,none",
        "0.1,0,0,0,0,0,0,1,0,teleop",
        f"{t_end},0.3,0,0,0,0,0,1,0,teleop",
        f"{duration},0.3,0,0,0,0,0,1,0,teleop",
    ]
    rec = tmp_path / "r.mcap"
    summary, _ = run_scenario(_scenario(tmp_path, rows, duration, scale=1.0), record=rec)
    tip = {round(m.t, 2): np.array(m.data["actual_m"]) for m in read_recording(rec).topic("/tip")}
    return summary, tip


def test_a_target_out_of_reach_holds_instead_of_wandering(tmp_path):
    """The hand walks the target 0.3 m to the right at 37 mm/s (the tip can follow): beyond
    what the sections and the insertion reach from the mouth.  Before, the IK went on moving
    the arm's redundancy towards it; the tip drifted 270 mm in all.  Now the IK's tip leaving
    its command holds the platform (and the mapping re-engages from where it stands).

    The hold repeats with every re-engagement while the hand pushes on (every 60 ms, 27 times
    here); it is said at most once a second, with the repeats between counted."""
    from i2snake.runtime.teleop import HOLD_REPEAT_QUIET

    summary, tip = _hand_right(tmp_path, 8.1, 10.0)
    said = [e for e in summary.events if "target out of reach" in e["text"]]
    assert said, summary.events
    assert all(b["t"] - a["t"] >= HOLD_REPEAT_QUIET for a, b in itertools.pairwise(said))
    assert summary.holds > 2 * len(said), (summary.holds, said)  # the repeats are counted
    assert any("times more in the" in e["text"] for e in said[1:]), said
    after = [t for t in sorted(tip) if t >= 8.4]  # the hand is still from 8.1 s
    travel = max(np.linalg.norm(tip[t] - tip[after[0]]) for t in after)
    assert len(after) > 100 and travel < 1e-4


def test_a_tip_stuck_short_of_a_still_command_settles_instead_of_swinging(tmp_path):
    """The hand pitches the target 2.5 rad about the tracker's x at 0.5 rad/s, past what the
    sections can bend (two on their limits), and stops at 5.1 s.  The IK was left short of
    the command at a saddle of the snake's reach (0.67 mm with the IK's default damping, 1.9
    mm with the loop's); it crept out of it and 1.2 s after the hand had stopped swung the
    yaw joints 0.41 rad (1.5 rad/s) to close the rest.  Now a command the IK stays short of
    for SETTLE_TIME gives way to the reached tip: the master slips, an event says so, and
    nothing moves after."""
    from i2snake.runtime.teleop import SETTLE_TIME

    rows = ["0,0,0,0,0,0,0,1,0,none", "0.1,0,0,0,0,0,0,1,0,teleop"]
    for k in range(1, 11):  # (rows 0.25 rad apart: each interpolated the short way)
        a = 0.25 * k
        rows.append(f"{0.1 + 0.5 * k:.2f},0,0,0,{np.sin(a / 2)},0,0,{np.cos(a / 2)},0,teleop")
    rows.append(f"6.9,0,0,0,{np.sin(1.25)},0,0,{np.cos(1.25)},0,teleop")
    rec = tmp_path / "r.mcap"
    summary, _ = run_scenario(_scenario(tmp_path, rows, 6.9, scale=1.0), record=rec)
    settled = [e for e in summary.events if "the tip settles" in e["text"]]
    assert len(settled) == 1 and 5.1 < settled[0]["t"] < 5.1 + 2 * SETTLE_TIME, summary.events
    cmd = np.array(
        [
            m.data["arm_rad"] + m.data["snake_rad"]
            for m in read_recording(rec).topic("/command")
            if m.t >= 5.1 + 2 * SETTLE_TIME
        ]
    )
    assert len(cmd) > 100 and np.abs(cmd - cmd[0]).max() < 1e-9, np.abs(cmd - cmd[0]).max()


def test_tracker_noise_at_the_edge_of_the_reach_does_not_wander_the_sections(tmp_path):
    """As above, the tip pitched to the sections' limits, then the hand held still with the
    EM tracker's noise (0.2 mm, 1 mrad per sample at 100 Hz) for 3 s.  With the IK's own
    damping (IK_VIRTUAL_DAMPING's note) the saddle was nearly undamped and the noise drove
    the yaw sections 1.2 rad while the tip stood within the noise; the loop's damping keeps
    them within 0.02 rad."""
    rng = np.random.default_rng(0)
    rows = ["0,0,0,0,0,0,0,1,0,none", "0.1,0,0,0,0,0,0,1,0,teleop"]
    for k in range(1, 11):
        a = 0.25 * k
        rows.append(f"{0.1 + 0.5 * k:.2f},0,0,0,{np.sin(a / 2)},0,0,{np.cos(a / 2)},0,teleop")
    for i in range(300):
        x, y, z = rng.normal(0.0, 2e-4, 3)
        a = 2.5 + rng.normal(0.0, 1e-3)
        rows.append(
            f"{5.11 + 0.01 * i:.2f},{x},{y},{z},{np.sin(a / 2)},0,0,{np.cos(a / 2)},0,teleop"
        )
    rec = tmp_path / "r.mcap"
    run_scenario(_scenario(tmp_path, rows, 8.1, scale=1.0), record=rec)
    snake = np.array(
        [m.data["snake_rad"] for m in read_recording(rec).topic("/command") if m.t >= 5.2]
    )
    assert len(snake) > 250 and np.abs(snake - snake[0]).max() < 0.02, np.abs(
        snake - snake[0]
    ).max()


def test_a_tracker_jump_clutches_out_and_the_target_does_not_follow(tmp_path):
    """The tracker reports a 0.3 m step between two 100 Hz samples (30 m/s): a glitch, not
    a hand.  Before, the target followed it; now the mapping clutches out and re-engages."""
    sc = _scenario(
        tmp_path,
        [
            "0,0,0,0,0,0,0,1,0,none",
            "0.1,0,0,0,0,0,0,1,0,teleop",
            "0.5,0,0,0,0,0,0,1,0,teleop",
            "0.51,0,0,0.3,0,0,0,1,0,teleop",
            "1.5,0,0,0.3,0,0,0,1,0,teleop",
        ],
        1.5,
        start=-0.10,
    )
    rec = tmp_path / "r.mcap"
    summary, _ = run_scenario(sc, record=rec)
    assert any("master jumped 300 mm" in e["text"] for e in summary.events), summary.events
    cmd = np.array(
        [m.data["arm_rad"] + m.data["snake_rad"] for m in read_recording(rec).topic("/command")]
    )
    assert np.abs(cmd - cmd[0]).max() < 1e-9


def test_a_tracker_orientation_jump_clutches_out_and_the_target_does_not_turn(tmp_path):
    """The tracker's orientation steps by 90° about z within 1 ms, the hand's position still
    (157 rad/s between two 100 Hz samples): a glitch, not a hand.  Before, only the position
    was checked and the snake rolled 1.571 rad after it; now the mapping clutches out."""
    q = "0,0,0.7071068,0.7071068"
    sc = _scenario(
        tmp_path,
        [
            "0,0,0,0,0,0,0,1,0,none",
            "0.2,0,0,0,0,0,0,1,0,teleop",
            "0.5,0,0,0,0,0,0,1,0,teleop",
            f"0.501,0,0,0,{q},0,teleop",
            f"1.5,0,0,0,{q},0,teleop",
        ],
        1.5,
    )
    rec = tmp_path / "r.mcap"
    summary, _ = run_scenario(sc, record=rec)
    assert any("master turned 90°" in e["text"] for e in summary.events), summary.events
    cmd = np.array(
        [m.data["arm_rad"] + m.data["snake_rad"] for m in read_recording(rec).topic("/command")]
    )
    assert np.abs(cmd - cmd[0]).max() < 1e-9


@pytest.mark.parametrize("gap", ["stale F/T", "arm refused"])
def test_a_hold_in_global_positioning_restarts_the_admittance_at_rest(tmp_path, monkeypatch, gap):
    """From 0.6 to 0.9 s the F/T goes stale, or the arm's link drops to POOR (it refuses
    commands), while the arm slides under a push that ends at 0.86 s.  When the gap ends
    there is no force: the arm must not move.  Before, the admittance kept the velocity it
    had (or went on integrating while the arm was held) and the arm lurched 9–40 mm after
    the user had let go."""
    import i2snake.sim.devices as D
    from i2snake.backends.base import ArmSession, LinkQuality, StaleData

    if gap == "stale F/T":
        read_block = D.SimForceSensor.read_block

        def stale_read(self, max_samples):
            if 0.6 <= self.world.t < 0.9:
                raise StaleData("sim F/T", 0.2, 0.1)
            return read_block(self, max_samples)

        monkeypatch.setattr(D.SimForceSensor, "read_block", stale_read)
    else:

        def link(self):
            poor = 0.6 <= self.world.t < 0.9
            q = LinkQuality.POOR if poor else LinkQuality.EXCELLENT
            return self.world.t, ArmSession.COMMANDING_ACTIVE, q

        monkeypatch.setattr(D.SimArm, "_link_state", link)
    (tmp_path / "m.csv").write_text(
        "t,x,y,z,qx,qy,qz,qw,grip,pedal\n0,0,0,0,0,0,0,1,0,none\n0.2,0,0,0,0,0,0,1,0,global\n"
        "1.5,0,0,0,0,0,0,1,0,global\n"
    )
    (tmp_path / "w.csv").write_text(
        "t,fx,fy,fz,tx,ty,tz\n0,0,0,0,0,0,0\n0.3,0,0,0,0,0,0\n0.35,0,0,1.5,0,0,0\n"
        "0.85,0,0,1.5,0,0,0\n0.86,0,0,0,0,0,0\n1.5,0,0,0,0,0,0\n"
    )
    (tmp_path / "s.yaml").write_text(
        "scenario:\n  name: t\n  master: m.csv\n  wrench: w.csv\n  phantom: false\n"
        "  duration: 1.5\n  start: {insertion: -0.45}\n"
    )
    rec = tmp_path / "r.mcap"
    summary, _ = run_scenario(load_scenario(tmp_path / "s.yaml"), record=rec)
    assert any(gap in e["text"] for e in summary.events), summary.events
    cmd = {
        round(m.t, 2): np.array(m.data["arm_rad"]) for m in read_recording(rec).topic("/command")
    }
    assert np.abs(cmd[0.55] - cmd[0.35]).max() > 1e-3  # it slid under the push
    # (while the arm refuses, the command follows it where its controller holds it: the
    # simulated servo, its set-points stopped mid-slide, comes to rest 1.5e-4 rad on)
    assert np.abs(cmd[0.62] - cmd[0.6]).max() < 1e-3
    after = np.array([cmd[t] for t in sorted(cmd) if t >= 0.62])
    assert len(after) > 80 and np.abs(after - after[0]).max() < 1e-9


def test_free_space_tracking_with_an_ideal_transmission(tmp_path):
    sc = _scenario(
        tmp_path,
        [
            "0,0,0,0,0,0,0,1,0,none",
            "0.2,0,0,0,0,0,0,1,0,teleop",
            "2.2,0.02,-0.02,0.06,0,0,0,1,0,teleop",
            "2.6,0.02,-0.02,0.06,0,0,0,1,0,teleop",
        ],
        2.6,
    )
    summary, _ = run_scenario(sc)
    assert summary.tip_tracking_error_max_m < 2e-3
    assert summary.rcm_error_max_m < 1e-3


def test_replay_reproduces_a_recording(tmp_path):
    sc = load_scenario(scenarios_dir() / "global_positioning.yaml")
    sc = dataclasses.replace(sc, duration=1.2)
    rec = tmp_path / "gp.mcap"
    run_scenario(sc, record=rec)
    report = replay_recording(rec)
    assert report["samples"] >= 100
    assert report["tip_deviation_max_m"] == 0.0  # the simulator is deterministic
    # the tip camera is in the recording as Foxglove JPEG images, at a reduced rate
    import base64
    import io

    from PIL import Image

    frames = read_recording(rec).topic("/camera")
    assert 4 <= len(frames) <= 8  # 5 Hz over 1.2 s
    img = Image.open(io.BytesIO(base64.b64decode(frames[-1].data["data"])))
    assert img.format == "JPEG" and img.size == (640, 480)


def test_the_trackers_noise_reaches_the_loop_and_its_replay_sees_the_same(tmp_path):
    """The paper's trakSTAR precision, 1.4 mm, on a still hand: the loop reads the script
    plus noise of that σ, and a replay, drawing from the recorded seed, reads the same."""
    from i2snake.teleop.config import MasterNoise

    rows = ["0,0,0,0,0,0,0,1,0,none", "0.1,0,0,0,0,0,0,1,0,teleop", "2.1,0,0,0,0,0,0,1,0,teleop"]
    sc = dataclasses.replace(
        _scenario(tmp_path, rows, 2.1), master_noise=MasterNoise(position=1.4e-3), seed=5
    )
    rec = tmp_path / "noisy.mcap"
    summary, _ = run_scenario(sc, record=rec)
    assert summary.fault == ""
    p = np.array(
        [np.array(m.data["T_tracker_master"])[:3, 3] for m in read_recording(rec).topic("/master")]
    )
    assert len(p) >= 200
    np.testing.assert_allclose(p.std(axis=0), 1.4e-3, rtol=0.2)
    assert np.abs(p.mean(axis=0)).max() < 0.4e-3
    report = replay_recording(rec)
    assert report["samples"] >= 100 and report["tip_deviation_max_m"] == 0.0


def test_simulate_cli_exit_code_and_junit(tmp_path):
    sc_dir = tmp_path / "sc"
    sc_dir.mkdir()
    (sc_dir / "m.csv").write_text(
        "t,x,y,z,qx,qy,qz,qw,grip,pedal\n0,0,0,0,0,0,0,1,0,none\n0.3,0,0,0,0,0,0,1,0,none\n"
    )
    (sc_dir / "s.yaml").write_text(
        "scenario:\n  name: impossible\n  master: m.csv\n  phantom: false\n  duration: 0.3\n"
        "  criteria: {elbow_travel_min: 0.5}\n"
    )
    junit = tmp_path / "r.xml"
    res = CliRunner().invoke(
        main, ["simulate", str(sc_dir / "s.yaml"), "--json", "--junit", str(junit)]
    )
    assert res.exit_code == 1
    doc = json.loads(res.stdout)
    assert doc["passed"] is False and doc["criteria"][0]["name"] == "elbow_travel_m"
    assert doc["criteria"][0]["bound"] == "min"  # a minimum: 'limit 0.5' alone did not say
    # no teleop or nullspace mode ran: their measures are null, not the 0 they started at
    s = doc["summary"]
    assert s["tip_tracking_error_max_m"] is None and s["tip_tracking_error_mean_m"] is None
    assert s["rcm_error_max_m"] is None and s["ee_drift_nullspace_max_m"] is None
    assert s["elbow_travel_m"] is not None  # (measured in any mode)
    text = junit.read_text()
    assert 'failures="1"' in text and "elbow_travel_m" in text
    assert "wanted ≥ 0.5" in text
    import re
    import xml.etree.ElementTree as ET

    out = ET.parse(junit).getroot().find("system-out").text
    assert json.loads(out)["rcm_error_max_m"] is None  # JSON, not a Python dict's repr
    res = CliRunner().invoke(main, ["simulate", str(sc_dir / "s.yaml")])
    assert "not measured (no teleop mode)" in res.output
    assert re.search(r"elbow_travel_m\s*│\s*[0-9.e-]+\s*│\s*≥ 0\.5\s*│\s*FAIL", res.output)


@pytest.mark.parametrize(
    ("csv", "words"),
    [
        (
            "t,x,y,z,qx,qy,qz,qw,grip,pedal\n0,0,0,0,0,0,0,1,0,none\n1,0,0,0,0,0,0,1,0,brake\n",
            "column 'pedal'",
        ),
        ("t,x,y,z,qx,qy,qz,qw,grip,pedal\n0,0,0,0,0,0,0,1,0\n", "expected 10 values"),
    ],
)
def test_bad_scripts_are_one_line_errors(tmp_path, csv, words):
    (tmp_path / "m.csv").write_text(csv)
    (tmp_path / "s.yaml").write_text("scenario:\n  name: bad\n  master: m.csv\n  duration: 1.0\n")
    res = CliRunner().invoke(main, ["simulate", str(tmp_path / "s.yaml")])
    assert res.exit_code != 0 and words in res.output and "Traceback" not in res.output


def test_truncated_recording_is_replayed_as_far_as_it_goes(tmp_path):
    sc = dataclasses.replace(
        load_scenario(scenarios_dir() / "global_positioning.yaml"), duration=1.5
    )
    rec = tmp_path / "gp.mcap"
    run_scenario(sc, record=rec)
    data = rec.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 2 // 3])
    report = replay_recording(cut)
    assert report["truncated"] and report["samples"] >= 50
    assert report["tip_deviation_max_m"] == 0.0
    out = CliRunner().invoke(main, ["plot", str(cut), "--out", str(tmp_path / "plots")])
    assert out.exit_code == 0
    assert all(Path(p).stat().st_size > 1000 for p in out.output.split())


def test_a_recording_with_a_hole_is_replayed_around_it(tmp_path, caplog):
    """A damaged chunk in the middle of a recording: the samples after it are compared too,
    and the report (and the command's line) say what was lost and how many re-run samples
    fall in it, uncompared; plot draws the rest."""
    import io
    import struct

    from mcap.reader import make_reader

    sc = dataclasses.replace(
        load_scenario(scenarios_dir() / "global_positioning.yaml"), duration=1.5
    )
    rec = tmp_path / "gp.mcap"
    run_scenario(sc, record=rec)  # chunks: t=0, 0-1 s, 1-1.5 s (a flush per second)
    data = bytearray(rec.read_bytes())
    chunks = sorted(
        make_reader(io.BytesIO(bytes(data))).get_summary().chunk_indexes,
        key=lambda c: c.chunk_start_offset,
    )
    middle = chunks[1]
    assert struct.unpack_from("<I", data, middle.chunk_start_offset + 37)[0] == 4  # "zstd"
    data[middle.chunk_start_offset + 9 + 36 + 8 + middle.compressed_size // 2] ^= 0x01
    holed = tmp_path / "holed.mcap"
    holed.write_bytes(bytes(data))
    report = replay_recording(holed)
    assert not report["truncated"] and report["tip_deviation_max_m"] == 0.0
    (loss,) = report["losses"]
    assert loss["exact"] and (loss["t_start"], loss["t_end"]) == (
        middle.message_start_time * 1e-9,
        middle.message_end_time * 1e-9,
    )
    # the chunk after the hole is compared, the hole's 100 samples are not
    assert report["samples"] >= 50 and report["samples_lost"] >= 99
    assert report["samples"] + report["samples_lost"] == 150
    assert "the recording lost t=" in report["note"] and "not compared" in report["note"]
    with caplog.at_level("WARNING"):
        out = CliRunner().invoke(main, ["replay", str(holed)])
    assert out.exit_code == 0, out.output
    assert (
        f"({report['samples_lost']} re-run samples in the 1 stretch it lost are not compared)"
        in out.output
    )
    assert "recording is corrupt: lost" in caplog.text
    out = CliRunner().invoke(main, ["plot", str(holed), "--out", str(tmp_path / "plots")])
    assert out.exit_code == 0, out.output
    assert all(Path(p).stat().st_size > 1000 for p in out.output.split())


def test_master_switched_to_an_instrument(tmp_path):
    """The left instrument follows the hand in the camera frame; the grip opens the grasper;
    the snake and the arm hold."""
    csv = tmp_path / "m.csv"
    csv.write_text(
        "t,x,y,z,qx,qy,qz,qw,grip,pedal\n0,0,0,0,0,0,0,1,0,none\n0.1,0,0,0,0,0,0,1,0,teleop\n"
        "1.1,0.01,0,0,0,0,0,1,0.6,teleop\n1.6,0.01,0,0,0,0,0,1,0.6,teleop\n"
    )
    yml = tmp_path / "s.yaml"
    yml.write_text(
        "scenario:\n  name: t\n  master: m.csv\n  phantom: false\n  ideal_transmission: true\n"
        "  target: instrument_left\n  duration: 1.6\n  start: {insertion: -0.20}\n  teleop: {scale: 0.5}\n"
    )
    rec = tmp_path / "r.mcap"
    summary, _ = run_scenario(load_scenario(yml), record=rec)
    assert summary.tip_tracking_error_max_m < 3e-3
    cmds = read_recording(rec).topic("/command")
    first, last = np.array(cmds[0].data["arm_rad"]), np.array(cmds[-1].data["arm_rad"])
    assert np.abs(last - first).max() < 1e-9  # the arm holds while an instrument is driven
    assert np.abs(np.array(cmds[-1].data["snake_rad"])).max() < 1e-9
    assert any(e["kind"] == "target" and "instrument_left" in e["text"] for e in summary.events)
    r = read_recording(rec)
    assert r.topic("/command")[-1].data["instruments_rad"]["instrument_left"][5] == pytest.approx(
        0.6
    )
    tips = r.topic("/instrument_tip")
    p0, p1 = np.array(tips[0].data["actual_m"]), np.array(tips[-1].data["actual_m"])
    from i2snake.config.placement import load_placement
    from i2snake.config.platform import load_platform
    from i2snake.model.snake import SnakeModel

    T_base = load_placement("ent").rcm.frame()
    T_base[:3, 3] += -0.20 * T_base[:3, 2]
    R_cam = (T_base @ SnakeModel(load_platform().snake).frame_pose(np.zeros(7), "camera"))[:3, :3]
    d = R_cam.T @ (p1 - p0)
    assert d[0] == pytest.approx(0.005, abs=1e-3)  # 1 cm of hand × 0.5, to the image's right
    assert abs(d[1]) < 1e-3


def _instrument_scenario(tmp_path, rows, duration):
    """A free-space, ideal-transmission scenario with the master on the left instrument."""
    (tmp_path / "m.csv").write_text("t,x,y,z,qx,qy,qz,qw,grip,pedal\n" + "\n".join(rows) + "\n")
    yml = tmp_path / "s.yaml"
    yml.write_text(
        "scenario:\n  name: t\n  master: m.csv\n  phantom: false\n  ideal_transmission: true\n"
        f"  target: instrument_left\n  duration: {duration}\n  start: {{insertion: -0.20}}\n"
        "  teleop: {scale: 0.5}\n"
    )
    return load_scenario(yml)


def _instrument_commands(rec):
    r = read_recording(rec)
    cmd = r.topic("/command")
    t = np.array([m.t for m in cmd])
    q = np.array([m.data["instruments_rad"]["instrument_left"] for m in cmd], dtype=float)
    truth = np.array(
        [m.data["instruments_rad"]["instrument_left"][:6] for m in r.topic("/ground_truth")],
        dtype=float,
    )
    return r, t, q, truth


def test_a_quick_grip_is_rate_limited_and_never_freezes_the_instrument(tmp_path):
    """The grip closes 0 → 0.8 rad in 0.1 s (8 rad/s; the grasper takes 3 rad/s) while the
    hand moves 10 mm.  Before, the grasper set-point was only clipped to its range: the device
    refused the whole command (hinges too) every 10 ms for as long as the grip was held (449
    refusals in 4.5 s), and the commanded hinges ran 0.785 rad from the instrument, which
    stood still.  Now the set-point ramps at the grasper's speed and every command is taken."""
    rows = [
        "0,0,0,0,0,0,0,1,0,none",
        "0.1,0,0,0,0,0,0,1,0,teleop",
        "0.5,0,0,0,0,0,0,1,0,teleop",
        "0.6,0,0,0,0,0,0,1,0.8,teleop",
        "1.0,0.01,0,0,0,0,0,1,0.8,teleop",
        "1.4,0.01,0,0,0,0,0,1,0.8,teleop",
        "1.5,0.01,0,0,0,0,0,1,0,teleop",
        "1.9,0.01,0,0,0,0,0,1,0,teleop",
    ]
    rec = tmp_path / "r.mcap"
    summary, _ = run_scenario(_instrument_scenario(tmp_path, rows, 1.9), record=rec)
    assert not [e for e in summary.events if "refused" in e["text"]], summary.events
    assert summary.limit_violations == 0 and summary.holds == 0
    _, t, q, truth = _instrument_commands(rec)
    assert np.abs(np.diff(q[:, 5])).max() <= 3.0 * 0.01 + 1e-9  # the grasper's speed
    assert q[np.searchsorted(t, 1.2), 5] == pytest.approx(0.8)  # closed, then open again
    assert q[-1, 5] == pytest.approx(0.0)
    # the instrument follows its command: the hinges moved with the hand
    assert np.abs(q[-1, :5] - q[0, :5]).max() > 0.05
    assert np.abs(truth[-1] - q[-1]).max() < 2e-3


def test_a_refused_instrument_command_holds_at_the_last_accepted_set_point(tmp_path, monkeypatch):
    """The left instrument refuses every command from 0.5 to 0.7 s while the hand moves it.
    Before, the runtime's command went on with the hand (a limit count, no hold) and the next
    command, now far from the last accepted, was refused too.  Now the command stays at the
    set-point the device last took (one hold event), the master re-engages from there, and
    the instrument takes commands again."""
    import i2snake.sim.devices as D
    from i2snake.errors import NotWithinLimits

    command = D.SimInstrument.command

    def refusing(self, position):
        if self.instrument == "instrument_left" and 0.5 <= self.world.t < 0.7:
            raise NotWithinLimits("instrument_left_hinge_1", 9.0, -1.0, 1.0)
        return command(self, position)

    monkeypatch.setattr(D.SimInstrument, "command", refusing)
    rows = [
        "0,0,0,0,0,0,0,1,0,none",
        "0.1,0,0,0,0,0,0,1,0,teleop",
        "1.1,0.01,0,0,0,0,0,1,0,teleop",
        "1.5,0.01,0,0,0,0,0,1,0,teleop",
    ]
    rec = tmp_path / "r.mcap"
    summary, _ = run_scenario(_instrument_scenario(tmp_path, rows, 1.5), record=rec)
    refused = [e for e in summary.events if "instrument_left refused" in e["text"]]
    assert len(refused) == 1 and refused[0]["kind"] == "hold", summary.events
    assert any("accepts commands again" in e["text"] for e in summary.events)
    _, t, q, truth = _instrument_commands(rec)
    during = q[(t >= 0.5) & (t < 0.7)]
    assert len(during) > 15 and np.abs(during - q[np.searchsorted(t, 0.49)]).max() < 1e-12
    assert np.abs(q[-1, :5] - during[0, :5]).max() > 0.02  # it moves on afterwards
    assert np.abs(truth[-1] - q[-1]).max() < 2e-3


def test_an_instrument_target_out_of_reach_holds_and_the_joints_stay(tmp_path):
    """The hand moves 0.1 m sideways (50 mm at scale 0.5), far beyond what the instrument's
    hinges reach, and stays still.  Before, the tip_error_max hold applied only to the snake:
    the command ended 37 mm from the instrument's tip with no hold or event, and with the
    hand still the instrument's joints crept on (0.11 rad in 2–6 s).  Now the instrument
    holds, the mapping re-engages from where it is, and nothing moves once the hand is still."""
    rows = [
        "0,0,0,0,0,0,0,1,0,none",
        "0.2,0,0,0,0,0,0,1,0,teleop",
        "0.3,0,0,0,0,0,0,1,0,teleop",
        "0.5,0.1,0,0,0,0,0,1,0,teleop",
        "3.0,0.1,0,0,0,0,0,1,0,teleop",
    ]
    rec = tmp_path / "r.mcap"
    summary, _ = run_scenario(_instrument_scenario(tmp_path, rows, 3.0), record=rec)
    assert any(
        e["kind"] == "hold" and "target out of reach: the instrument_left tip" in e["text"]
        for e in summary.events
    ), summary.events
    r, t, q, _ = _instrument_commands(rec)
    still = q[t >= 1.0, :5]
    assert len(still) > 150 and np.abs(still - still[0]).max() < 1e-6  # (before: 0.11 rad)
    desired = np.array(r.topic("/tip")[-1].data["desired_m"])
    actual = np.array(r.topic("/instrument_tip")[-1].data["actual_m"])
    assert np.linalg.norm(actual - desired) < 0.5e-3


@pytest.mark.parametrize(
    ("pedal", "push", "start"),
    [("global", "0,0,1.5,0,0,0.2", -0.45), ("nullspace", "-3.9672,-0.0065,0.511,0,0,0", -0.03)],
)
def test_saturated_ft_is_never_integrated_the_platform_holds(tmp_path, pedal, push, start):
    """A reading beyond the sensing range (here |τz| 5 N·m > 4 N·m) in a hands-on mode: the
    arm command stands still until the reading is back in range, with an event each way."""
    (tmp_path / "m.csv").write_text(
        "t,x,y,z,qx,qy,qz,qw,grip,pedal\n"
        f"0,0,0,0,0,0,0,1,0,none\n0.1,0,0,0,0,0,0,1,0,{pedal}\n1.3,0,0,0,0,0,0,1,0,{pedal}\n"
    )
    sat = push.rsplit(",", 1)[0] + ",5.0"
    (tmp_path / "w.csv").write_text(
        "t,fx,fy,fz,tx,ty,tz\n0,0,0,0,0,0,0\n0.1,0,0,0,0,0,0\n"
        f"0.15,{push}\n0.6,{push}\n0.601,{sat}\n0.9,{sat}\n0.901,{push}\n1.3,{push}\n"
    )
    (tmp_path / "s.yaml").write_text(
        "scenario:\n  name: sat\n  master: m.csv\n  wrench: w.csv\n  phantom: false\n"
        f"  duration: 1.3\n  start: {{insertion: {start}}}\n  teleop: {{nullspace_gain: 0.3}}\n"
    )
    rec = tmp_path / "r.mcap"
    summary, _ = run_scenario(load_scenario(tmp_path / "s.yaml"), record=rec)
    texts = [e["text"] for e in summary.events]
    assert any("F/T saturated" in t and f"{pedal} mode holds" in t for t in texts), texts
    assert any("F/T back within its range" in t for t in texts), texts
    cmd = {
        round(m.t, 2): np.array(m.data["arm_rad"]) for m in read_recording(rec).topic("/command")
    }
    held = np.array([cmd[t] for t in sorted(cmd) if 0.61 <= t <= 0.9])
    assert len(held) >= 25 and np.abs(held - held[0]).max() == 0.0
    # it moved before, and moves again after
    assert np.abs(cmd[0.6] - cmd[0.3]).max() > 1e-4
    assert np.abs(cmd[1.29] - held[-1]).max() > 1e-4


def test_ideal_transmission_lookback_tracks_the_command():
    """The issue's target on the retroflexed look back (tip at the 5 cm/s speed limit), with an
    ideal transmission: the control loop keeps the tip within 0.5 mm of the command and the
    shaft within 0.1 mm of the RCM.

    ``tip_tracking_error_fk_max_m`` is the tip of the measured arm joints and snake motors —
    what the runtime controls (and sees on hardware); ``tip_tracking_error_max_m`` the
    simulated tip itself (measured 0.16 mm: its joints move with their tendons).
    """
    sc = dataclasses.replace(
        load_scenario(scenarios_dir() / "lookback_free.yaml"), ideal_transmission=True
    )
    summary, _ = run_scenario(sc)
    assert summary.tip_bend_max_rad > 1.92  # it did look back
    assert summary.tip_tracking_error_fk_max_m < 0.5e-3
    assert summary.rcm_error_max_m < 0.1e-3
    assert summary.tip_tracking_error_max_m < 0.5e-3
    assert summary.limit_violations == 0


def test_replayed_tracker_poses_go_through_the_master_registration(tmp_path):
    """A script of tracker poses (a replayed EM master) with a calibration file: its master
    registration (tracker turned 90° about the monitor's z) maps tracker −y to image right."""
    from i2snake.calibration.files import Calibration, MasterSection, save_calibration

    T = np.eye(4)
    T[:3, :3] = [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
    calib = tmp_path / "calib.yaml"
    save_calibration(
        calib,
        Calibration(
            devices={"master": "trakstar-1"},
            master=MasterSection(
                date="2026-12-13T10:00:00Z", T_monitor_tracker=tuple(map(tuple, T))
            ),
        ),
    )
    sc = _scenario(
        tmp_path,
        [
            "0,0,0,0,0,0,0,1,0,none",
            "0.1,0,0,0,0,0,0,1,0,teleop",
            "1.1,0,-0.02,0,0,0,0,1,0,teleop",
            "1.5,0,-0.02,0,0,0,0,1,0,teleop",
        ],
        1.5,
    )
    rec = tmp_path / "r.mcap"
    run_scenario(sc, record=rec, calibration=calib)
    tip = read_recording(rec).topic("/tip")
    p0, p1 = np.array(tip[5].data["actual_m"]), np.array(tip[-1].data["actual_m"])
    from i2snake.config.placement import load_placement
    from i2snake.config.platform import load_platform
    from i2snake.model.snake import SnakeModel

    T_base = load_placement("ent").rcm.frame()
    T_base[:3, 3] += -0.20 * T_base[:3, 2]
    R_cam = (T_base @ SnakeModel(load_platform().snake).frame_pose(np.zeros(7), "camera"))[:3, :3]
    d_cam = R_cam.T @ (p1 - p0)
    assert d_cam[0] == pytest.approx(0.5 * 0.02, abs=0.5e-3)  # to the image's right
    assert abs(d_cam[1]) < 0.5e-3 and abs(d_cam[2]) < 0.5e-3


def test_the_simulators_own_master_registration_is_not_applied_to_a_run(tmp_path, caplog):
    """``calibrate master`` in sim registers its calibration rig's hidden tracker, which no
    run's master looks through.  Taken (a file made of every sim calibration), it turned the
    demo's insertion into the wall: tip 23 mm off, 2.4 N.  A run on such a file is the run
    without its registration; a file of sections no simulated run takes is refused."""
    import logging

    from i2snake.calibration.errors import CalibrationError
    from i2snake.calibration.files import (
        Calibration,
        HomingSection,
        MasterSection,
        save_calibration,
    )

    T = np.eye(4)
    T[:3, :3] = [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
    calib = tmp_path / "calib.yaml"
    master = MasterSection(date="2026-12-13T10:00:00Z", T_monitor_tracker=tuple(map(tuple, T)))
    save_calibration(calib, Calibration(devices={"master": "sim master"}, master=master))
    rows = [
        "0,0,0,0,0,0,0,1,0,none",
        "0.1,0,0,0,0,0,0,1,0,teleop",
        "1.1,0,-0.02,0,0,0,0,1,0,teleop",
    ]
    sc = _scenario(tmp_path, rows, 1.1)
    tips = []
    for cal in (None, calib):
        rec = tmp_path / f"r{len(tips)}.mcap"
        with caplog.at_level(logging.WARNING):
            run_scenario(sc, record=rec, calibration=cal)
        tips.append(read_recording(rec).field("/tip", "actual_m", 3))
    np.testing.assert_array_equal(tips[1], tips[0])
    assert "made on the simulator's master" in caplog.text
    save_calibration(
        calib,
        Calibration(
            devices={"snake": "sim snake motors"}, homing=HomingSection(date="d", offsets={})
        ),
    )
    with pytest.raises(CalibrationError, match=r"none of its sections.*it has homing"):
        run_scenario(sc, calibration=calib)


_COUNT_LOADS = """
import numba.core.dispatcher as D
from i2snake.resources import scenarios_dir
from i2snake.runtime import teleop as T
from i2snake.runtime.session import run_scenario
from i2snake.teleop.config import load_scenario

loads, in_tick = [], [False]
compile_for_args = D.Dispatcher._compile_for_args
def counted(self, *a, **k):
    if in_tick[0]:
        loads.append(self.py_func.__name__)
    return compile_for_args(self, *a, **k)
D.Dispatcher._compile_for_args = counted
tick = T.TeleopRuntime.tick
def timed_tick(self):
    in_tick[0] = True
    try:
        tick(self)
    finally:
        in_tick[0] = False
T.TeleopRuntime.tick = timed_tick
if WARM_UP is False:
    T.TeleopRuntime.warm_up = lambda self: None
run_scenario(load_scenario(scenarios_dir() / "demo.yaml"))
print(len(loads), sorted(set(loads)))
"""


@pytest.mark.parametrize("warm_up", [True, False])
def test_no_tick_loads_compiled_code(warm_up, tmp_path):
    """The first tick of each mode used to load its numba kernels from the cache (20–50 ms: a
    run of missed deadlines on the robot at the first pedal press); the runtime loads them
    before its loop.  A fresh interpreter, the demo through all three modes: no tick may
    load compiled code (and without the warm-up some do, so the count can fail)."""
    import subprocess
    import sys

    code = _COUNT_LOADS.replace("WARM_UP", repr(warm_up))
    out = (
        subprocess.run(
            [sys.executable, "-c", code],
            capture_output=True,
            text=True,
            timeout=300,
            check=True,
            cwd=tmp_path,  # (not a checkout: its i2snake/ would shadow the installed package)
        )
        .stdout.strip()
        .splitlines()[-1]
    )
    count = int(out.split()[0])
    if warm_up:
        assert count == 0, out
    else:
        assert count > 0, out


def test_a_null_space_recording_plots_the_papers_fig_8b_to_d(tmp_path):
    """``i2snake plot`` of a run that held the null-space pedal draws Fig. 8b–d as the run did
    it, from the recorded measured joints; its numbers are the run's own, which the runtime
    measured another way (the commanded joints' elbow, the simulator's tip each tick)."""
    from i2snake.recording.plots import read_nullspace_trace

    sc = dataclasses.replace(load_scenario(scenarios_dir() / "nullspace_elbow.yaml"), duration=3.0)
    rec = tmp_path / "ns.mcap"
    summary, _ = run_scenario(sc, record=rec)
    trace = read_nullspace_trace(rec)
    assert trace is not None and len(trace.episodes) == 1 and trace.note == ""
    assert summary.elbow_travel_m > 0.05
    assert abs(trace.elbow_travel_max_m - summary.elbow_travel_m) < 1e-3
    assert trace.tip_drift_max_m <= summary.ee_drift_nullspace_max_m + 1e-12
    assert trace.tip_drift_max_m < 1e-6  # the paper: < 10 µm
    inside = np.isfinite(trace.elbow_travel_m)
    travel = np.ptp(trace.q_arm[inside], axis=0)
    assert travel[3] < 1e-6 < travel[2]  # joint 4 cannot move (the paper's observation)
    out = CliRunner().invoke(main, ["plot", str(rec), "--out", str(tmp_path / "plots")])
    assert out.exit_code == 0, out.output
    names = [Path(p).name for p in out.output.split()]
    assert names[-2:] == ["nullspace.png", "timelapse_nullspace.png"]


def test_a_global_positioning_recording_plots_the_papers_fig_8a(tmp_path):
    """``i2snake plot`` of a hands-on push draws Fig. 8a as the run did it: the handle's speed
    from the recorded joints follows the admittance driven by the recorded force, and levels
    off at Eq. 11's (|F| − f_c)/f = (1.5 − 0.1)/8 m/s; below f_c it does not move."""
    from i2snake.recording.plots import read_global_trace

    rec = tmp_path / "gp.mcap"
    run_scenario(load_scenario(scenarios_dir() / "global_positioning.yaml"), record=rec)
    trace = read_global_trace(rec)
    assert trace is not None and len(trace.episodes) == 1 and trace.note == ""
    expected = (1.5 - 0.1) / 8.0
    assert abs(trace.speed_max_m_s - expected) < 5e-3 * expected
    assert abs(trace.model_speed_max_m_s - expected) < 5e-3 * expected
    a, b = trace.episodes[0]
    inside = (trace.t_arm >= a) & (trace.t_arm < b)
    known = np.isfinite(trace.model_speed_m_s)
    model = np.interp(trace.t_arm[inside], trace.t_model[known], trace.model_speed_m_s[known])
    diff = trace.speed_m_s[inside] - model
    assert np.sqrt(np.mean(diff**2)) < 0.02 * expected  # (1.1 %: the recording's 10 ms ZOH)
    assert np.abs(diff).max() < 0.08 * expected  # (4.9 %, where the force steps)
    pushed = np.linalg.norm(trace.force_n, axis=1) > 0.1
    first_push = trace.t_force[np.argmax(pushed)]
    # (the central difference reaches one recording period, 10 ms, ahead)
    still = inside & (trace.t_arm < first_push - 0.015)
    assert still.sum() >= 5 and np.nanmax(trace.speed_m_s[still]) < 1e-9
    out = CliRunner().invoke(main, ["plot", str(rec), "--out", str(tmp_path / "plots")])
    assert out.exit_code == 0, out.output
    assert "global.png" in [Path(p).name for p in out.output.split()]


@pytest.mark.parametrize("compensated", [True, False])
def test_a_payload_on_the_sensor_is_taken_out_at_every_orientation(tmp_path, compensated):
    """1.5 kg hang on the simulated sensor (the platform's ``mount.payload``).  In global
    positioning a hand twists the handle (0.1 N·m for 0.4 s) and lets go.  Taken out at the
    sensor's orientation, the weight leaves exactly the run without a payload; not taken out
    (the runtime told there is none), 14.7 N read as a push drive the arm away at once."""
    from i2snake.config.platform import Payload, load_platform
    from i2snake.runtime import teleop

    (tmp_path / "m.csv").write_text(
        "t,x,y,z,qx,qy,qz,qw,grip,pedal\n0,0,0,0,0,0,0,1,0,none\n0.1,0,0,0,0,0,0,1,0,global\n"
        "1.4,0,0,0,0,0,0,1,0,global\n"
    )
    (tmp_path / "w.csv").write_text(
        "t,fx,fy,fz,tx,ty,tz\n0,0,0,0,0,0,0\n0.2,0,0,0,0,0,0\n0.21,0,0,0,0.1,0,0\n"
        "0.6,0,0,0,0.1,0,0\n0.61,0,0,0,0,0,0\n1.4,0,0,0,0,0,0\n"
    )
    (tmp_path / "s.yaml").write_text(
        "scenario:\n  name: t\n  master: m.csv\n  wrench: w.csv\n  phantom: false\n"
        "  duration: 1.4\n  start: {insertion: -0.45}\n"
    )
    base = load_platform()
    heavy = dataclasses.replace(
        base,
        mount=dataclasses.replace(base.mount, payload=Payload(mass=1.5, com=(0.003, -0.002, 0.08))),
    )
    runs = {}
    for name, platform in (("none", base), ("heavy", heavy)):
        rec = tmp_path / f"{name}.mcap"
        if name == "heavy" and not compensated:  # the runtime is told there is no payload

            def blind(self, *a, init=teleop.TeleopRuntime.__init__, **k):
                init(self, *a, **{**k, "payload": (0.0, np.zeros(3))})

            with pytest.MonkeyPatch.context() as mp:
                mp.setattr(teleop.TeleopRuntime, "__init__", blind)
                run_scenario(load_scenario(tmp_path / "s.yaml"), record=rec, platform=platform)
        else:
            run_scenario(load_scenario(tmp_path / "s.yaml"), record=rec, platform=platform)
        runs[name] = read_recording(rec).field("/command", "arm_rad", 7)
    none, heavy_cmd = runs["none"], runs["heavy"]
    assert np.abs(none[-1] - none[0]).max() > 1e-2  # the twist moved the arm
    diff = np.abs(heavy_cmd - none).max()
    # at rest at the end (the last 0.3 s: 30 commands at the recording's 100 Hz)
    rest = np.abs(heavy_cmd[-30:] - heavy_cmd[-1]).max()
    if compensated:
        # the weight is taken out at the commanded orientation, the sensor reads it at the
        # true one, a few ms behind while the handle turns: 14.7 N × < 1 mrad, under f_c
        assert diff < 1e-4, diff
        assert rest < 1e-9, rest
    else:
        assert diff > 0.1, diff
        assert rest > 1e-3, rest


def test_global_positioning_stops_at_a_joint_limit_without_creeping_on(tmp_path):
    """A twist of the handle (0.3 N·m for 0.4 s) drives joint 6 onto its limit.  The
    admittance must stop where the handle got to: before, it ran on 11 mm past what the arm
    could reach, and after the hand let go the IK crept the other joints towards it (0.12 rad
    from 1.2 to 2 s, nobody at the handle)."""
    (tmp_path / "m.csv").write_text(
        "t,x,y,z,qx,qy,qz,qw,grip,pedal\n0,0,0,0,0,0,0,1,0,none\n0.1,0,0,0,0,0,0,1,0,global\n"
        "2.0,0,0,0,0,0,0,1,0,global\n"
    )
    (tmp_path / "w.csv").write_text(
        "t,fx,fy,fz,tx,ty,tz\n0,0,0,0,0,0,0\n0.2,0,0,0,0,0,0\n0.21,0,0,0,0.3,0,0\n"
        "0.6,0,0,0,0.3,0,0\n0.61,0,0,0,0,0,0\n2.0,0,0,0,0,0,0\n"
    )
    (tmp_path / "s.yaml").write_text(
        "scenario:\n  name: t\n  master: m.csv\n  wrench: w.csv\n  phantom: false\n"
        "  duration: 2.0\n  start: {insertion: -0.45}\n"
    )
    rec = tmp_path / "r.mcap"
    summary, _ = run_scenario(load_scenario(tmp_path / "s.yaml"), record=rec)
    stops = [e for e in summary.events if "on its limit" in e["text"]]
    assert len(stops) == 1 and "lbr_iiwa_joint_6" in stops[0]["text"], summary.events
    assert 0.4 < stops[0]["t"] < 0.61  # while the hand twists
    arm = read_recording(rec).field("/command", "arm_rad", 7)
    assert np.abs(arm[60] - arm[0]).max() > 0.1  # the twist moved it (0.6 s: 60 commands)
    late = arm[120:]  # from 1.2 s: the hand let go at 0.61 s
    assert np.abs(late - late[0]).max() < 1e-9, np.abs(late - late[0]).max()


@pytest.mark.parametrize("anti_windup", [True, False])
def test_global_positioning_at_the_edge_of_the_reach_stops_when_the_hand_lets_go(
    tmp_path, anti_windup
):
    """A 3 N push along the sensor's −z for 2.8 s takes the handle to where the arm can go no
    further that way (joint 4 at its speed limit first, then joint 6 on its limit), 34 mm from
    where it started.  The admittance gives way to where the handle got to, so when the hand
    lets go the arm stops within the admittance's own coasting (0.36 m/s × τ = 23 mm at most)
    and then holds.  Without the check the admittance ran 0.84 m ahead, the IK traded the
    handle's orientation for position to chase it, and after the release, nobody at the
    handle, the handle travelled 0.25 m and the arm 1.03 rad from 0.5 s after the release."""
    from i2snake.config.platform import load_platform
    from i2snake.model.iiwa import ArmModel
    from i2snake.runtime import teleop

    (tmp_path / "m.csv").write_text(
        "t,x,y,z,qx,qy,qz,qw,grip,pedal\n0,0,0,0,0,0,0,1,0,none\n0.1,0,0,0,0,0,0,1,0,global\n"
        "4.5,0,0,0,0,0,0,1,0,global\n"
    )
    (tmp_path / "w.csv").write_text(
        "t,fx,fy,fz,tx,ty,tz\n0,0,0,0,0,0,0\n0.2,0,0,0,0,0,0\n0.21,0,0,-3,0,0,0\n"
        "3.0,0,0,-3,0,0,0\n3.01,0,0,0,0,0,0\n4.5,0,0,0,0,0,0\n"
    )
    (tmp_path / "s.yaml").write_text(
        "scenario:\n  name: t\n  master: m.csv\n  wrench: w.csv\n  phantom: false\n"
        "  duration: 4.5\n  start: {insertion: -0.45}\n"
    )
    rec = tmp_path / "r.mcap"
    with pytest.MonkeyPatch.context() as mp:
        if not anti_windup:
            mp.setattr(teleop.TeleopRuntime, "_keep_within_reach", lambda *a: None)
        summary, _ = run_scenario(load_scenario(tmp_path / "s.yaml"), record=rec)
    arm = read_recording(rec).field("/command", "arm_rad", 7)  # 100 Hz
    model = ArmModel(load_platform())
    handle = np.array([model.frame_pose(q, "handle")[:3, 3] for q in arm])
    assert np.linalg.norm(handle - handle[0], axis=1).max() > 0.03  # the push moved it
    after = np.linalg.norm(handle[302:] - handle[301], axis=1).max()  # from the release
    late = np.abs(arm[350:] - arm[350]).max()  # from 0.5 s after it
    limits = [e["text"] for e in summary.events if e["kind"] == "limit"]
    if not anti_windup:
        assert after > 0.1 and late > 0.1 and not limits, (after, late, limits)
    else:
        assert after < 0.03, after
        assert late < 1e-9, late
        assert any("speed limit" in t for t in limits), limits
        assert any("on its limit" in t or "no further" in t for t in limits), limits


def _global_push(tmp_path, wrench, push, start=-0.45):
    """Global positioning with ``wrench`` (sensor frame) from 0.21 s for ``push`` s, then
    1 s with the hand off; returns the summary and the handle positions at 100 Hz."""
    from i2snake.config.platform import load_platform
    from i2snake.model.iiwa import ArmModel

    end = 0.21 + push
    w = ",".join(str(x) for x in wrench)
    (tmp_path / "m.csv").write_text(
        "t,x,y,z,qx,qy,qz,qw,grip,pedal\n0,0,0,0,0,0,0,1,0,none\n0.1,0,0,0,0,0,0,1,0,global\n"
        f"{end + 1.0},0,0,0,0,0,0,1,0,global\n"
    )
    (tmp_path / "w.csv").write_text(
        f"t,fx,fy,fz,tx,ty,tz\n0,0,0,0,0,0,0\n0.2,0,0,0,0,0,0\n0.21,{w}\n{end},{w}\n"
        f"{end + 0.01},0,0,0,0,0,0\n{end + 1.0},0,0,0,0,0,0\n"
    )
    (tmp_path / "s.yaml").write_text(
        "scenario:\n  name: t\n  master: m.csv\n  wrench: w.csv\n  phantom: false\n"
        f"  duration: {end + 1.0}\n  start: {{insertion: {start}}}\n"
    )
    rec = tmp_path / "r.mcap"
    summary, _ = run_scenario(load_scenario(tmp_path / "s.yaml"), record=rec)
    arm = read_recording(rec).field("/command", "arm_rad", 7)
    model = ArmModel(load_platform())
    return summary, [model.frame_pose(q, "handle") for q in arm]


def test_global_positioning_stops_at_the_edge_of_the_reach_and_holds(tmp_path):
    """A 3 N push along the sensor's y stretches the arm straight (the edge of its reach, no
    joint on a limit): the admittance stops there, an event says why, and the arm holds."""
    summary, H = _global_push(tmp_path, (0, 3, 0, 0, 0, 0), 2.8)
    texts = [e["text"] for e in summary.events if e["kind"] == "limit"]
    assert any("singular pose or the edge of its reach" in t for t in texts), texts
    p = np.array([h[:3, 3] for h in H])
    assert np.linalg.norm(p[350:] - p[350], axis=1).max() < 1e-9  # 0.5 s after the release


@pytest.mark.parametrize("anti_windup", [True, False])
def test_a_pure_twist_on_a_joint_limit_does_not_move_the_handle_sideways(tmp_path, anti_windup):
    """0.3 N·m about the sensor's x, no force, for 3 s: the handle turns until joint 6 meets
    its limit (1.87 s).  It must not translate: the one-iteration IK trades position for the
    orientation it cannot reach, and an anti-windup that adopted the reached pose whole
    (position included) took that trade for the hand's wish, so the handle went 129 mm
    sideways and coasted 6.5 mm more after the release (145 mm with no anti-windup at all).
    Giving way only along the admittance's own motion keeps it within the 0.5 mm tolerance."""
    from i2snake.runtime import teleop

    with pytest.MonkeyPatch.context() as mp:
        if not anti_windup:
            mp.setattr(teleop.TeleopRuntime, "_keep_within_reach", lambda *a: None)
        summary, H = _global_push(tmp_path, (0, 0, 0, 0.3, 0, 0), 3.0, start=-0.20)
    p = np.array([h[:3, 3] for h in H])
    moved = np.linalg.norm(p - p[0], axis=1).max()
    turned = np.linalg.norm(pin.log3(H[0][:3, :3].T @ H[-1][:3, :3]))
    assert turned > 0.4  # it turned (32° here)
    if anti_windup:
        assert moved < 1e-3, moved
        assert any("on its limit" in e["text"] for e in summary.events), summary.events
    else:
        assert moved > 0.05, moved


@pytest.mark.parametrize("stop", [True, False])
def test_pushed_into_the_patient_the_arm_stops_as_the_robots_collision_detection_does(
    tmp_path, stop
):
    """Global positioning, a 3 N push along the sensor's z for 4 s drives the platform into
    the head.  The sensor carries the handle alone, so the admittance never feels the
    contact; what stops the robot is its controller's collision detection.  The simulated
    arm does the same (``arm.collision_torque``, 30 N·m): it stops at the first contact
    (0.34 s: 305 N·m at joint 2 from 336 N on an instrument jaw), holds, and refuses every
    later command, so the runtime holds.  Without it (``collision_torque: null``) the
    runtime's own tracking check holds once the blocked arm is 0.03 rad from its command,
    the contacts by then at 1.3 kN; before either, the arm pushed on at its torque limits and
    the contacts summed to 56 kN."""
    from i2snake.config.platform import load_platform

    (tmp_path / "m.csv").write_text(
        "t,x,y,z,qx,qy,qz,qw,grip,pedal\n0,0,0,0,0,0,0,1,0,none\n0.1,0,0,0,0,0,0,1,0,global\n"
        "4.5,0,0,0,0,0,0,1,0,global\n"
    )
    (tmp_path / "w.csv").write_text(
        "t,fx,fy,fz,tx,ty,tz\n0,0,0,0,0,0,0\n0.2,0,0,0,0,0,0\n0.21,0,0,3,0,0,0\n"
        "4.2,0,0,3,0,0,0\n4.21,0,0,0,0,0,0\n4.5,0,0,0,0,0,0\n"
    )
    # (without the stop the run ends soon after the hold at 1.4 s: 1.2 s of kN contacts cost
    # a third of the 4.1 s)
    duration = 4.5 if stop else 1.6
    (tmp_path / "s.yaml").write_text(
        f"scenario:\n  name: t\n  master: m.csv\n  wrench: w.csv\n  duration: {duration}\n"
    )
    base = load_platform()
    platform = (
        base
        if stop
        else dataclasses.replace(base, arm=dataclasses.replace(base.arm, collision_torque=None))
    )
    rec = tmp_path / "r.mcap"
    summary, _ = run_scenario(load_scenario(tmp_path / "s.yaml"), record=rec, platform=platform)
    stops = [e for e in summary.events if "collision stop" in e["text"]]
    measured = read_recording(rec).field("/measured", "arm_rad", 7)  # 100 Hz
    if not stop:
        assert not stops, stops
        blocked = [e for e in summary.events if "blocked or not following" in e["text"]]
        assert blocked and summary.contact_force_max_n > 1e3, (blocked, summary)
        return
    assert len(stops) == 1 and stops[0]["kind"] == "hold", summary.events
    assert "beyond arm.collision_torque 30 N·m" in stops[0]["text"]
    t_stop = stops[0]["t"]
    assert 0.21 < t_stop < 1.0
    assert summary.contact_force_max_n < 1e3, summary.contact_force_max_n
    after = measured[int(t_stop * 100) + 5 :]  # from 50 ms after the stop: it holds
    assert np.abs(after - after[0]).max() < 1e-3, np.abs(after - after[0]).max()
    external = read_recording(rec).field("/measured", "arm_external_torque_nm", 7)
    assert np.abs(external[: int(t_stop * 100) - 5]).max() < 30.0  # (recorded at 100 Hz)
    assert np.abs(external).max() > 30.0


def test_a_hand_faster_than_the_tip_slips_instead_of_queueing_motion(tmp_path):
    """The master moves 0.3 m towards the monitor in 0.25 s (1.2 m/s, under the glitch limit;
    90 mm at the tip with scale 0.3) and stops.  The tip is limited to 5 cm/s: before, the goal
    was kept and the tip went on moving 60 mm for 1.6 s after the hand had stopped.  Now the
    goal leads the tip by at most TIP_LEAD_TIME of tip motion (5 mm): the master slips, an
    event says so, and the tip stops within 0.1 s of the hand."""
    from i2snake.runtime.teleop import TIP_LEAD_TIME

    (tmp_path / "m.csv").write_text(
        "t,x,y,z,qx,qy,qz,qw,grip,pedal\n0,0,0,0,0,0,0,1,0,none\n0.2,0,0,0,0,0,0,1,0,teleop\n"
        "0.5,0,0,0,0,0,0,1,0,teleop\n0.75,0,0,0.3,0,0,0,1,0,teleop\n"
        "3.0,0,0,0.3,0,0,0,1,0,teleop\n"
    )
    (tmp_path / "s.yaml").write_text(
        "scenario:\n  name: t\n  master: m.csv\n  phantom: false\n"
        "  ideal_transmission: true\n  duration: 3.0\n  start: {insertion: -0.20}\n"
    )
    rec = tmp_path / "r.mcap"
    summary, _ = run_scenario(load_scenario(tmp_path / "s.yaml"), record=rec)
    assert any("the master slips" in e["text"] for e in summary.events), summary.events
    msgs = read_recording(rec).topic("/tip")
    t = np.array([m.t for m in msgs])
    tip = np.array([m.data["actual_m"] for m in msgs])
    still = tip[t >= 0.75]
    after = np.linalg.norm(still - still[0], axis=1).max()
    assert np.linalg.norm(still[0] - tip[0]) > 5e-3  # it moved with the hand
    lead = TIP_LEAD_TIME * 0.05  # (the default safety.tip_speed_max)
    assert after < lead + 1e-3, after  # (3.8 mm; it was 60 mm)
    assert summary.holds == 0


def test_a_contact_above_the_safety_limit_is_an_event_once_per_contact(tmp_path, monkeypatch):
    """``safety.contact_force_max`` (5 N) was documented as a warning and never read.  Now a
    contact above it is one event naming the link, said again only after the force fell
    below half the limit (a contact that flickers around 5 N is one contact)."""
    from i2snake.runtime import session
    from i2snake.sim.world import Contact

    def force(self):
        t = self.world.t
        f = 7.0 if 0.2 <= t < 0.3 else 4.0 if 0.3 <= t < 0.35 else 6.0 if 0.35 <= t < 0.4 else 1.0
        f = 8.0 if 0.5 <= t < 0.6 else f
        c = Contact("snake_vertebra_07", "phantom", np.zeros(3), np.array([0, 0, 1.0]), f, 1e-4)
        return f, [c]

    monkeypatch.setattr(session.WorldObserver, "contact_force", force)
    (tmp_path / "m.csv").write_text(
        "t,x,y,z,qx,qy,qz,qw,grip,pedal\n0,0,0,0,0,0,0,1,0,none\n0.8,0,0,0,0,0,0,1,0,none\n"
    )
    (tmp_path / "s.yaml").write_text(
        "scenario:\n  name: t\n  master: m.csv\n  phantom: false\n  duration: 0.8\n"
        "  start: {insertion: -0.45}\n"
    )
    summary, _ = run_scenario(load_scenario(tmp_path / "s.yaml"))
    warns = [e for e in summary.events if e["kind"] == "contact"]
    assert [round(e["t"], 2) for e in warns] == [0.2, 0.5], warns
    assert "8.0 N on snake_vertebra_07" in warns[1]["text"] and "5 N" in warns[1]["text"]
    assert summary.contact_force_max_n == 8.0


def _arm_refusing(monkeypatch, t0: float, t1: float):
    """The simulated arm refuses every command from ``t0`` to ``t1`` [s] (as FRI does with
    its quality below GOOD); returns the calls of ``ClutchedMapping.engage`` by loop time."""
    import i2snake.sim.devices as D
    from i2snake.backends.base import BackendError
    from i2snake.teleop.mapping import ClutchedMapping

    command = D.SimArm.command
    engage = ClutchedMapping.engage
    engaged: list[float] = []
    world = {}

    def refusing(self, position):
        world["w"] = self.world
        if t0 <= self.world.t < t1:
            raise BackendError("test: FRI quality below GOOD")
        return command(self, position)

    def counting(self, *a, **kw):
        if "w" in world:
            engaged.append(world["w"].t)
        return engage(self, *a, **kw)

    monkeypatch.setattr(D.SimArm, "command", refusing)
    monkeypatch.setattr(ClutchedMapping, "engage", counting)
    return engaged


def test_while_the_arm_refuses_teleoperation_stays_clutched(tmp_path, monkeypatch):
    """The arm refuses commands from 0.5 to 0.7 s while the hand moves the tip.  Before, the
    mapping re-engaged every tick of the refusal and was released again by the refused
    command (engage/release alternating 200 times); now it stays clutched until the arm
    accepts, then engages once from where the platform stands."""
    engaged = _arm_refusing(monkeypatch, 0.5, 0.7)
    rows = [
        "0,0,0,0,0,0,0,1,0,none",
        "0.1,0,0,0,0,0,0,1,0,teleop",
        "1.2,0.02,0,0,0,0,0,1,0,teleop",
    ]
    summary, _ = run_scenario(_scenario(tmp_path, rows, 1.2, scale=1.0))
    refused = [e for e in summary.events if "arm refused the command" in e["text"]]
    again = [e for e in summary.events if "accepts commands again" in e["text"]]
    assert len(refused) == 1 and len(again) == 1, summary.events
    during = [t for t in engaged if 0.505 < t < 0.7]
    assert not during, (len(during), during[:5])
    assert any(0.7 <= t < 0.72 for t in engaged), engaged  # engages again once it accepts
    assert not summary.fault


def test_a_failure_restarting_the_mode_is_not_blamed_on_the_arm(tmp_path, monkeypatch):
    """When the arm accepts commands again the mode restarts from where it stands; a device
    read failing there (here: the snake motors, stale) used to be caught as the arm refusing again, so the
    "refused" and "accepts again" events alternated every tick.  Now it is what it is: the
    run's device fault, named, and the arm is said to have accepted once."""
    from i2snake.backends.base import StaleData
    from i2snake.runtime import teleop as T

    _arm_refusing(monkeypatch, 0.5, 0.7)

    start_mode = T.TeleopRuntime._start_mode

    def stale(self, mode):
        if self.clock.now() >= 0.69:  # (the restart after the refusal, not the first press)
            raise StaleData("snake motors", 0.2, 0.05)
        return start_mode(self, mode)

    monkeypatch.setattr(T.TeleopRuntime, "_start_mode", stale)
    rows = ["0,0,0,0,0,0,0,1,0,none", "0.1,0,0,0,0,0,0,1,0,teleop", "1.2,0,0,0,0,0,0,1,0,teleop"]
    summary, _ = run_scenario(_scenario(tmp_path, rows, 1.2, scale=1.0))
    refused = [e for e in summary.events if "arm refused the command" in e["text"]]
    assert len(refused) == 1, refused
    assert "snake motors: newest data is 200.0 ms old" in summary.fault, summary.fault


def test_a_tracker_flipping_between_two_poses_is_said_once_a_second(tmp_path):
    """An EM sensor flipping between two readings 0.3 m apart at every 100 Hz sample for
    1.5 s (a field distortion): each flip clutches out and the target never follows.  Before,
    each was an event, 150 of them; now the glitch hold is said at most once a second, the
    repeats counted in ``holds``."""
    from i2snake.runtime.teleop import HOLD_REPEAT_QUIET

    rows = ["0,0,0,0,0,0,0,1,0,none", "0.1,0,0,0,0,0,0,1,0,teleop"]
    rows += [f"{0.2 + 0.01 * i:.2f},{0.3 * (i % 2)},0,0,0,0,0,1,0,teleop" for i in range(151)]
    rows.append("2.0,0,0,0,0,0,0,1,0,teleop")
    rec = tmp_path / "r.mcap"
    summary, _ = run_scenario(_scenario(tmp_path, rows, 2.0, start=-0.10), record=rec)
    said = [e for e in summary.events if "master jumped" in e["text"]]
    assert 1 <= len(said) <= 1 + 1.5 / HOLD_REPEAT_QUIET, said
    assert summary.holds > 100, summary.holds  # every flip held
    cmd = np.array(
        [m.data["arm_rad"] + m.data["snake_rad"] for m in read_recording(rec).topic("/command")]
    )
    assert np.abs(cmd - cmd[0]).max() < 1e-9


def test_a_new_press_says_its_limit_again(tmp_path):
    """A 3 N push along the sensor's y holds the arm at the edge of its reach; the pedal is
    released and pressed again while the hand pushes on.  The new press meets the same edge
    and says so again: before, the first press's "said" flags outlived it (the admittance
    never came to rest between), and the second press met the edge in silence."""
    (tmp_path / "m.csv").write_text(
        "t,x,y,z,qx,qy,qz,qw,grip,pedal\n0,0,0,0,0,0,0,1,0,none\n0.1,0,0,0,0,0,0,1,0,global\n"
        "2.5,0,0,0,0,0,0,1,0,none\n2.6,0,0,0,0,0,0,1,0,global\n4.0,0,0,0,0,0,0,1,0,global\n"
    )
    (tmp_path / "w.csv").write_text(
        "t,fx,fy,fz,tx,ty,tz\n0,0,0,0,0,0,0\n0.2,0,0,0,0,0,0\n0.21,0,3,0,0,0,0\n4.0,0,3,0,0,0,0\n"
    )
    (tmp_path / "s.yaml").write_text(
        "scenario:\n  name: t\n  master: m.csv\n  wrench: w.csv\n  phantom: false\n"
        "  duration: 4.0\n  start: {insertion: -0.45}\n"
    )
    summary, _ = run_scenario(load_scenario(tmp_path / "s.yaml"))
    edge = [e["t"] for e in summary.events if "the edge of its reach" in e["text"]]
    assert len(edge) == 2 and edge[0] < 2.5 < 2.6 <= edge[1], summary.events
