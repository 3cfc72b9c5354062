"""What a scenario run checks before it starts and how it judges what ran: criteria of a mode
that never ran, faults and stops, a recording that a run which cannot start must not touch."""

from __future__ import annotations

import os
import signal

import numpy as np
import pytest

from i2snake.config.schema import load_yaml
from i2snake.errors import ConfigError
from i2snake.recording.mcap_log import read_recording
from i2snake.runtime.session import check_criteria, run_scenario
from i2snake.runtime.teleop import Summary
from i2snake.teleop.config import Criteria, load_scenario


def test_a_criterion_of_a_mode_that_never_ran_is_not_a_pass():
    c = Criteria(tip_tracking_error_max=0.004, ee_drift_nullspace_max=5e-4)
    idle = Summary(mode_seconds={"none": 2.0, "global": 0.0, "teleop": 0.0, "nullspace": 0.0})
    v = check_criteria(idle, c)
    assert not v.passed
    names = [n for n, ok, _, _ in v.checks if not ok]
    assert names == [
        "tip_tracking_error_max_m (not measured: no teleop mode)",
        "ee_drift_nullspace_max_m (not measured: no nullspace mode)",
    ]
    ran = Summary(
        mode_seconds={"teleop": 1.0, "nullspace": 1.0},
        tip_tracking_error_max_m=1e-3,
        tip_tracking_samples=100,
    )
    assert check_criteria(ran, c).passed


def test_a_fault_or_a_stop_fails_the_verdict_whatever_was_measured():
    ran = Summary(mode_seconds={"teleop": 1.0})
    assert check_criteria(ran, Criteria()).passed
    ran.fault = "stopped by SIGTERM after 1.00 s of 10 s"
    v = check_criteria(ran, Criteria())
    assert not v.passed and v.checks[-1][0] == "ran to the end without a fault"


def _scenario(tmp_path, extra=""):
    (tmp_path / "m.csv").write_text(
        "t,x,y,z,qx,qy,qz,qw,grip,pedal\n0,0,0,0,0,0,0,1,0,none\n0.1,0,0,0,0,0,0,1,0,teleop\n"
        "2,0,0.02,0,0,0,0,1,0,teleop\n"
    )
    (tmp_path / "s.yaml").write_text(
        "scenario:\n  name: t\n  master: m.csv\n  phantom: false\n  ideal_transmission: true\n"
        "  duration: 2.0\n  start: {insertion: -0.2}\n" + extra
    )
    return load_scenario(tmp_path / "s.yaml")


def test_sigterm_ends_a_headless_run_with_its_summary_and_a_whole_recording(tmp_path, monkeypatch):
    """Under the command line, as in the GUI: the run holds and ends, the recording is closed
    (not torn), the summary says why — and a stopped run is not a pass."""
    from i2snake.runtime import clock

    monkeypatch.setattr(clock, "CLEAN_STOPS", [True])  # what `i2snake …` sets for its command
    sc = _scenario(tmp_path)
    rec = tmp_path / "r.mcap"
    sent = []
    handler = signal.getsignal(signal.SIGTERM)

    def progress(t):
        if t >= 0.5 and not sent:
            sent.append(t)
            os.kill(os.getpid(), signal.SIGTERM)

    summary, verdict = run_scenario(sc, record=rec, progress=progress)
    assert summary.fault.startswith("stopped by SIGTERM after 0.")
    assert summary.fault.endswith(" s of 2 s"), summary.fault
    assert 0.5 <= summary.duration_s < 1.0
    assert not verdict.passed
    r = read_recording(rec)
    assert not r.truncated
    assert r.topic("/tip")[-1].t == pytest.approx(summary.duration_s, abs=0.02)
    assert signal.getsignal(signal.SIGTERM) is handler  # the handler is put back
    # its replay re-runs as far as it went (it re-ran the whole 2 s script)
    from i2snake.runtime import session
    from i2snake.runtime.replay import replay_recording

    ran = []
    real = session.run_scenario

    def spy(*a, **k):
        ran.append(k["duration"])
        return real(*a, **k)

    monkeypatch.setattr(session, "run_scenario", spy)  # (replay imports it when it runs)
    report = replay_recording(rec)
    assert ran == [pytest.approx(r.topic("/tip")[-1].t + 1e-3)] and ran[0] < 1.0
    assert report["tip_deviation_max_m"] == 0.0


