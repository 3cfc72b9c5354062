"""Mode machine, clutched master mapping and the script formats (pure; properties with
hypothesis)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from i2snake.backends.base import Pedal
from i2snake.errors import InvalidInput
from i2snake.teleop.mapping import ClutchedMapping
from i2snake.teleop.modes import Mode, ModeMachine, mode_for
from i2snake.teleop.scripts import MasterScript, ScriptError, WrenchScript

# -- modes ----------------------------------------------------------------------------------


def test_a_mode_is_active_only_while_its_pedal_is_held():
    mm = ModeMachine()
    assert mm.update(0.0, []) is None and mm.mode is Mode.NONE
    ch = mm.update(0.1, [Pedal.TELEOP])
    assert ch is not None and (ch.previous, ch.current) == (Mode.NONE, Mode.TELEOP)
    assert mm.update(0.2, [Pedal.TELEOP]) is None
    ch = mm.update(0.3, [])
    assert ch.current is Mode.NONE
    assert mm.seconds[Mode.TELEOP] == pytest.approx(0.2)


@given(st.sets(st.sampled_from(list(Pedal))))
def test_two_pedals_select_nothing(held):
    expect = {Pedal.GLOBAL: Mode.GLOBAL, Pedal.TELEOP: Mode.TELEOP, Pedal.NULLSPACE: Mode.NULLSPACE}
    assert mode_for(held) is (expect[next(iter(held))] if len(held) == 1 else Mode.NONE)


def test_switching_pedals_passes_through_a_change_every_time():
    mm = ModeMachine()
    seq = [[Pedal.GLOBAL], [Pedal.GLOBAL, Pedal.TELEOP], [Pedal.TELEOP], [Pedal.NULLSPACE]]
    changes = [mm.update(0.1 * i, held) for i, held in enumerate(seq)]
    assert [c.current for c in changes] == [Mode.GLOBAL, Mode.NONE, Mode.TELEOP, Mode.NULLSPACE]


# -- mapping --------------------------------------------------------------------------------

unit = st.floats(-1, 1, allow_nan=False)
vec3 = st.tuples(unit, unit, unit).map(np.array)


def _pose(p, rotvec):
    T = np.eye(4)
    T[:3, :3] = pin.exp3(np.asarray(rotvec, dtype=float))
    T[:3, 3] = p
    return T


CAM = _pose([0.1, -0.2, 0.9], [0.3, -1.2, 0.5])
TARGET = _pose([0.05, 0.0, 0.8], [2.0, 0.1, -0.4])
R_MT = pin.exp3(np.array([0.0, 0.0, 1.1]))


@settings(max_examples=60, deadline=None)
@given(dp=vec3, rot0=vec3, scale=st.floats(0.05, 2.0))
def test_translation_is_scaled_in_the_camera_frame_and_never_turns_the_target(dp, rot0, scale):
    m = ClutchedMapping(scale=scale, R_monitor_tracker=R_MT)
    M0 = _pose([0.3, 0.1, 0.2], rot0)
    m.engage(M0, CAM, TARGET)
    M1 = M0.copy()
    M1[:3, 3] += 0.1 * dp
    X = m.target(M1)
    assert np.allclose(X[:3, :3], TARGET[:3, :3], atol=1e-12)  # decoupled
    d_cam = CAM[:3, :3].T @ (X[:3, 3] - TARGET[:3, 3])
    assert np.allclose(d_cam, scale * R_MT @ (0.1 * dp), atol=1e-12)


@settings(max_examples=60, deadline=None)
@given(w=vec3, rot0=vec3)
def test_rotation_turns_about_the_same_camera_axes_and_never_moves_the_target(w, rot0):
    m = ClutchedMapping(scale=0.4, R_monitor_tracker=R_MT)
    M0 = _pose([0.3, 0.1, 0.2], rot0)
    m.engage(M0, CAM, TARGET)
    M1 = M0.copy()
    M1[:3, :3] = pin.exp3(0.5 * w) @ M0[:3, :3]  # the hand turns by 0.5·w in tracker axes
    X = m.target(M1)
    assert np.allclose(X[:3, 3], TARGET[:3, 3], atol=1e-12)
    dR_world = X[:3, :3] @ TARGET[:3, :3].T
    axis_cam = CAM[:3, :3].T @ pin.log3(dR_world)
    assert np.allclose(axis_cam, R_MT @ (0.5 * w), atol=1e-9)


def test_a_scaled_rotation_turns_on_steadily_through_a_full_turn_of_the_hand():
    """rotation_scale 0.5: the hand turning steadily through 360° (1° per sample) turns the
    target steadily through 180°.  Before, the rotation since the press was scaled through
    log3, which wraps at 180°: from 170° to 190° the target flipped from +85° to −85°."""
    m = ClutchedMapping(scale=0.4, rotation_scale=0.5, R_monitor_tracker=R_MT)
    M0 = _pose([0.3, 0.1, 0.2], [0.4, -0.3, 0.2])
    m.engage(M0, CAM, TARGET)
    axis = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])  # tracker axes
    A = CAM[:3, :3] @ R_MT
    worst = 0.0
    for deg in range(1, 361):
        M = M0.copy()
        M[:3, :3] = pin.exp3(np.radians(deg) * axis) @ M0[:3, :3]
        X = m.target(M)
        want = pin.exp3(0.5 * np.radians(deg) * (A @ axis)) @ TARGET[:3, :3]
        worst = max(worst, float(np.linalg.norm(pin.log3(X[:3, :3] @ want.T))))
        assert np.allclose(X[:3, 3], TARGET[:3, 3], atol=1e-12)
    assert worst < 1e-9
    # half a turn of the target at the full turn of the hand
    turned = pin.log3(m.target(M)[:3, :3] @ TARGET[:3, :3].T)
    assert np.linalg.norm(turned) == pytest.approx(np.pi, abs=1e-9)


def test_a_scaled_rotation_is_the_scaled_angle_about_the_same_axis():
    m = ClutchedMapping(rotation_scale=0.3, R_monitor_tracker=R_MT)
    M0 = _pose([0.0, 0.0, 0.0], [0.1, 0.2, 0.3])
    m.engage(M0, CAM, TARGET)
    assert np.allclose(m.target(M0), TARGET, atol=1e-15)  # no jump at the press
    w = np.array([0.2, -0.6, 0.4])
    M1 = M0.copy()
    M1[:3, :3] = pin.exp3(w) @ M0[:3, :3]
    X = m.target(M1)
    axis_cam = CAM[:3, :3].T @ pin.log3(X[:3, :3] @ TARGET[:3, :3].T)
    assert np.allclose(axis_cam, R_MT @ (0.3 * w), atol=1e-9)
    assert np.allclose(m.target(M1), X, atol=1e-15)  # the same sample again: the same target


def test_engaging_never_jumps_and_rescaling_reanchors():
    m = ClutchedMapping(scale=0.3)
    M0 = _pose([0.2, 0.2, 0.2], [0.1, 0.2, 0.3])
    m.engage(M0, CAM, TARGET)
    assert np.allclose(m.target(M0), TARGET, atol=1e-15)  # no jump at the press
    M1 = _pose([0.25, 0.2, 0.2], [0.1, 0.2, 0.3])
    X1 = m.target(M1)
    m.set_scale(0.6, M1, X1)
    assert np.allclose(m.target(M1), X1, atol=1e-15)  # no jump when the scale changes
    M2 = _pose([0.30, 0.2, 0.2], [0.1, 0.2, 0.3])
    assert np.linalg.norm(m.target(M2)[:3, 3] - X1[:3, 3]) == pytest.approx(0.6 * 0.05)


def test_hand_right_moves_target_right_in_the_image():
    """Monitor axes = camera axes: +x of the monitor is the image's right."""
    m = ClutchedMapping(scale=1.0)
    M0 = np.eye(4)
    m.engage(M0, CAM, TARGET)
    M1 = M0.copy()
    M1[0, 3] = 0.01
    d_cam = CAM[:3, :3].T @ (m.target(M1)[:3, 3] - TARGET[:3, 3])
    assert d_cam == pytest.approx([0.01, 0, 0], abs=1e-12)


