"""Recordings that i2snake did not write, or not in the shape plot and replay expect: each is
a one-line RecordingError naming what is wrong, never a traceback."""

from __future__ import annotations

import re

import numpy as np
import pytest

from i2snake.config.schema import to_dict
from i2snake.recording.mcap_log import Recorder, RecordingError, read_recording
from i2snake.recording.plots import plot_recording
from i2snake.runtime.replay import replay_recording
from i2snake.teleop.config import load_scenario

MASTER_CSV = "t,x,y,z,qx,qy,qz,qw,grip,pedal\n0,0,0,0,0,0,0,1,0,none\n0.5,0,0,0,0,0,0,1,0,teleop\n"


def _tip(t: float, actual=(0.1, 0.2, 0.3), desired=None, rcm=0.001) -> dict:
    return {"actual_m": list(actual), "desired_m": desired, "rcm_error_m": rcm}


WRENCH = ((0.0, {"force_n": [0.0, 1.0, 2.0]}),)


def _write(path, tips=(), modes=(), wrenches=WRENCH, metadata=None, measured=()):
    """A recording of (t, message) pairs on /tip, /mode, /wrench and /measured."""
    with Recorder(path, metadata=metadata) as rec:
        for t, m in tips:
            rec.write("/tip", t, m)
        for t, m in modes:
            rec.write("/mode", t, m)
        for t, m in wrenches:
            rec.write("/wrench", t, m)
        for t, m in measured:
            rec.write("/measured", t, m)
    return path


# --- plot ---------------------------------------------------------------------------------


def test_a_good_recording_plots_with_unset_targets_and_nan(tmp_path):
    path = _write(
        tmp_path / "r.mcap",
        tips=[
            (0.0, _tip(0.0)),  # desired_m null: no target before teleop engages
            (0.1, _tip(0.1, desired=[0.1, 0.2, 0.3], rcm=float("nan"))),
            (0.2, _tip(0.2, actual=(0.1, float("nan"), 0.3), desired=[0.1, 0.2, 0.3])),
        ],
        modes=[(0.0, {"mode": "none"}), (0.1, {"mode": "teleop"})],
    )
    files = plot_recording(path, tmp_path / "plots")
    assert [p.name for p in files] == ["tip.png", "rcm_error.png", "forces.png", "modes.png"]
    assert all(p.stat().st_size > 0 for p in files)


HANDS_ON = [(0.0, {"mode": "none"}), (0.1, {"mode": "global"}), (0.2, {"mode": "nullspace"})]
TIPS = [(k * 0.05, _tip(k * 0.05)) for k in range(6)]


def test_hands_on_modes_without_recorded_joints_get_the_four_plots(tmp_path):
    """Fig. 8a and 8b–d need the measured joints: a recording without them plots the rest."""
    path = _write(tmp_path / "r.mcap", tips=TIPS, modes=HANDS_ON)
    files = plot_recording(path, tmp_path / "plots")
    assert [p.name for p in files] == ["tip.png", "rcm_error.png", "forces.png", "modes.png"]


def test_hands_on_modes_with_joints_get_figs_8a_and_8b_to_d(tmp_path):
    q = [0.0, 0.5, 0.0, -1.2, 0.0, 0.8, 0.0]
    wrench = {"force_n": [0.0, 0.0, 1.0], "torque_nm": [0.0, 0.0, 0.0]}
    path = _write(
        tmp_path / "r.mcap",
        tips=TIPS,
        modes=HANDS_ON,
        wrenches=[(k * 0.05, wrench) for k in range(6)],
        measured=[(k * 0.05, {"arm_rad": q}) for k in range(6)],
    )
    files = plot_recording(path, tmp_path / "plots")
    assert [p.name for p in files][-2:] == ["global.png", "nullspace.png"]
    assert all(p.stat().st_size > 1000 for p in files)