def test_a_run_until_stopped_says_how_long_it_ran_not_of_what(tmp_path, monkeypatch):
    # the robot's run without --duration: "stopped by SIGINT after 1.54 s of 604800 s"
    from i2snake.runtime import clock
    from i2snake.runtime.teleop import UNTIL_STOPPED

    monkeypatch.setattr(clock, "CLEAN_STOPS", [True])
    sent = []

    def progress(t):
        if t >= 0.2 and not sent:
            sent.append(t)
            os.kill(os.getpid(), signal.SIGINT)

    summary, _ = run_scenario(_scenario(tmp_path), progress=progress, duration=UNTIL_STOPPED)
    assert summary.fault.startswith("stopped by SIGINT after 0.") and summary.fault.endswith(
        " s"
    ), summary.fault
    assert " of " not in summary.fault


def test_a_library_callers_loop_keeps_its_keyboard_interrupt(tmp_path):
    """Outside the command line a Ctrl-C is Python's: it ends the caller's loop of runs (the
    recording is still closed), instead of one run ending and the next one starting."""
    rec = tmp_path / "r.mcap"
    sent = []

    def progress(t):
        if t >= 0.3 and not sent:
            sent.append(t)
            os.kill(os.getpid(), signal.SIGINT)

    with pytest.raises(KeyboardInterrupt):
        for _ in range(3):
            run_scenario(_scenario(tmp_path), record=rec, progress=progress)
    assert len(sent) == 1 and read_recording(rec).topic("/tip")


def test_a_run_that_cannot_start_leaves_an_existing_recording_as_it_was(tmp_path):
    rec = tmp_path / "keep.mcap"
    rec.write_bytes(b"\x89MCAP0\r\n the user's earlier run")
    before = rec.read_bytes()
    bad_calibration = tmp_path / "c.yaml"
    bad_calibration.write_text("foo: [\n")
    with pytest.raises(ConfigError, match="invalid YAML"):
        run_scenario(_scenario(tmp_path), record=rec, calibration=bad_calibration)
    with pytest.raises(ConfigError, match="unknown target 'nowhere'"):
        sc = _scenario(tmp_path, "  criteria: {reach_target: {name: nowhere, tolerance: 0.01}}\n")
        run_scenario(sc, record=rec)
    assert rec.read_bytes() == before


def test_a_scene_file_is_relative_to_the_scenario_like_the_scripts(tmp_path, monkeypatch):
    from i2snake.resources import scenes_dir

    sub = tmp_path / "study"
    sub.mkdir()
    (sub / "myscene.yaml").write_text((scenes_dir() / "ent.yaml").read_text())
    sc = _scenario(sub, "  scene: myscene.yaml\n")
    monkeypatch.chdir(tmp_path)  # not where the scenario is
    assert sc.scene == str(sub / "myscene.yaml")
    assert load_yaml(sc.scene)["kind"] == "simulator"