def test_mapping_refuses_bad_input():
    with pytest.raises(InvalidInput):
        ClutchedMapping(scale=0)
    with pytest.raises(InvalidInput):
        ClutchedMapping(R_monitor_tracker=2 * np.eye(3))
    m = ClutchedMapping()
    with pytest.raises(InvalidInput, match="not engaged"):
        m.target(np.eye(4))


# -- scripts --------------------------------------------------------------------------------

MASTER = "t,x,y,z,qx,qy,qz,qw,grip,pedal\n0,0,0,0,0,0,0,1,0,none\n1,0.1,0,0,0,0,0.7071068,0.7071068,0.5,teleop\n"


def test_master_script_interpolates_and_holds_pedals(tmp_path):
    p = tmp_path / "m.csv"
    p.write_text(MASTER)
    s = MasterScript.load(p)
    T = s.pose(0.5)
    assert T[:3, 3] == pytest.approx([0.05, 0, 0])
    assert np.linalg.norm(pin.log3(T[:3, :3])) == pytest.approx(
        np.pi / 4, abs=1e-6
    )  # slerp halfway
    assert s.grip_at(0.5) == pytest.approx(0.25)
    assert s.pedals_at(0.99) == frozenset() and s.pedals_at(1.0) == {Pedal.TELEOP}
    assert s.pedals_at(7.0) == {Pedal.TELEOP}  # holds after the end


