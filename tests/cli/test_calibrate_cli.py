"""``i2snake calibrate …`` as a user runs it, on in-memory devices put behind
``_make_backends`` (the PyBullet wiring is tested in ``tests/sim/test_calibration_sim.py``)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner
from i2snake.cli import calibrate_cmds, main

from i2snake.calibration.fakes import (
    Clock,
    FakeFT,
    FakeMaster,
    FakeStopMotors,
    FakeTipSensor,
    FakeTransmission,
)
from i2snake.calibration.files import load_calibration
from i2snake.calibration.ft import standard_loads
from i2snake.calibration.procedures import CalibrationRig
from i2snake.model.snake import ACTUATED

BACKLASH = np.array([0.04, 0.06, 0.05, 0.08, 0.03, 0.07, 0.05])
GAIN = np.array([0.97, 0.92, 0.95, 0.90, 0.93, 0.96, 0.94])


def _rig(stuck=()):
    rng = np.random.default_rng(11)
    clock = Clock()
    trans = FakeTransmission(clock, BACKLASH, GAIN, stuck=stuck)
    sensor = FakeTipSensor(trans, rng)
    ftd = FakeFT(clock, rng, bias=[0.5, -0.2, 1.0, 0.01, 0.02, -0.01], noise=np.full(6, 1e-3))
    T = np.eye(4)
    T[:3, :3] = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]
    T[:3, 3] = [0.1, -0.2, 0.3]
    m = FakeMaster(clock, rng, T)
    stops = FakeStopMotors(clock, [0.02, -0.03], [0.6, -0.6])

    def advance():
        trans.step()
        m.step()

    return {
        "tendons": CalibrationRig(
            snake=trans,
            pose_sensor=sensor,
            advance=advance,
            ground_truth_tendons=lambda: {
                n: (b, g) for n, b, g in zip(ACTUATED, BACKLASH, GAIN, strict=True)
            },
        ),
        "ft": CalibrationRig(
            force_sensor=ftd,
            advance=ftd.step,
            apply_load=ftd.apply,
            known_loads=standard_loads(),
            ground_truth_ft_bias=lambda: ftd.ground_truth_bias,
        ),
        "master": CalibrationRig(
            master=m, advance=advance, guide=m.guide, ground_truth_T_monitor_tracker=lambda: T
        ),
        "home": CalibrationRig(
            snake=stops,
            advance=stops.step,
            homing_stops={"m0": 0.6, "m1": -0.6},
            homing_threshold=0.1,
            ground_truth_homing_offsets=lambda: {"m0": 0.02, "m1": -0.03},
        ),
    }


@pytest.fixture()
def run():
    runner = CliRunner()

    def _run(*args):
        return runner.invoke(main, list(args), catch_exceptions=False)

    return _run


@pytest.fixture()
def fake_backends(monkeypatch):
    state = {"stuck": ()}

    def make(backend, scene, command="tendons", **opts):
        assert backend == "sim" and scene == "ent"
        assert command in ("tendons", "ft", "master", "home")
        return state["rig"]

    def use(which, **kw):
        state["rig"] = _rig(**kw)[which]

    monkeypatch.setattr(calibrate_cmds, "_make_backends", make)
    return use


def test_help_of_every_calibrate_command(run):
    for cmd in ((), ("tendons",), ("ft",), ("master",), ("home",)):
        res = run("calibrate", *cmd, "--help")
        assert res.exit_code == 0 and "Usage:" in res.output
    assert "backlash_true_rad" in run("calibrate", "tendons", "--help").output
    assert "--sweep" in run("calibrate", "tendons", "--help").output
    for cmd in ("tendons", "ft", "master", "home"):
        out = run("calibrate", cmd, "--help").output
        assert "--emulate" in out and "--hardware" in out and "--backend real" in out
    ft_help = run("calibrate", "ft", "--help").output
    assert "--cal" in ft_help and "sim only" in ft_help


def test_real_backend_options_are_checked_in_one_line(run, tmp_path):
    """(--backend real itself is tested against the emulators in tests/drivers.)"""
    for args in (
        ("tendons", "--backend", "real", "--sim-jam", "roll"),
        ("tendons", "--backend", "sim", "--emulate"),
        ("ft", "--cal", "x.cal"),
        ("home", "--hardware", "hw.yaml"),
    ):
        res = run("calibrate", *args, "--out", str(tmp_path / "c.yaml"))
        assert res.exit_code == 1, args
        assert res.output.strip().count("\n") == 0 and "Traceback" not in res.output
        assert "--sim-jam" in res.output or "go with --backend real" in res.output
    assert not (tmp_path / "c.yaml").exists()


def test_tendons_json_contract_file_and_plot(run, fake_backends, tmp_path):
    fake_backends("tendons")
    out, plots = tmp_path / "calib.yaml", tmp_path / "plots"
    res = run("calibrate", "tendons", "--json", "--out", str(out), "--plot", str(plots))
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    assert set(doc) == {"dofs", "file"} and doc["file"] == str(out)
    assert [d["name"] for d in doc["dofs"]] == list(ACTUATED)
    for d in doc["dofs"]:
        assert set(d) == {
            "name", "backlash_rad", "backlash_std_rad", "gain", "gain_std", "offset_rad",
            "offset_std_rad", "rms_residual_rad", "backlash_true_rad", "gain_true",
        }  # fmt: skip
        # (no compliance_true_m_per_n: the fakes' tendons do not stretch)
        assert abs(d["backlash_rad"] / d["backlash_true_rad"] - 1) < 0.10
        assert abs(d["gain"] / d["gain_true"] - 1) < 0.02
    calib = load_calibration(out)
    assert calib.devices == {"snake": "fake-snake"}
    assert calib.tendons.dof("middle_A").gain == pytest.approx(doc["dofs"][3]["gain"])
    assert (plots / "tendons.png").read_bytes()[:4] == b"\x89PNG"


def test_stuck_dof_fails_naming_it_and_keeps_the_file(run, fake_backends, tmp_path):
    out = tmp_path / "calib.yaml"
    fake_backends("ft")
    assert run("calibrate", "ft", "--out", str(out)).exit_code == 0
    before = out.read_bytes()
    fake_backends("tendons", stuck=("distal_A",))
    res = run("calibrate", "tendons", "--out", str(out))
    assert res.exit_code == 1
    assert "DOF 'distal_A'" in res.output and "no motion measured" in res.output
    assert "Traceback" not in res.output
    assert out.read_bytes() == before


def test_ft_master_home_json_with_truth(run, fake_backends, tmp_path):
    out = tmp_path / "calib.yaml"
    fake_backends("ft")
    doc = json.loads(run("calibrate", "ft", "--json", "--out", str(out)).stdout)
    assert np.all(np.abs(np.subtract(doc["bias"], doc["bias_true"])) < 1e-3)
    assert doc["max_crosstalk"] < 1e-3

    fake_backends("master")
    doc = json.loads(run("calibrate", "master", "--json", "--out", str(out)).stdout)
    assert doc["translation_error_m"] < 1e-3 and np.degrees(doc["rotation_error_rad"]) < 0.5

    fake_backends("home")
    doc = json.loads(run("calibrate", "home", "--json", "--out", str(out)).stdout)
    offs = {a["name"]: (a["offset_rad"], a["offset_true_rad"]) for a in doc["axes"]}
    for got, true in offs.values():
        assert abs(got - true) < 0.01
    calib = load_calibration(out)
    assert calib.sections() == ["ft", "master", "homing"]
    assert set(calib.devices) == {"force_sensor", "master", "snake"}


def test_tables_for_people(run, fake_backends, tmp_path):
    fake_backends("tendons")
    res = run("calibrate", "tendons", "--out", str(tmp_path / "c.yaml"))
    assert res.exit_code == 0 and "tendon calibration" in res.stdout
    assert "distal_B" in res.stdout and "true gain" in res.stdout
    fake_backends("master")
    for bad in ("3", "0", "-1", "nan"):  # a usage error, before any device starts
        res = run("calibrate", "master", "--out", str(tmp_path / "c.yaml"), "--scale", bad)
        assert res.exit_code == 2 and "--scale" in res.output, res.output
        assert "0.05" in res.output or bad == "nan", res.output


def test_an_out_file_that_cannot_be_written_is_refused_before_anything_moves(
    run, monkeypatch, tmp_path
):
    def must_not_run(*a, **k):
        raise AssertionError("the devices were started for an --out that cannot be written")

    monkeypatch.setattr(calibrate_cmds, "_make_backends", must_not_run)
    bad = tmp_path / "bad.yaml"
    bad.write_text("calibration: {devices: {snake: s}, homing: {date: d, offsets: {roll: x}}}")
    blocked = tmp_path / "file"
    blocked.write_text("")
    good = tmp_path / "c.yaml"
    for args, words in (
        (["--out", str(bad)], "calibration.homing.offsets.roll: expected a number"),
        (["--out", str(blocked / "c.yaml")], "there is no folder"),
        # a mistyped folder is not made (the file would be lost there)
        (["--out", str(tmp_path / "typo" / "c.yaml")], "there is no folder"),
        # nor a --plot DIR that cannot be: the old file would be updated, then the run fail
        (["--out", str(good), "--plot", str(blocked / "plots")], "--plot"),
    ):
        for cmd in ("tendons", "ft", "master", "home"):
            res = run("calibrate", cmd, *args)
            assert res.exit_code == 1 and words in res.output, (cmd, res.output)
            assert "Traceback" not in res.output
    assert not (tmp_path / "typo").exists() and not good.exists()


def test_a_result_that_cannot_be_saved_is_printed_not_lost(
    run, fake_backends, monkeypatch, tmp_path
):
    from i2snake.calibration import files

    def disk_full(*a, **k):
        raise OSError(28, "No space left on device")

    fake_backends("ft")
    monkeypatch.setattr(files, "update_calibration", disk_full)
    res = run("calibrate", "ft", "--out", str(tmp_path / "c.yaml"))
    assert res.exit_code == 1 and "not saved (No space left on device)" in res.output
    printed = res.output[res.output.index("# i2snake calibration file") :]
    p = tmp_path / "pasted.yaml"
    p.write_text(printed)
    assert load_calibration(p).ft.bias  # the whole new section, loadable as it is


def test_ft_keeps_a_tendon_section_made_on_another_snake(run, fake_backends, tmp_path):
    """`calibrate ft` measures no snake: a snake section in the file is not its to drop."""
    out = tmp_path / "calib.yaml"
    fake_backends("tendons")
    assert run("calibrate", "tendons", "--out", str(out)).exit_code == 0
    text = out.read_text().replace("snake: fake-snake", "snake: EPOS2-snake-0042")
    out.write_text(text)
    fake_backends("ft")
    assert run("calibrate", "ft", "--out", str(out)).exit_code == 0
    calib = load_calibration(out)
    assert calib.tendons is not None and calib.ft is not None
    assert calib.devices["snake"] == "EPOS2-snake-0042"


def test_calibrate_payload_in_sim_finds_the_platforms_payload_and_teleop_uses_it(
    tmp_path, payload_scene
):
    """The wrist turned through 7 poses: mass and centre of mass of what hangs on the sensor
    against the simulator's, within a few standard uncertainties; the file's section is then
    what teleoperation takes out (a file that says 0 kg leaves 13.7 N read as a push)."""
    scene = payload_scene(1.4, (0.004, -0.003, 0.09))
    out = tmp_path / "c.yaml"
    res = CliRunner().invoke(
        main,
        ["calibrate", "payload", "--scene", str(scene), "--out", str(out), "--json"],
        catch_exceptions=False,
    )
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    assert abs(doc["mass_kg"] - 1.4) < max(5 * doc["mass_std_kg"], 1e-6), doc
    err = np.abs(np.array(doc["com_m"]) - [0.004, -0.003, 0.09])
    assert np.all(err < 5 * np.array(doc["com_std_m"]) + 1e-7), (err, doc["com_std_m"])
    assert np.allclose(doc["bias"], doc["bias_true"], atol=0.01)
    assert doc["poses"] == 7 and doc["spread_deg"] > 30
    sec = load_calibration(out).payload
    assert sec is not None and sec.mass == pytest.approx(doc["mass_kg"])
    # the file in teleoperation: global positioning, nobody at the handle, no tendon section
    from i2snake.config.scene import load_scene
    from i2snake.recording.mcap_log import read_recording
    from i2snake.runtime.session import run_scenario
    from i2snake.teleop.config import load_scenario

    (tmp_path / "m.csv").write_text(
        "t,x,y,z,qx,qy,qz,qw,grip,pedal\n0,0,0,0,0,0,0,1,0,global\n0.5,0,0,0,0,0,0,1,0,global\n"
    )
    (tmp_path / "s.yaml").write_text(
        f"scenario:\n  name: t\n  scene: {scene}\n  master: m.csv\n  phantom: false\n"
        "  duration: 0.5\n  start: {insertion: -0.45}\n"
    )
    zero = tmp_path / "zero.yaml"
    zero.write_text(out.read_text().replace(f"mass: {sec.mass!r}", "mass: 0.0"))
    assert load_calibration(zero).payload.mass == 0.0
    moved = {}
    for name, cal in (("identified", out), ("zero", zero)):
        rec = tmp_path / f"{name}.mcap"
        run_scenario(
            load_scenario(tmp_path / "s.yaml"),
            record=rec,
            calibration=str(cal),
            scene=load_scene(scene),
        )
        arm = read_recording(rec).field("/command", "arm_rad", 7)
        moved[name] = float(np.abs(arm - arm[0]).max())
    assert moved["identified"] < 1e-4 and moved["zero"] > 1e-2, moved


def test_calibrate_payload_table_keeps_its_units(tmp_path, payload_scene):
    scene = payload_scene(1.4, (0.004, -0.003, 0.09))
    res = CliRunner().invoke(
        main, ["calibrate", "payload", "--scene", str(scene), "--out", str(tmp_path / "c.yaml")]
    )
    assert res.exit_code == 0, res.output
    assert "mass [kg]" in res.output and "com z [mm]" in res.output  # not eaten as markup
    res = CliRunner().invoke(main, ["calibrate", "payload", "--emulate"])
    assert res.exit_code == 1 and "go with --backend real" in res.output, res.output


def test_calibrate_payload_on_the_shipped_scene_saves_an_empty_sensor(tmp_path):
    """The help's own example, on the default scene (nothing on the sensor): it was refused
    ('mass: expected a number >= 0 kg, got -9.3212e-05') and saved nothing."""
    out = tmp_path / "c.yaml"
    res = CliRunner().invoke(main, ["calibrate", "payload", "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert "nothing hangs on the sensor" in res.output
    sec = load_calibration(out).payload
    assert sec is not None and sec.mass == 0.0 and sec.mass_std > 0.0


def test_calibrate_ft_says_when_its_bias_holds_a_payloads_weight(tmp_path, payload_scene):
    """1.4 kg on the sensor: ``calibrate ft``'s bias is the reading at rest, weight and all
    (13.7 N off the bias the simulator hides), and it said nothing of it.  It now says so, and
    where the payload comes from: the file's payload section, else the platform's."""
    scene = payload_scene(1.4, (0.004, -0.003, 0.09))
    out = tmp_path / "c.yaml"

    def ft(*extra):
        args = ["calibrate", "ft", "--scene", str(scene), "--out", str(out), *extra]
        res = CliRunner().invoke(main, args)
        assert res.exit_code == 0, res.output
        return res

    doc = json.loads(ft("--json").stdout)
    assert doc["payload_kg"] == pytest.approx(1.4)
    off = np.linalg.norm(np.array(doc["bias"][:3]) - doc["bias_true"][:3])
    assert off == pytest.approx(1.4 * 9.81, rel=0.01), off  # what the note is about
    assert "1.4 kg hang on the sensor (the platform's mount.payload)" in ft().stderr
    res = CliRunner().invoke(
        main, ["calibrate", "payload", "--scene", str(scene), "--out", str(out)]
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    text = out.read_text()
    mass = load_calibration(out).payload.mass
    out.write_text(text.replace(f"mass: {mass!r}", "mass: 0.9"))
    assert "0.9 kg hang on the sensor (the payload section of" in ft().stderr
    bare = payload_scene(0.0)
    res = CliRunner().invoke(main, ["calibrate", "ft", "--scene", str(bare), "--json",
                                    "--out", str(tmp_path / "bare.yaml")])  # fmt: skip
    assert res.exit_code == 0 and json.loads(res.stdout)["payload_kg"] == 0.0, res.output
    assert "hang on the sensor" not in res.stderr


@pytest.mark.parametrize("command", ["tendons", "ft", "master", "home", "payload"])
def test_calibrating_the_robot_needs_its_hardware_file(tmp_path, command):
    """As ``teleop --backend real``: the shipped hardware file's addresses are examples, and
    a calibration moves the robot (payload turns the wrist 1.2 rad); it went to them."""
    out = tmp_path / "c.yaml"
    res = CliRunner().invoke(main, ["calibrate", command, "--backend", "real", "--out", str(out)])
    assert res.exit_code == 1, res.output
    assert "--hardware FILE" in res.output and "Traceback" not in res.output
    assert not out.exists()


@pytest.mark.parametrize("which", ["tendons", "ft", "master", "home"])
def test_a_table_printed_to_a_log_starts_with_its_title(run, fake_backends, tmp_path, which):
    # the transient progress bar, drawn where stderr is no terminal, left a blank line first
    fake_backends(which)
    res = run("calibrate", which, "--out", str(tmp_path / "calib.yaml"))
    assert res.exit_code == 0, res.output
    first = res.output.splitlines()[0]
    assert "→" in first, res.output[:200]


@pytest.mark.parametrize("saved_first", [False, True])
def test_ctrl_c_in_a_sim_calibration_says_whether_the_file_was_written(
    run, fake_backends, monkeypatch, tmp_path, saved_first
):
    """Ctrl-C during `calibrate … --backend sim` printed click's "Aborted!" and no more: not
    whether the calibration file the user gave was kept, replaced or never made."""
    fake_backends("tendons")
    out = tmp_path / "c.yaml"
    old = "calibration: {version: 1}\n"
    out.write_text(old)

    def interrupted(rig, path, plot_dir):
        if saved_first:  # the stop came after the save, while plotting
            path.write_text("calibration: {version: 1, devices: {}}\n")
        raise KeyboardInterrupt

    monkeypatch.setattr(calibrate_cmds, "run_tendons", interrupted)
    res = run("calibrate", "tendons", "--out", str(out))
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert res.exit_code == 1 and len(lines) == 1, res.output
    if saved_first:
        assert lines[0] == f"Error: stopped (Ctrl-C); {out} was saved before the stop"
    else:
        assert lines[0].startswith(f"Error: stopped (Ctrl-C); {out} was not changed")
        assert out.read_text() == old