def test_a_recording_replays_on_its_own_copies_of_scene_and_calibration(tmp_path, monkeypatch):
    """The scene file edited and the calibration file gone after the recording: the replay
    uses what the recording holds (deviation 0) and says the scene file has changed."""
    import shutil
    from pathlib import Path

    import yaml

    from i2snake.resources import scenes_dir
    from i2snake.runtime.replay import replay_recording

    shipped = Path(__file__).resolve().parents[2] / "scenarios" / "calibrations"
    shutil.copy(shipped / "insertion_calibrated.yaml", tmp_path / "cal.yaml")
    scene = yaml.safe_load((scenes_dir() / "ent.yaml").read_text())
    (tmp_path / "myscene.yaml").write_text(yaml.safe_dump(scene))
    sc = _scenario(tmp_path, "  scene: myscene.yaml\n  calibration: cal.yaml\n")
    rec = tmp_path / "r.mcap"
    run_scenario(sc, record=rec, duration=0.6)
    scene["physics"]["gravity"] = [0.0, 0.0, -30.0]
    (tmp_path / "myscene.yaml").write_text(yaml.safe_dump(scene))
    (tmp_path / "cal.yaml").unlink()
    monkeypatch.chdir("/")
    report = replay_recording(rec)
    assert report["samples"] >= 50 and report["tip_deviation_max_m"] == 0.0
    assert "scene or platform file has changed since the recording (physics)" in report["note"]
    assert "script" not in report["note"]  # the scripts are as they were
    # a script edited, then gone: the replay uses its copy (deviation 0) and says so; --help
    # promised this note, and only the scene's was given
    m = tmp_path / "m.csv"
    m.write_text(m.read_text().replace("2,0,0.02,0", "2,0,0.05,0"))
    report = replay_recording(rec)
    assert report["tip_deviation_max_m"] == 0.0
    assert f"the master script {m} has changed since the recording" in report["note"]
    m.unlink()
    report = replay_recording(rec)
    assert f"the master script {m} is gone: the replay uses the recording's copy" in report["note"]


def test_a_run_recorded_from_a_relative_path_replays_from_elsewhere_without_false_notes(
    tmp_path, monkeypatch
):
    # the recording held the scenario's path as typed (s.yaml): replayed from another folder,
    # its scripts were looked for there, and said to be gone
    from i2snake.runtime.replay import replay_recording

    _scenario(tmp_path)
    monkeypatch.chdir(tmp_path)
    run_scenario(load_scenario("s.yaml"), record="r.mcap", duration=0.3)
    (tmp_path / "elsewhere").mkdir()
    monkeypatch.chdir(tmp_path / "elsewhere")
    report = replay_recording(tmp_path / "r.mcap")
    assert report["tip_deviation_max_m"] == 0.0 and "note" not in report, report.get("note")


@pytest.mark.parametrize(("push_end", "moves"), [(0.36, True), (0.90, False)])
def test_teleop_after_an_off_axis_global_positioning(tmp_path, push_end, moves):
    """The handle pushes the platform off the insertion axis; teleoperation then starts with
    a still hand.  A few millimetres: the RCM moves onto the snake's axis (an event says how
    far); 10 cm: teleoperation does not start (a hold says why).  Either way the platform
    stays where the surgeon put it — the dual-step IK used to slide it back onto the old line
    (72 mm at 0.3 m/s, while the hold check, run on one tick in ten, let the other nine
    through)."""
    import numpy as np

    (tmp_path / "m.csv").write_text(
        "t,x,y,z,qx,qy,qz,qw,grip,pedal\n0,0,0,0,0,0,0,1,0,none\n0.2,0,0,0,0,0,0,1,0,global\n"
        "2.0,0,0,0,0,0,0,1,0,global\n2.2,0,0,0,0,0,0,1,0,none\n2.4,0,0,0,0,0,0,1,0,teleop\n"
        "3.2,0,0,0,0,0,0,1,0,teleop\n"
    )
    (tmp_path / "w.csv").write_text(
        "t,fx,fy,fz,tx,ty,tz\n0,0,0,0,0,0,0\n0.3,0,0,0,0,0,0\n0.35,1.5,0,1.5,0,0,0\n"
        f"{push_end},1.5,0,1.5,0,0,0\n{push_end + 0.05},0,0,0,0,0,0\n3.2,0,0,0,0,0,0\n"
    )
    (tmp_path / "s.yaml").write_text(
        "scenario:\n  name: gp_then_teleop\n  master: m.csv\n  wrench: w.csv\n"
        "  duration: 3.2\n  start: {insertion: -0.45}\n"
    )
    rec = tmp_path / "r.mcap"
    summary, _ = run_scenario(load_scenario(tmp_path / "s.yaml"), record=rec)
    kinds = [e["kind"] for e in summary.events]
    texts = " ".join(e["text"] for e in summary.events)
    if moves:
        assert "onto the snake's axis" in texts and summary.holds == 0, summary.events
        assert summary.rcm_error_max_m < 1e-6
    else:
        assert "rcm" not in kinds and "bring it to the mouth in global positioning" in texts
        assert summary.holds == 1
    tip = [m for m in read_recording(rec).topic("/tip") if m.t >= 2.4]
    p = np.array([m.data["actual_m"] for m in tip])
    assert np.linalg.norm(p - p[0], axis=1).max() < 1e-3  # a still hand: the tip stays