@pytest.mark.parametrize(
    ("text", "words"),
    [
        ("t,x,y\n0,0,0\n", "line 1: expected header"),
        (
            MASTER + "2,0,0,0,0,0,0,1,0,clutch\n",
            "line 4: column 'pedal': expected one of none, global, teleop, nullspace",
        ),
        (MASTER + "2,0,zero,0,0,0,0,1,0,none\n", "line 4: column 'y': expected a number"),
        (MASTER + "0.5,0,0,0,0,0,0,1,0,none\n", "line 4: column 't': times must increase"),
        (MASTER + "2,0,0,0,0,0,0,2,0,none\n", "line 4: columns qx..qw: expected a unit quaternion"),
        (MASTER + "2,0,0,0\n", "line 4: expected 10 values"),
        ("", "empty file"),
    ],
)
def test_malformed_master_csv_is_one_line(tmp_path, text, words):
    p = tmp_path / "m.csv"
    p.write_text(text)
    with pytest.raises(ScriptError) as err:
        MasterScript.load(p)
    assert words in str(err.value) and "\n" not in str(err.value)
    assert str(err.value).startswith(str(p))


def test_a_byte_order_mark_is_not_part_of_the_header(tmp_path):
    """Excel's "CSV UTF-8" starts the file with one; the header looked right and was refused."""
    p = tmp_path / "m.csv"
    p.write_bytes(b"\xef\xbb\xbf" + MASTER.encode())
    assert MasterScript.load(p).duration == MasterScript.load(p, MASTER).duration > 0


@pytest.mark.parametrize("newline", ["\r", "\r\n"])
def test_old_mac_and_windows_line_endings_read_as_lines(tmp_path, newline):
    # a lone \r (an old Mac export) raised the csv module's error as a traceback
    p = tmp_path / "m.csv"
    p.write_bytes(MASTER.replace("\n", newline).encode())
    got, want = MasterScript.load(p), MasterScript.load(p, MASTER)
    assert np.array_equal(got.t, want.t) and got.pedal == want.pedal and len(got.t) > 1
    bad = tmp_path / "b.csv"  # a NUL byte: one line too
    bad.write_bytes(MASTER.encode().replace(b"0,", b"0\x00,", 1))
    with pytest.raises(ScriptError, match=r"line 2: column 't': expected a number"):
        MasterScript.load(bad)


def test_what_a_run_holds_past_its_scripts_is_said_only_where_it_can_move_the_platform():
    from i2snake.teleop.scripts import held_past_the_end

    m = MasterScript.load("m.csv", MASTER)  # ends at 1 s with the teleop pedal held
    # a held teleop pedal with a still master moves nothing; a push back at zero is none
    w = WrenchScript.load(
        "w.csv", "t,fx,fy,fz,tx,ty,tz\n0,0,0,0,0,0,0\n0.5,2,0,0,0,0,0\n1,0,0,0,0,0,0\n"
    )
    assert held_past_the_end(m, w, 6.0) == []
    hands_on = MasterScript.load("m.csv", MASTER.replace("0.5,teleop", "0.5,global"))
    late = WrenchScript.load("w.csv", "t,fx,fy,fz,tx,ty,tz\n0,0,0,0,0,0,0\n1,2,0,0,0,0,0\n")
    master, wrench = held_past_the_end(hands_on, late, 3.0)
    assert "ends at 1 s with pedal 'global' pressed; the run lasts 3 s" in master
    assert "ends at 1 s with (2, 0, 0, 0, 0, 0) [N, N·m] on the handle" in wrench
    assert held_past_the_end(hands_on, late, 1.0) == []  # the run ends with the scripts