def test_the_fig_8_traces_of_a_recording_against_their_analytic_values(tmp_path):
    """A constant 1.5 N push along the handle's axis from t = 0.1 s: the admittance's speed at
    each recorded sample is Eq. 11's step response, (F − f_c)/f·(1 − e^(−f·t/m)); the arm
    holds still, so the handle's measured speed is 0.  In the null-space episode the tip
    moves 3 µm along x; its first sample there is null, so the drift counts from the next."""
    from i2snake.recording.plots import read_global_trace, read_nullspace_trace

    q = [0.0, 0.5, 0.0, -1.2, 0.0, 0.8, 0.0]
    times = [round(0.01 * k, 2) for k in range(61)]
    wrench = {"force_n": [0.0, 0.0, 1.5], "torque_nm": [0.0, 0.0, 0.0]}
    tips = []
    for t in times:
        x = 0.1 + (3e-6 if t >= 0.5 else 0.0)
        tips.append((t, _tip(t, actual=(None, 0.2, 0.3) if t == 0.4 else (x, 0.2, 0.3))))
    path = _write(
        tmp_path / "r.mcap",
        tips=tips,
        modes=[(0.0, {"mode": "none"}), (0.1, {"mode": "global"}), (0.4, {"mode": "nullspace"})],
        wrenches=[(t, wrench) for t in times],
        measured=[(t, {"arm_rad": q}) for t in times],
    )
    push = read_global_trace(path)
    assert push is not None and push.episodes == [pytest.approx((0.1, 0.4))]
    inside = (push.t_model >= 0.1) & (push.t_model < 0.4)
    # (the bilinear transform of a held input acts from half a 50 µs step earlier)
    t = np.maximum(push.t_model[inside] - 0.1 - 25e-6, 0.0)
    expected = (1.5 - 0.1) / 8.0 * (1.0 - np.exp(-8.0 * t / 0.5))
    assert np.abs(push.model_speed_m_s[inside] - expected).max() < 5e-8  # (1.1e-8: Tustin)
    assert push.model_speed_max_m_s > 0.1  # (it did move)
    assert np.nanmax(push.speed_m_s) < 1e-12
    assert np.allclose(push.steady_speed_m_s, 1.4 / 8.0)
    ns = read_nullspace_trace(path)
    assert ns is not None and ns.episodes == [pytest.approx((0.4, 0.6))]
    assert ns.tip_drift_max_m == pytest.approx(3e-6, abs=1e-12)
    assert ns.elbow_travel_max_m == 0.0


def test_a_measured_field_of_another_shape_is_one_line(tmp_path):
    wrench = {"force_n": [0.0, 0.0, 1.0], "torque_nm": [0.0, 0.0, 0.0]}
    path = _write(
        tmp_path / "r.mcap",
        tips=TIPS,
        modes=HANDS_ON,
        wrenches=[(0.0, wrench)],
        measured=[(0.0, {"arm_rad": [0.0] * 7}), (0.15, {"arm_rad": [0.0] * 6})],
    )
    with pytest.raises(RecordingError) as err:
        plot_recording(path, tmp_path / "plots")
    text = str(err.value)
    assert text.startswith(f"{path}: /measured message at t=0.150 s: field 'arm_rad'"), text
    assert "\n" not in text
    assert not (tmp_path / "plots").exists()  # checked before anything is written


def test_the_field_helper_gives_nan_where_null_is_allowed(tmp_path):
    path = _write(
        tmp_path / "r.mcap",
        tips=[(0.0, _tip(0.0)), (0.1, _tip(0.1, actual=(1, None, 3), desired=[4, 5, 6]))],
    )
    rec = read_recording(path)
    desired = rec.field("/tip", "desired_m", 3, nullable=True)
    assert desired.shape == (2, 3) and np.isnan(desired[0]).all()
    assert desired[1].tolist() == [4, 5, 6]
    actual = rec.field("/tip", "actual_m", 3)
    assert actual[1, 0] == 1 and np.isnan(actual[1, 1])
    assert rec.field("/tip", "rcm_error_m").tolist() == [0.001, 0.001]
    with pytest.raises(RecordingError, match=r"t=0\.000 s: field 'desired_m': expected a list"):
        rec.field("/tip", "desired_m", 3)  # null is refused unless the caller allows it


