"""The whole loop on emulators: the shipped scenarios through the real drivers
(``--backend real --emulate``), judged by the same criteria as in the simulator (but for the
null-space drift, which the host's scheduling sets here: see below), and a drive
that dies mid-run."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from click.testing import CliRunner
from i2snake.drivers.epos2.codec import State402

from i2snake.config.hardware import load_hardware
from i2snake.config.platform import load_platform
from i2snake.resources import scenarios_dir
from i2snake.runtime.emulated_session import (
    JointSpaceMap,
    check_transmission,
    run_scenario_emulated,
)
from i2snake.teleop.config import load_scenario

SCENARIOS = [
    "global_positioning",
    "insertion_oesophagus",
    "nullspace_elbow",
    "lookback_free",
    "instrument_grasp",
]


def _patient_arm(sc):
    """``safety.arm_tracking_max`` 0.1 rad, not 0.03: the emulated arm (a 10 ms lag per joint)
    follows late set-points late, and at a slow moment of this host (1728 late ticks of 3600,
    the README's pytest taking 13 min where CI took 11) nullspace_elbow's joint 3 fell 0.032 rad
    behind and the run held, as it should on a robot that does not follow.  The hold has tests
    of its own (tests/drivers/test_teleop_robot_arm.py); here the wiring is under test."""
    safety = dataclasses.replace(sc.teleop.safety, arm_tracking_max=0.1)
    return dataclasses.replace(sc, teleop=dataclasses.replace(sc.teleop, safety=safety))


@pytest.mark.parametrize("name", SCENARIOS)
def test_shipped_scenario_passes_on_the_emulated_platform(name):
    sc = load_scenario(scenarios_dir() / f"{name}.yaml")
    if sc.criteria.ee_drift_nullspace_max is not None:
        # the emulators run in wall-clock time beside the runtime on this 2-core machine, and
        # the emulated arm follows late set-points late, joint by joint: the drift of the
        # null-space move measured through the drivers depends on the host's load (0.09–0.55 mm
        # on a quiet machine, 1.7 mm with 1243 late ticks of 3600 while another job ran; 0.1 µm
        # in the simulator, where the sim test holds the scenario's 10 µm). Here the drivers'
        # wiring is under test, and the drift is judged at 5 mm
        sc = dataclasses.replace(
            sc, criteria=dataclasses.replace(sc.criteria, ee_drift_nullspace_max=5e-3)
        )
    if sc.criteria.tip_tracking_error_max is not None:
        # likewise the tip's tracking through the emulated drives, which run in wall-clock
        # time: insertion_oesophagus gives 0.66–1.16 mm with 500–790 late ticks of 1000 Hz on
        # a quiet host, but 6.8 mm with 1339 late ticks in one full CI run here (its sim
        # criterion is 5 mm, held by the sim test).  A miswired or reversed drive misses by
        # centimetres, so 15 mm still tells the wiring
        sc = dataclasses.replace(
            sc,
            criteria=dataclasses.replace(
                sc.criteria,
                tip_tracking_error_max=max(sc.criteria.tip_tracking_error_max, 0.015),
            ),
        )
    # no anatomy behind the emulators: a contact criterion cannot be measured (and fails so)
    sc = dataclasses.replace(sc, criteria=dataclasses.replace(sc.criteria, contact_force_max=None))
    sc = _patient_arm(sc)
    # the drivers' wiring is under test, not this host's scheduling: with the default margin
    # (4) two CI runs of lookback_free, at slow moments of the host (1574 and 1792 late ticks),
    # lost the FRI session to bursts of late answers and fell short of the retroflexion; the
    # quality drop and its hold are tested on their own (forced quality, below)
    summary, verdict = run_scenario_emulated(sc, timing_margin=8.0)
    assert summary.fault == "", summary.fault
    assert verdict.checks, "a scenario must check something"
    failed = [c for c in verdict.checks if not c[1]]
    assert not failed, (
        f"{name}: {failed}; deadline misses {summary.deadline_misses}; "
        f"events {[e for e in summary.events if e['kind'] != 'mode'][:4]}"
    )
    assert np.isnan(summary.contact_force_max_n)  # (not measured)
    # the scripted hand really drove the platform through the drivers
    assert max(summary.mode_seconds[m] for m in ("global", "teleop", "nullspace")) > 0.5
    if sc.target != "snake":  # and drove what the scenario says (it drove the snake)
        targets = [e["text"] for e in summary.events if e["kind"] == "target"]
        assert targets == [f"master drives {sc.target}"], summary.events[:4]
    # the Net F/T stream reached the loop, record by record (7000 per second of wall time,
    # which is at least the run's tick time; half of it allows for a loaded host's losses)
    assert summary.ft_samples > 0.5 * 7000 * summary.duration_s, summary.ft_samples
    if summary.mode_seconds["nullspace"] > 0.5:  # and the elbow really moved
        assert summary.elbow_travel_m > 0.1


def test_a_drive_losing_its_heartbeat_holds_and_stops_the_run():
    sc = load_scenario(scenarios_dir() / "insertion_oesophagus.yaml")
    seen: dict = {"t": 0.0}

    def kill(t, emus):
        seen["t"] = t
        seen["emus"] = emus
        if t >= 1.0 and "killed" not in seen:
            seen["killed"] = t
            emus.can["snake"].stop_heartbeat(3)

    summary, _ = run_scenario_emulated(sc, duration=4.0, inject=kill)
    assert "killed" in seen, (summary.fault, summary.events[:3])
    assert "node 3 (proximal_B)" in summary.fault and "heartbeat" in summary.fault
    assert [e for e in summary.events if e["kind"] == "fault"], summary.events
    # the loop stopped long before the end of its 4 s (counted in ticks, not wall time)
    assert seen["t"] < 3.0
    # and every snake drive was left stopped (quick stop / disabled), none still enabled
    states = [seen["emus"].can["snake"].state(nid) for nid in range(1, 8)]
    assert State402.OPERATION_ENABLED not in states, states


def test_snake_units_agree_between_runtime_and_drives():
    # the drives report section angles (counts_per_rad holds the capstan ratio), so the
    # runtime's map is the identity and the ratio is the simulator's diagonal one
    pf, hw = load_platform(), load_hardware()
    assert check_transmission(pf, hw) == []
    t = pf.snake.tendons
    k = np.array([t.roll_pulley_radius] + [t.actuation_radius] * 6) / t.capstan_radius
    assert np.allclose([a.transmission for a in hw.snake.axes], k, rtol=0.02)
    q = np.random.default_rng(0).uniform(-1, 1, 7)
    m = JointSpaceMap()
    assert np.array_equal(m.sections_from_motors(m.motors_from_sections(q)), q)
    bad = dataclasses.replace(
        hw,
        snake=dataclasses.replace(
            hw.snake,
            axes=(dataclasses.replace(hw.snake.axes[0], transmission=1.0), *hw.snake.axes[1:]),
        ),
    )
    (warning,) = check_transmission(pf, bad)
    assert "roll" in warning


def test_teleop_cli_runs_the_real_drivers_on_emulators():
    from i2snake.cli import main

    r = CliRunner().invoke(
        main, ["teleop", "--backend", "real", "--emulate", "--duration", "0.4", "--json"]
    )
    assert r.exit_code == 0, r.output
    out = json.loads(r.stdout)
    assert out["fault"] == "" and out["limit_violations"] == 0
    assert set(out["mode_seconds"]) == {"global", "teleop", "nullspace", "none"}


def test_backend_real_without_emulate_is_a_one_line_error(tmp_path):
    from i2snake.cli import main

    for args in (
        ["teleop", "--backend", "real"],
        ["simulate", "global_positioning", "--backend", "real"],
    ):
        r = CliRunner().invoke(main, args)
        assert r.exit_code != 0
        lines = [ln for ln in r.output.splitlines() if ln.strip()]
        assert len(lines) == 1 and "--emulate" in lines[0], r.output


def test_fri_quality_below_good_holds_the_platform_then_it_resumes():
    from i2snake.drivers.fri import codec as fc

    sc = load_scenario(scenarios_dir() / "insertion_oesophagus.yaml")

    def degrade(t, emus):
        if 1.0 <= t < 1.4:
            emus.arm.force_quality(fc.ConnectionQuality.FAIR)
        elif t >= 1.4:
            emus.arm.force_quality(None)

    summary, _ = run_scenario_emulated(sc, duration=3.0, inject=degrade)
    kinds = [(e["kind"], e["text"]) for e in summary.events]
    holds = [t for k, t in kinds if k == "hold"]
    assert holds and "quality FAIR" in holds[0], kinds
    assert (
        "arm",
        "the arm accepts commands again; the run goes on from where it stands",
    ) in kinds
    # holding never made a command jump, and nothing faulted
    assert summary.limit_violations == 0 and summary.fault == ""


def test_an_emulated_recording_replays_in_the_simulator(tmp_path):
    # the loop's time is ticks × tick, as in the simulator: the recording lines up with a
    # simulated re-run of the same scripts, which reports how far the two backends differ
    from i2snake.runtime.replay import replay_recording

    sc = load_scenario(scenarios_dir() / "global_positioning.yaml")
    rec = tmp_path / "emulated.mcap"
    summary, _ = run_scenario_emulated(sc, record=rec)
    assert summary.duration_s == pytest.approx(sc.duration)
    report = replay_recording(rec)
    assert report["samples"] >= round(sc.duration * 100) - 1
    # same admittance, same scripts: the tips differ by the backends' servo lags only.  In wall
    # time on this 2-core host the emulated run has 300-500 late ticks, and the deviation
    # measured 5.7-15.5 mm over 12 runs (10 mm failed about one run in three), and 25 mm once
    # inside a loaded CI run; the tip moves 8 cm in 2.2 s (up to 0.1 m/s), so a recording off
    # by a second would deviate by 4-10 cm
    assert report["tip_deviation_max_m"] < 0.035, (
        f"deviation {report['tip_deviation_max_m'] * 1e3:.1f} mm; deadline misses "
        f"{summary.deadline_misses}; events {[e for e in summary.events if e['kind'] != 'mode'][:6]}"
    )  # (3.0-3.2 mm and 14-83 late ticks on a quiet host; 85 mm once in a full run beside a
    # reviewer's session: the message says what the run met)


def test_a_silent_force_sensor_holds_the_hands_on_mode_without_ending_the_run():
    sc = load_scenario(scenarios_dir() / "global_positioning.yaml")
    seen: dict = {}

    def silence(t, emus):
        if t >= 0.5 and "at" not in seen:
            seen["at"] = t
            emus.force_sensor.close()  # the Net F/T box stops streaming

    summary, verdict = run_scenario_emulated(sc, inject=silence)
    holds = [e["text"] for e in summary.events if e["kind"] == "hold"]
    assert len(holds) == 1 and holds[0].startswith("stale F/T"), summary.events
    assert summary.fault == "" and summary.duration_s == pytest.approx(sc.duration)
    # the push stopped counting when the data did: the platform fell short of the mouth
    assert not verdict.passed


def test_a_payload_weighs_on_the_emulated_sensor_and_is_taken_out(tmp_path, payload_scene):
    """1.2 kg on the platform's sensor: the emulated Net F/T reads its weight at the
    emulated arm's pose, the runtime takes it out, and global positioning with nobody at the
    handle stays still (were the weight read and not taken out, or taken out and not read,
    11.8 N would drive the arm away)."""
    scene = payload_scene(1.2, (0.004, -0.003, 0.07))
    (tmp_path / "m.csv").write_text(
        "t,x,y,z,qx,qy,qz,qw,grip,pedal\n0,0,0,0,0,0,0,1,0,global\n1.0,0,0,0,0,0,0,1,0,global\n"
    )
    (tmp_path / "s.yaml").write_text(
        f"scenario:\n  name: t\n  scene: {scene}\n  master: m.csv\n"
        "  phantom: false\n  duration: 1.0\n  start: {insertion: -0.45}\n"
    )
    rec = tmp_path / "r.mcap"
    summary, _ = run_scenario_emulated(load_scenario(tmp_path / "s.yaml"), record=rec)
    from i2snake.recording.mcap_log import read_recording

    r = read_recording(rec)
    assert summary.fault == "" and summary.mode_seconds["global"] > 0.8
    force = r.field("/wrench", "force_n", 3)  # the sensor read the weight (bias removed)
    assert np.linalg.norm(force, axis=1).min() > 11.0, force[:3]
    arm = r.field("/measured", "arm_rad", 7)
    if np.abs(arm - arm[0]).max() >= 1e-4:  # (it did once in ~20 full runs: say how)
        from .conftest import arm_motion_report, payload_weigher

        weigh = payload_weigher(scene, 1.2, (0.004, -0.003, 0.07))
        pytest.fail(
            f"the arm moved {np.abs(arm - arm[0]).max():.3g} rad with nobody at the handle\n"
            + arm_motion_report(rec, weigh)
        )


def test_a_scenario_with_a_calibration_is_refused_not_run_without_it():
    """``simulate insertion_calibrated --backend real --emulate`` passed, its calibration
    silently not taken: its criteria were written for the calibrated run."""
    from i2snake.errors import ConfigError
    from i2snake.runtime.emulated_session import run_scenario_emulated
    from i2snake.teleop.config import load_scenario

    sc = load_scenario(scenarios_dir() / "insertion_calibrated.yaml")
    with pytest.raises(ConfigError, match=r"scenario\.calibration.*not wired"):
        run_scenario_emulated(sc)


def test_the_papers_daq_sensor_drives_the_hands_on_mode_on_the_emulators(tmp_path):
    """global_positioning with force_sensor.kind: daq: the push reaches the admittance through
    the DAQ driver's gauge conversion at the DAQ's 8 kHz (it ran the Net F/T box's 7 kHz)."""
    from i2snake.resources import assets_dir

    text = (assets_dir() / "config" / "hardware.yaml").read_text()
    assert "  kind: netft" in text
    path = tmp_path / "hw.yaml"
    path.write_text(text.replace("  kind: netft", "  kind: daq", 1))
    hw = load_hardware(path)
    sc = load_scenario(scenarios_dir() / "global_positioning.yaml")
    # no anatomy behind the emulators (a contact cannot be measured); the margin of the
    # shipped scenarios' emulated test (the FRI session's quality on a loaded host)
    sc = dataclasses.replace(sc, criteria=dataclasses.replace(sc.criteria, contact_force_max=None))
    summary, verdict = run_scenario_emulated(_patient_arm(sc), hardware=hw, timing_margin=8.0)
    failed = [c for c in verdict.checks if not c[1]]
    assert summary.fault == "" and not failed, (
        failed,
        summary.deadline_misses,
        [e for e in summary.events if e["kind"] != "mode"][:4],
    )
    s = summary.contract()
    rate = (s["ft_samples"] + s["ft_samples_dropped"]) / s["wall_seconds"]
    assert 7500 < rate < 8800, (rate, s["ft_samples"], s["wall_seconds"])