def test_a_start_inside_the_phantom_is_refused_and_one_outside_runs(tmp_path):
    """Started 0.3 m in, the robot was thrown about on the first step (1700 N of contact, a
    third of a metre of null-space drift) and the run reported it as numbers."""
    import dataclasses

    from i2snake.errors import ConfigError

    sc = dataclasses.replace(_scenario(tmp_path), phantom=True, duration=0.05)
    inside = dataclasses.replace(sc, start=dataclasses.replace(sc.start, insertion=0.3))
    rec = tmp_path / "r.mcap"
    with pytest.raises(ConfigError, match=r"scenario\.start: at its start .* cuts [0-9.]+ mm into"):
        run_scenario(inside, record=rec)
    assert not rec.exists()  # refused before the recording was opened
    summary, _ = run_scenario(sc)  # -0.2 m: outside the mouth
    assert summary.fault == "" and summary.contact_force_max_n == 0.0


def test_the_rcm_error_is_not_a_pass_without_a_mode_that_holds_the_rcm():
    """The RCM error was measured in teleoperation only, and its criterion asked for no mode:
    a run of global positioning alone (which moves the shaft) passed it at 0.0."""
    c = Criteria(rcm_error_max=1e-3)
    moved = Summary(mode_seconds={"none": 0.2, "global": 2.0, "teleop": 0.0, "nullspace": 0.0})
    v = check_criteria(moved, c)
    assert [n for n, ok, _, _ in v.checks if not ok] == [
        "rcm_error_max_m (not measured: no teleop or nullspace mode)"
    ]
    assert check_criteria(Summary(mode_seconds={"nullspace": 1.0}), c).passed


def test_collision_prevention_measures_the_rcm_error(tmp_path, monkeypatch):
    """Collision prevention holds the snake still in the mouth; a shaft that slides 2 mm
    across the mouth there (the observed snake base, shifted from 0.3 s) is an RCM error.
    It was measured in teleoperation only: this run read 0.0 and passed a 1 mm criterion
    (as the shipped nullspace_elbow did, unmeasured)."""
    from i2snake.runtime import session

    base_pose = session.WorldObserver.snake_base_pose

    def slid(self):
        T = base_pose(self).copy()
        if self.world.t >= 0.3:
            T[:3, 3] += 0.002 * T[:3, 0]  # across the shaft
        return T

    monkeypatch.setattr(session.WorldObserver, "snake_base_pose", slid)
    (tmp_path / "m.csv").write_text(
        "t,x,y,z,qx,qy,qz,qw,grip,pedal\n0,0,0,0,0,0,0,1,0,none\n0.1,0,0,0,0,0,0,1,0,nullspace\n"
        "0.5,0,0,0,0,0,0,1,0,nullspace\n"
    )
    (tmp_path / "s.yaml").write_text(
        "scenario:\n  name: t\n  master: m.csv\n  phantom: false\n  ideal_transmission: true\n"
        "  duration: 0.5\n  start: {insertion: -0.2}\n  criteria: {rcm_error_max: 0.001}\n"
    )
    summary, verdict = run_scenario(load_scenario(tmp_path / "s.yaml"))
    assert summary.rcm_error_max_m == pytest.approx(0.002, abs=1e-5), summary.rcm_error_max_m
    assert not verdict.passed, verdict.checks