@pytest.mark.parametrize(
    ("content", "words"),
    [
        (b"\x89MCAP0\r\n\x01rest", "an MCAP recording, not a CSV script; re-run a recording"),
        (b"t,x\n\xff\xfe\x00", "not UTF-8 text (byte 4)"),
        (None, "is a folder, not a CSV file"),
    ],
)
def test_a_file_that_is_not_a_csv_is_named_for_what_it_is(tmp_path, content, words):
    p = tmp_path / "m"
    if content is None:
        p.mkdir()
    else:
        p.write_bytes(content)
    with pytest.raises(ScriptError) as err:
        MasterScript.load(p)
    assert words in str(err.value) and "\n" not in str(err.value), str(err.value)


def test_wrench_script(tmp_path):
    p = tmp_path / "w.csv"
    p.write_text("t,fx,fy,fz,tx,ty,tz\n0,0,0,0,0,0,0\n2,2,0,0,0,0,0.2\n")
    w = WrenchScript.load(p)
    assert w.at(1.0) == pytest.approx([1, 0, 0, 0, 0, 0.1])
    p.write_text("t,fx,fy,fz,tx,ty,tz\n0,0,0,0,nan,0,0\n")
    with pytest.raises(ScriptError, match="line 2: column 'tx': expected a finite number"):
        WrenchScript.load(p)


def test_wrench_script_interpolates_as_numpy_does(tmp_path):
    # before, between, on and after the rows
    p = tmp_path / "w.csv"
    p.write_text(
        "t,fx,fy,fz,tx,ty,tz\n0,0,1,0,0,0,0\n1,2,1,0,0,0,0.2\n1.5,5,0,0,0,0,0\n3,-1,0,4,0,0.1,0\n"
    )
    w = WrenchScript.load(p)
    rng = np.random.default_rng(3)
    for t in [*rng.uniform(-1.0, 4.0, 300), 0.0, 1.0, 1.5, 3.0]:
        expected = [np.interp(t, w.t, w.wrench[:, k]) for k in range(6)]
        np.testing.assert_allclose(w.at(t), expected, rtol=0, atol=1e-12)


def test_mode_machine_sees_the_same_pedal_set_as_the_same_mode():
    """A pedal source that hands back the same frozenset every tick is answered without
    re-deciding; a new set (equal or not) is decided again."""
    mm = ModeMachine()
    held = frozenset({Pedal.TELEOP})
    assert mm.update(0.0, held).current is Mode.TELEOP
    assert mm.update(0.001, held) is None and mm.mode is Mode.TELEOP
    assert mm.update(0.002, frozenset({Pedal.TELEOP})) is None
    assert mm.update(0.003, [Pedal.TELEOP, Pedal.GLOBAL]).current is Mode.NONE
    assert mm.update(0.004, held).current is Mode.TELEOP
    assert mm.seconds[Mode.TELEOP] == pytest.approx(0.003)


# -- the tracker's noise on a scripted master ---------------------------------------------------
STILL = "t,x,y,z,qx,qy,qz,qw,grip,pedal\n0,0.1,0.2,0.3,0,0,0,1,0,teleop\n"


def _still_script():
    return MasterScript.load("still.csv", STILL)


def test_tracker_noise_has_the_sigma_asked_and_no_bias():
    from i2snake.teleop.scripted import TrackerNoise

    n = TrackerNoise(1.4e-3, 2e-3, rate=100.0, seed=7)
    T0 = np.eye(4)
    T0[:3, 3] = (0.1, 0.2, 0.3)
    dp, w = [], []
    for k in range(4000):
        T = n.apply(T0, (k + 0.5) / 100.0)
        dp.append(T[:3, 3] - T0[:3, 3])
        w.append(pin.log3(T[:3, :3]))
        np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-12)
    dp, w = np.array(dp), np.array(w)
    # σ within 5 % on each axis (4000 samples: the estimate's own spread is 1.1 %)
    np.testing.assert_allclose(dp.std(axis=0), 1.4e-3, rtol=0.05)
    np.testing.assert_allclose(w.std(axis=0), 2e-3, rtol=0.05)
    assert np.abs(dp.mean(axis=0)).max() < 4 * 1.4e-3 / np.sqrt(4000)
    # independent samples: the lag-1 correlation is that of noise, not of a walk
    assert abs(np.corrcoef(dp[:-1, 0], dp[1:, 0])[0, 1]) < 0.06