@pytest.mark.parametrize(
    ("message", "words"),
    [
        ({"position": [1, 2, 3]}, "field 'actual_m': missing"),  # a foreign /tip topic
        (_tip(0, actual=(0.1, 0.2)), "field 'actual_m': expected a list of 3 numbers, got [0.1"),
        ({**_tip(0), "actual_m": [[1, 2, 3]] * 3}, "expected a list of 3 numbers, got [[1"),
        ({**_tip(0), "actual_m": "here"}, 'expected a list of 3 numbers, got "here"'),
        ({**_tip(0), "actual_m": [1, True, 3]}, "expected a list of 3 numbers"),
        ({**_tip(0), "rcm_error_m": [0.1]}, "field 'rcm_error_m': expected a number, got [0.1]"),
        ({**_tip(0), "desired_m": [1, 2]}, "field 'desired_m': expected a list of 3 numbers"),
    ],
)
def test_a_tip_field_of_another_shape_is_one_line(tmp_path, message, words):
    path = _write(tmp_path / "r.mcap", tips=[(0.0, _tip(0.0)), (0.25, message)])
    with pytest.raises(RecordingError) as err:
        plot_recording(path, tmp_path / "plots")
    text = str(err.value)
    assert text.startswith(f"{path}: /tip message at t=0.250 s: ") and words in text, text
    assert "\n" not in text
    assert not (tmp_path / "plots").exists()  # checked before anything is written


def test_a_foreign_message_that_is_not_an_object_is_one_line(tmp_path):
    with Recorder(tmp_path / "list.mcap") as rec:
        rec.write("/tip", 0.0, _tip(0.0))
        rec._writer.add_message(  # a JSON array where i2snake writes an object
            channel_id=rec._channels["/tip"], log_time=10**8, publish_time=10**8, data=b"[1, 2]"
        )
    with pytest.raises(RecordingError, match=r"t=0\.100 s: .*not a JSON object \(got \[1, 2\]\)"):
        plot_recording(tmp_path / "list.mcap", tmp_path / "plots")


def test_a_wrench_of_another_shape_is_one_line(tmp_path):
    path = _write(
        tmp_path / "r.mcap", tips=[(0.0, _tip(0.0))], wrenches=[(0.5, {"force_n": [1.0, 2.0]})]
    )
    with pytest.raises(RecordingError, match=r"/wrench message at t=0\.500 s: field 'force_n'"):
        plot_recording(path, tmp_path / "plots")


@pytest.mark.parametrize(
    ("mode", "words"),
    [
        ({"mode": "turbo"}, "unknown mode 'turbo' (valid: none, global, teleop, nullspace)"),
        ({"mode": ["teleop"]}, "unknown mode ['teleop']"),
        ({"pedal": "teleop"}, "field 'mode': missing"),
    ],
)
def test_an_unknown_mode_is_named(tmp_path, mode, words):
    path = _write(
        tmp_path / "r.mcap",
        tips=[(0.0, _tip(0.0))],
        modes=[(0.0, {"mode": "none"}), (1.5, mode)],
    )
    with pytest.raises(RecordingError) as err:
        plot_recording(path, tmp_path / "plots")
    assert f"{path}: /mode message at t=1.500 s: " in str(err.value) and words in str(err.value)


# --- replay (every check here runs before the simulation) -----------------------------------


@pytest.fixture
def scripted_meta(tmp_path) -> dict:
    """The metadata ``i2snake simulate --record`` writes (session.run_scenario)."""
    (tmp_path / "m.csv").write_text(MASTER_CSV)
    (tmp_path / "s.yaml").write_text(
        "scenario:\n  name: t\n  master: m.csv\n  phantom: false\n  duration: 1.0\n"
    )
    sc = load_scenario(tmp_path / "s.yaml")
    return {
        "version": "0.1.0",
        "scenario": to_dict(sc),
        "scenario_file": sc.source,
        "master_csv": MASTER_CSV,
        "wrench_csv": "",
    }


@pytest.fixture
def no_rerun(monkeypatch):
    """Fail the test if replay gets as far as running the simulation."""
    import i2snake.runtime.session as session

    def run_scenario(*a, **kw):
        raise AssertionError("replay ran the simulation on a recording it should refuse")

    monkeypatch.setattr(session, "run_scenario", run_scenario)