def test_a_contact_between_two_evaluations_is_measured(tmp_path, monkeypatch):
    """An 8 N contact for 3 ms, between the 100 Hz evaluations at 0.30 and 0.31 s (a tip
    bumping a wall), on a 1 N background.  Contacts were read at the evaluations only: the
    run read 1 N and passed a 2 N criterion.  They are read every tick now."""
    from i2snake.runtime import session
    from i2snake.sim.world import Contact

    def force(self):
        f = 8.0 if 0.3025 < self.world.t < 0.3055 else 1.0
        c = Contact("snake_vertebra_07", "phantom", np.zeros(3), np.array([0, 0, 1.0]), f, 1e-4)
        return f, [c]

    monkeypatch.setattr(session.WorldObserver, "contact_force", force)
    (tmp_path / "m.csv").write_text(
        "t,x,y,z,qx,qy,qz,qw,grip,pedal\n0,0,0,0,0,0,0,1,0,none\n0.5,0,0,0,0,0,0,1,0,none\n"
    )
    (tmp_path / "s.yaml").write_text(
        "scenario:\n  name: t\n  master: m.csv\n  phantom: false\n  duration: 0.5\n"
        "  start: {insertion: -0.45}\n  criteria: {contact_force_max: 2.0}\n"
    )
    summary, verdict = run_scenario(load_scenario(tmp_path / "s.yaml"))
    assert summary.contact_force_max_n == 8.0, summary.contact_force_max_n
    assert not verdict.passed, verdict.checks
    warns = [e for e in summary.events if e["kind"] == "contact"]
    assert [round(e["t"], 3) for e in warns] == [0.303], warns


def test_teleoperation_that_never_tracked_does_not_pass_the_tip_criterion(tmp_path):
    """Global positioning pushes the shaft 12 cm off the mouth; the teleoperation pedal is then
    held for 1.4 s with the hand moving, and teleoperation is refused (the axis too far from
    the RCM): the tip tracking error was never measured, read 0.0 and passed a 0.1 mm
    criterion.  Now it fails as not measured."""
    (tmp_path / "m.csv").write_text(
        "t,x,y,z,qx,qy,qz,qw,grip,pedal\n0,0,0,0,0,0,0,1,0,none\n0.1,0,0,0,0,0,0,1,0,global\n"
        "1.5,0,0,0,0,0,0,1,0,global\n1.6,0,0,0,0,0,0,1,0,teleop\n1.7,0,0,0,0,0,0,1,0,teleop\n"
        "2.5,0.02,0,0.02,0,0,0,1,0,teleop\n3.0,0.02,0,0.02,0,0,0,1,0,teleop\n"
    )
    (tmp_path / "w.csv").write_text(
        "t,fx,fy,fz,tx,ty,tz\n0,0,0,0,0,0,0\n0.2,0,0,0,0,0,0\n0.25,1.5,0,0,0,0,0\n"
        "0.9,1.5,0,0,0,0,0\n0.95,0,0,0,0,0,0\n3.0,0,0,0,0,0,0\n"
    )
    (tmp_path / "s.yaml").write_text(
        "scenario:\n  name: t\n  master: m.csv\n  wrench: w.csv\n  phantom: false\n"
        "  ideal_transmission: true\n  duration: 3.0\n  start: {insertion: -0.2}\n"
        "  criteria: {tip_tracking_error_max: 0.0001}\n"
    )
    summary, verdict = run_scenario(load_scenario(tmp_path / "s.yaml"))
    assert summary.mode_seconds["teleop"] > 1.0, summary.mode_seconds
    assert any("bring it to the mouth" in e["text"] for e in summary.events), summary.events
    failed = [n for n, ok, _, _ in verdict.checks if not ok]
    assert failed == [
        "tip_tracking_error_max_m (not measured: teleoperation never tracked the master)"
    ], verdict.checks
    assert summary.tip_tracking_samples == 0
    # and the summary says so: null in JSON, not the 0.0 it had read
    doc = summary.contract()
    assert doc["tip_tracking_error_max_m"] is None and doc["tip_tracking_error_mean_m"] is None
    assert doc["rcm_error_max_m"] is not None  # teleoperation ran: the RCM was measured
    assert summary.not_measured()["tip_tracking_error_max_m"] == (
        "teleoperation never tracked the master"
    )