def test_tracker_noise_is_held_over_a_sample_and_the_same_whatever_the_reads():
    from i2snake.teleop.scripted import TrackerNoise

    a = TrackerNoise(1e-3, 1e-3, rate=100.0, seed=3)
    b = TrackerNoise(1e-3, 1e-3, rate=100.0, seed=3)
    T0 = np.eye(4)
    first = a.apply(T0, 0.052)
    np.testing.assert_array_equal(a.apply(T0, 0.0599), first)  # the same 10 ms sample
    assert not np.array_equal(a.apply(T0, 0.06), first)  # the next one
    # read in another order, and by another reader with the same seed: the same noise
    np.testing.assert_array_equal(b.apply(T0, 0.31), a.apply(T0, 0.31))
    np.testing.assert_array_equal(b.apply(T0, 0.05), first)
    c = TrackerNoise(1e-3, 1e-3, rate=100.0, seed=4)
    assert not np.array_equal(c.apply(T0, 0.05), first)
    np.testing.assert_array_equal(T0, np.eye(4))  # the pose given is not changed


def test_a_scripted_master_carries_the_noise_and_none_without_it(tmp_path):
    from i2snake.teleop.config import load_scenario
    from i2snake.teleop.scripted import ScriptedMaster, tracker_noise

    (tmp_path / "m.csv").write_text(STILL)
    yml = tmp_path / "s.yaml"
    yml.write_text("scenario:\n  name: n\n  master: m.csv\n  duration: 1.0\n")
    assert tracker_noise(load_scenario(yml)) is None
    yml.write_text(
        "scenario:\n  name: n\n  master: m.csv\n  duration: 1.0\n  seed: 2\n"
        "  master_noise: {position: 0.0014}\n"
    )
    sc = load_scenario(yml)
    noise = tracker_noise(sc)
    assert noise is not None and noise.seed == 2 and noise.rate == sc.teleop.rates.master
    t = [0.0]
    m = ScriptedMaster(_still_script(), lambda: t[0], noise=noise)
    offsets = []
    for k in range(200):
        t[0] = k / 100.0
        s = m.read()
        offsets.append(s.T_tracker_master[:3, 3] - (0.1, 0.2, 0.3))
        np.testing.assert_allclose(s.T_tracker_master[:3, :3], np.eye(3), atol=1e-15)
    assert 0.9e-3 < np.array(offsets).std() < 1.9e-3


@pytest.mark.parametrize(
    ("noise", "key"),
    [("{position: -0.001}", "position"), ("{position: 0.5}", "position"), ("{rotation: 2}", "rotation"),
     ("{position: 1mm}", "position")],
)  # fmt: skip
def test_a_bad_master_noise_names_its_key(tmp_path, noise, key):
    from i2snake.errors import ConfigError
    from i2snake.teleop.config import load_scenario

    (tmp_path / "m.csv").write_text(STILL)
    yml = tmp_path / "s.yaml"
    yml.write_text(
        f"scenario:\n  name: n\n  master: m.csv\n  duration: 1.0\n  master_noise: {noise}\n"
    )
    with pytest.raises(ConfigError, match=rf"master_noise\.{key}"):
        load_scenario(yml)


@pytest.mark.parametrize("name", ['""', '"  "'])
def test_a_scenario_without_a_name_is_refused_by_its_key(tmp_path, name):
    """An empty name made a JUnit suite named "" (and a recording labelled by nothing)."""
    from i2snake.errors import ConfigError
    from i2snake.teleop.config import load_scenario

    (tmp_path / "m.csv").write_text(STILL)
    yml = tmp_path / "s.yaml"
    yml.write_text(f"scenario:\n  name: {name}\n  master: m.csv\n  duration: 1.0\n")
    with pytest.raises(ConfigError, match=r"scenario\.name: expected a name, got an empty one"):
        load_scenario(yml)