@pytest.mark.parametrize(
    ("key", "value", "words"),
    [
        ("scenario", ["name", "t"], "metadata 'scenario' is not a mapping (got list)"),
        ("scenario", "t", "metadata 'scenario' is not a mapping (got str)"),
        ("master_csv", ["t,x"], "metadata 'master_csv' is not text (got list)"),
        ("master_csv", None, "metadata 'master_csv' is not text (got NoneType)"),
        ("wrench_csv", {"t": 0}, "metadata 'wrench_csv' is not text (got dict)"),
        ("scenario_file", 3, "metadata 'scenario_file' is not text (got int)"),
    ],
)
def test_replay_refuses_malformed_metadata(tmp_path, scripted_meta, no_rerun, key, value, words):
    path = _write(
        tmp_path / "r.mcap", tips=[(0.0, _tip(0.0))], metadata={**scripted_meta, key: value}
    )
    with pytest.raises(RecordingError, match=re.escape(f"{path}: {words}")):
        replay_recording(path)


@pytest.mark.parametrize(
    ("message", "words"),
    [
        (_tip(0, actual=(0.1, 0.2)), "field 'actual_m': expected a list of 3 numbers"),
        ({"position": [1, 2, 3]}, "field 'actual_m': missing"),
    ],
)
def test_replay_checks_the_recorded_tip_before_the_rerun(
    tmp_path, scripted_meta, no_rerun, message, words
):
    path = _write(
        tmp_path / "r.mcap", tips=[(0.0, _tip(0.0)), (0.5, message)], metadata=scripted_meta
    )
    with pytest.raises(RecordingError, match=re.escape(f"{path}: /tip message at t=0.500 s: ")):
        replay_recording(path)
    with pytest.raises(RecordingError, match=re.escape(words)):
        replay_recording(path)


@pytest.mark.parametrize(
    ("metadata", "source"),
    [
        # what session.run_live_master writes (teleop --record with an OpenIGTLink master)
        ({"version": "0.1.0", "scene": "ent", "live_master": "igtl"}, "a live master (igtl)"),
        # what gui_session.run_gui writes
        ({"scene": "ent", "gui": True}, "the GUI's keyboard master (teleop --gui)"),
    ],
)
def test_replay_of_a_live_teleop_recording_says_why_not(tmp_path, no_rerun, metadata, source):
    path = _write(tmp_path / "r.mcap", tips=[(0.0, _tip(0.0))], metadata=metadata)
    with pytest.raises(RecordingError) as err:
        replay_recording(path)
    assert str(err.value) == (
        f"{path}: recorded from {source}: only scripted runs (i2snake simulate, teleop "
        "--headless on a script) can be replayed; plot it with i2snake plot"
    )
    assert "not recorded by i2snake" not in str(err.value)
    assert len(plot_recording(path, tmp_path / "plots")) == 4  # what the message offers works


@pytest.mark.parametrize(
    ("backend", "reported"),
    [
        ({"backend": "real (emulated devices)"}, "real (emulated devices)"),  # emulated_session
        ({}, "sim"),  # session.run_scenario writes no 'backend'
    ],
)
def test_replay_reports_the_recorded_backend(
    tmp_path, scripted_meta, monkeypatch, backend, reported
):
    import i2snake.runtime.session as session

    # a whole run: its tips up to the scenario's 1.0 s (one that ends early was stopped, and
    # is re-run only as far as it went)
    tips = [(k * 0.25, _tip(k * 0.25, actual=(0.1, 0.2, 0.3 + 0.001 * k))) for k in range(5)]
    path = _write(tmp_path / "r.mcap", tips=tips, metadata={**scripted_meta, **backend})
    runs = []

    def run_scenario(scenario, *, record, master, wrench, duration, **copies):
        """The re-run, 1 mm off in z at the last sample, without a simulation."""
        runs.append(duration)
        _write(record, tips=[*tips[:-1], (1.0, _tip(1.0, actual=(0.1, 0.2, 0.305)))])
        return type("Summary", (), {"contract": lambda self: {"ticks": 5}, "fault": ""})(), None

    monkeypatch.setattr(session, "run_scenario", run_scenario)
    report = replay_recording(path)
    assert runs == [1.0] and report["samples"] == 5
    assert report["tip_deviation_max_m"] == pytest.approx(0.001)
    assert report["backend"] == reported
    if reported == "sim":
        assert "note" not in report
    else:
        assert "re-run in the simulator" in report["note"] and reported in report["note"]