def test_a_master_clutched_out_at_every_sample_does_not_pass_the_tip_criterion(tmp_path):
    """A master script in millimetres (typed for metres): each 10 ms step is a 100 m/s
    "jump", so the master is clutched out at every sample and the tip never moves.  The
    mapping re-engaged at each sample and the still tip's offset from its still command was
    measured 300 times in 3 s, and passed 5 mm.  Now nothing is measured until the mapping has
    followed the master, and the criterion fails as not measured."""
    rows = "".join(
        f"{t:.1f},{1000 * t:.0f},0,40,0,0,0,1,0,teleop\n" for t in np.arange(0, 3.1, 0.1)
    )
    (tmp_path / "m.csv").write_text("t,x,y,z,qx,qy,qz,qw,grip,pedal\n" + rows)
    (tmp_path / "s.yaml").write_text(
        "scenario:\n  name: t\n  master: m.csv\n  phantom: false\n  duration: 3.0\n"
        "  start: {insertion: -0.33}\n  teleop: {scale: 0.5}\n"
        "  criteria: {tip_tracking_error_max: 0.005}\n"
    )
    summary, verdict = run_scenario(load_scenario(tmp_path / "s.yaml"))
    assert summary.mode_seconds["teleop"] > 2.9 and summary.holds > 100, summary.holds
    assert summary.arm_travel_m < 1e-6  # nothing moved
    assert summary.tip_tracking_samples == 0
    failed = [n for n, ok, _, _ in verdict.checks if not ok]
    assert failed == [
        "tip_tracking_error_max_m (not measured: teleoperation never tracked the master)"
    ], verdict.checks
    assert summary.contract()["tip_tracking_error_fk_max_m"] is None


def test_the_fk_tip_error_of_an_instrument_run_is_not_measured_not_zero(tmp_path):
    # the measured joints' tip is the snake's: with an instrument as the target it read 0.0
    (tmp_path / "m.csv").write_text(
        "t,x,y,z,qx,qy,qz,qw,grip,pedal\n0,0,0,0,0,0,0,1,0,teleop\n"
        "1.0,0.004,0,0.004,0,0,0,1,0,teleop\n"
    )
    (tmp_path / "s.yaml").write_text(
        "scenario:\n  name: t\n  master: m.csv\n  phantom: false\n  duration: 1.0\n"
        "  start: {insertion: -0.33}\n  target: instrument_left\n"
    )
    summary, _ = run_scenario(load_scenario(tmp_path / "s.yaml"))
    assert summary.tip_tracking_samples > 50 and summary.tip_tracking_fk_samples == 0
    doc = summary.contract()
    assert doc["tip_tracking_error_max_m"] > 0 and doc["tip_tracking_error_fk_max_m"] is None
    assert summary.not_measured() == {
        "tip_tracking_error_fk_max_m": "the target was never the snake's tip",
        "ee_drift_nullspace_max_m": "no nullspace mode",
    }


def test_a_contact_criterion_without_contact_sensing_is_not_a_pass(tmp_path):
    """Without an observer (the robot, the emulated devices, a timed ``bench loop`` run)
    nothing senses a contact: the force read 0.0, and ``simulate global_positioning
    --backend real --emulate`` passed its 2 N criterion.  Now it is not measured (NaN), and
    the criterion fails so."""
    import time

    sc = _scenario(tmp_path, "  criteria: {contact_force_max: 2.0}\n")
    summary, verdict = run_scenario(sc, duration=0.1, tick_clock=time.perf_counter, tick_log=[])
    assert [(n, ok) for n, ok, _, _ in verdict.checks] == [
        ("contact_force_max_n (not measured)", False),
        ("limit_violations", True),
    ], verdict.checks
    assert np.isnan(summary.contact_force_max_n)


@pytest.mark.parametrize("broken", ["contact", "tip"])
def test_a_reading_that_is_not_a_number_is_not_a_pass(tmp_path, monkeypatch, broken):
    """For a moment the observer's reading is not a number (a broken contact sensor for 3 ms,
    a tip pose that failed for two master periods: the tip is measured once a period).  The builtin ``max`` keeps its first argument against a NaN
    (``max(0.5, nan)`` is 0.5): the summary kept the readings around the failure and the
    run passed its criterion on them.  Now the measure is NaN, and the criterion fails as
    not measured."""
    from i2snake.runtime import session
    from i2snake.sim.world import Contact

    def failing(self):
        if broken == "contact":
            return 0.3025 < self.world.t < 0.3055
        return 0.2995 < self.world.t < 0.3205

    if broken == "contact":

        def force(self):
            if failing(self):
                return float("nan"), []
            c = Contact("snake_vertebra_07", "phantom", np.zeros(3), np.array([0, 0, 1.0]), 0.5, 0)
            return 0.5, [c]

        monkeypatch.setattr(session.WorldObserver, "contact_force", force)
        sc = _scenario(tmp_path, "  criteria: {contact_force_max: 2.0}\n")
    else:
        tip = session.WorldObserver.tip_pose

        def pose(self):
            return np.full((4, 4), np.nan) if failing(self) else tip(self)

        monkeypatch.setattr(session.WorldObserver, "tip_pose", pose)
        sc = _scenario(tmp_path, "  criteria: {tip_tracking_error_max: 0.004}\n")
    summary, verdict = run_scenario(sc, duration=0.5)
    name = {"contact": "contact_force_max_n", "tip": "tip_tracking_error_max_m"}[broken]
    assert np.isnan(getattr(summary, name)), summary
    failed = [n for n, ok, _, _ in verdict.checks if not ok]
    assert failed == [f"{name} (not measured)"], verdict.checks


def test_a_run_longer_than_its_scripts_and_one_that_checks_nothing_say_so(tmp_path, caplog):
    # a script holds its last row: a push and a pedal held past the script's end went on for
    # the rest of the run without a word (a 1.5 N push, 3 s on: into the anatomy)
    (tmp_path / "m.csv").write_text(
        "t,x,y,z,qx,qy,qz,qw,grip,pedal\n0,0,0,0,0,0,0,1,0,global\n0.3,0,0,0,0,0,0,1,0,global\n"
    )
    (tmp_path / "w.csv").write_text("t,fx,fy,fz,tx,ty,tz\n0,0,0,0,0,0,0\n0.2,0.5,0,0,0,0,0\n")
    (tmp_path / "s.yaml").write_text(
        "scenario:\n  name: t\n  master: m.csv\n  wrench: w.csv\n  phantom: false\n"
        "  duration: 0.5\n  start: {insertion: -0.45}\n  criteria: {no_limit_violations: false}\n"
    )
    caplog.set_level("WARNING", logger="i2snake")
    _, verdict = run_scenario(load_scenario(tmp_path / "s.yaml"))
    said = [r.getMessage() for r in caplog.records if r.levelname == "WARNING"]
    assert any(
        "the master script ends at 0.3 s with pedal 'global' pressed; the run lasts 0.5 s, "
        "so it stays pressed for 0.2 s more" in m
        for m in said
    ), said
    assert any("the wrench script ends at 0.2 s with (0.5, 0, 0, 0, 0, 0)" in m for m in said)
    assert any("no criterion to check" in m and "passes whatever happens" in m for m in said)
    assert verdict.passed and not verdict.checks  # (what the warning is about)
    # a scenario whose scripts cover its run, with a criterion, says none of it
    caplog.clear()
    (tmp_path / "s.yaml").write_text(
        "scenario:\n  name: t\n  master: m.csv\n  wrench: w.csv\n  phantom: false\n"
        "  duration: 0.2\n  start: {insertion: -0.45}\n"
    )
    run_scenario(load_scenario(tmp_path / "s.yaml"))
    assert not [r for r in caplog.records if r.levelname == "WARNING"], caplog.records
