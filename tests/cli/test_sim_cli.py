"""The simulator's commands (click CliRunner)."""

from __future__ import annotations

import json

import pytest
from click.testing import CliRunner
from i2snake.cli import main


@pytest.mark.parametrize(
    "args",
    [
        ["scene", "--help"],
        ["scene", "list", "--help"],
        ["scene", "show", "--help"],
        ["sim", "--help"],
        ["bench", "sim", "--help"],
    ],
)
def test_help(args):
    r = CliRunner().invoke(main, args)
    assert r.exit_code == 0, r.output
    assert "Usage" in r.output


def test_scene_list_json():
    r = CliRunner().invoke(main, ["scene", "list", "--json"])
    assert r.exit_code == 0, r.output
    rows = json.loads(r.stdout)
    assert any(row["name"] == "ent" and row["error"] is None for row in rows)


@pytest.mark.sim
@pytest.mark.parametrize("camera", ["tip", "overview"])
def test_scene_show_writes_a_png(tmp_path, camera):
    out = tmp_path / "x.png"
    r = CliRunner().invoke(
        main, ["scene", "show", "ent", "--camera", camera, "--out", str(out), "--settle", "0.01"]
    )
    assert r.exit_code == 0, r.output
    data = out.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    assert int.from_bytes(data[16:20], "big") == 640 and int.from_bytes(data[20:24], "big") == 480


def test_scene_show_writes_the_format_its_name_says(tmp_path):
    """x.jpg held PNG bytes; a name of no image format is refused before the render."""
    out = tmp_path / "x.jpg"
    r = CliRunner().invoke(main, ["scene", "show", "ent", "--out", str(out), "--settle", "0"])
    assert r.exit_code == 0, r.output
    assert out.read_bytes()[:3] == b"\xff\xd8\xff"  # JPEG's start-of-image marker
    r = CliRunner().invoke(main, ["scene", "show", "ent", "--out", str(tmp_path / "x.gif")])
    assert r.exit_code == 1 and "a .png or .jpg file name" in r.output, r.output


@pytest.mark.sim
def test_sim_runs_headless_json():
    r = CliRunner().invoke(main, ["sim", "--scene", "ent", "--duration", "0.2", "--json"])
    assert r.exit_code == 0, r.output
    doc = json.loads(r.stdout)
    assert doc["sim_time"] == pytest.approx(0.2) and doc["steps"] == 200
    assert doc["max_arm_error"] < 1e-3


def test_bad_scene_is_one_line(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text("kind: simulator\nplacement: {}\nphantom: {}\nunknown_thing: 1\n")
    r = CliRunner().invoke(main, ["sim", "--scene", str(p), "--duration", "0.01"])
    assert r.exit_code == 1
    assert "unknown_thing" in r.output and str(p) in r.output
    assert "Traceback" not in r.output


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["teleop", "--headless", "--duration", "nan"], "'nan' is not a finite number"),
        (["teleop", "--headless", "--duration", "inf"], "'inf' is not a finite number"),
        (["sim", "--duration", "nan"], "'nan' is not a finite number"),
        (["sim", "--duration", "0"], "0.0 is not in the range 0.0<x<=3600.0"),  # 'rtf 0.00'
        (["sim", "--duration", "1e9"], "not in the range 0.0<x<=3600.0"),  # 32 years of it
        (["sim", "--duration", "1e-4"], "shorter than one physics step (1 ms"),  # 0 steps
        (["teleop", "--master", "igtl://localhost:99999"], "Port out of range"),
        # the scene given on the command line: not blamed on the demo scenario
        (["teleop", "--headless", "--scene", "nope"], "unknown scene 'nope'; valid: ent"),
        (["teleop", "--headless", "--scene", "nope.yaml"], "--scene nope.yaml: file not found"),
        (["teleop", "--master", "igtl://localhost:abc"], "expected igtl://HOST:PORT"),
        (["teleop", "--master", "igtl://[::1:5"], "expected igtl://HOST:PORT"),
        (  # it ran the simulator instead, and said "simulated"
            ["teleop", "--backend", "real", "--emulate", "--master", "igtl://127.0.0.1:18950"],
            "--master igtl:// with --backend real --emulate: the emulated platform plays",
        ),
        (["scene", "show", "ent", "--out", "x.png", "--settle", "inf"], "0.0<=x<=600.0"),
        (["scene", "show", "ent", "--out", "x.png", "--settle", "-5"], "0.0<=x<=600.0"),
        (["tendons", "--samples", "5", "--seed", "-1"], "-1 is not in the range x>=0"),
        (["fk", "--q", "0,,0,0,0,0,0,0"], "value 2 of '0,,0,0,0,0,0,0' is empty"),
        (["fk", "--q", "0,0,0,0,0,0,0,"], "value 8 of '0,0,0,0,0,0,0,' is empty"),
        # hours of simulation with no end in sight: a scenario's own bound
        (["teleop", "--headless", "--duration", "100000"], "at most 3600 s in simulation"),
        # one 1 ms tick, and a pass: at least one master period, as a scenario file
        (
            ["teleop", "--headless", "--duration", "0.001"],
            "--duration: expected at least one master period (0.01 s at teleop.rates.master = "
            "100 Hz), got 0.001 s",
        ),
    ],
)
def test_bad_option_values_are_one_line_errors(args, words):
    r = CliRunner().invoke(main, args)
    assert r.exit_code == 2 or r.exit_code == 1, r.output
    assert words in r.output and "Traceback" not in r.output
    assert r.exception is None or isinstance(r.exception, SystemExit)


@pytest.mark.parametrize(
    ("extra", "words"),
    [
        ("  seed: -1\n", "scenario.seed: expected a number >= 0"),
        ("  start: {snake: [9, 0, 0, 0, 0, 0, 0]}\n", "scenario.start.snake: joint 'roll' = 9"),
        ("  teleop: {rates: {admittance_dt: 0.01}}\n", "rates.admittance_dt: 0.01 does not fit"),
        ("  teleop: {rates: {master: 300}}\n", "rates.master: 300 does not fit the 1 ms tick"),
        (
            "  criteria: {reach_target: {name: nowhere, tolerance: 0.03}}\n",
            "unknown target 'nowhere'; the scene has: lesion, mouth",
        ),
        ("  duration: 0.05\n", "key 'duration' appears twice"),
        ("  scene: nope\n", "s.yaml: scenario.scene: unknown scene 'nope'; shipped: ent"),
        (  # (it said "…/ent.yaml: file not found", naming no key)
            "  scene: ent.yaml\n",
            "/ent.yaml: file not found (a shipped scene is named without .yaml: ent)",
        ),
        (  # millimetres typed for metres (it named neither file nor key)
            "  start: {insertion: -330}\n",
            "s.yaml: scenario.start.insertion: the iiwa cannot put the snake base -330.000 m",
        ),
        ("criteria: {rcm_error_max: 1.0e-3}\n", "criteria: unknown top-level key"),
    ],
)
def test_scenario_values_that_cannot_run_as_written_are_refused(tmp_path, extra, words):
    """Each of these ran before: a negative seed raised deep inside numpy, a start shape
    beyond the limits was clamped by the sim, a 10 ms admittance step in 1 ms ticks ran ten
    times faster than time, a 300 Hz master was read at 333 Hz."""
    (tmp_path / "m.csv").write_text("t,x,y,z,qx,qy,qz,qw,grip,pedal\n0,0,0,0,0,0,0,1,0,none\n")
    (tmp_path / "s.yaml").write_text(
        "scenario:\n  name: t\n  master: m.csv\n  duration: 0.05\n" + extra
    )
    r = CliRunner().invoke(main, ["simulate", str(tmp_path / "s.yaml")])
    assert r.exit_code == 1 and words in r.output, r.output
    assert r.exception is None or isinstance(r.exception, SystemExit)


def test_a_headless_run_with_duration_and_calibration_replays_whole(tmp_path):
    """The recording's scenario carries the --duration and --calibration the run used:
    replayed without them it had stopped at the script's length, or run uncalibrated."""
    from i2snake.recording.mcap_log import read_recording
    from i2snake.resources import scenarios_dir

    rec = tmp_path / "r.mcap"
    cal = scenarios_dir() / "calibrations" / "insertion_calibrated.yaml"
    r = CliRunner().invoke(
        main,
        [
            "teleop",
            "--headless",
            "--duration",
            "1.5",
            "--calibration",
            str(cal),
            "--record",
            str(rec),
        ],
    )
    assert r.exit_code == 0, r.output
    sc = read_recording(rec).metadata["scenario"]
    assert sc["duration"] == 1.5 and sc["calibration"] == str(cal.resolve())
    r = CliRunner().invoke(main, ["replay", str(rec), "--json"])
    assert r.exit_code == 0, r.output
    doc = json.loads(r.stdout)
    assert doc["samples"] == 150 and doc["tip_deviation_max_m"] == 0.0 and not doc["truncated"]


def _one_row_scenario(tmp_path, extra=""):
    (tmp_path / "m.csv").write_text("t,x,y,z,qx,qy,qz,qw,grip,pedal\n0,0,0,0,0,0,0,1,0,none\n")
    (tmp_path / "s.yaml").write_text(
        "scenario:\n  name: t\n  master: m.csv\n  duration: 0.05\n" + extra
    )
    return tmp_path / "s.yaml"


def test_a_junit_report_that_cannot_be_written_is_refused_before_the_run(tmp_path, monkeypatch):
    from i2snake.runtime import session

    def must_not_run(*a, **k):
        raise AssertionError("ran a scenario whose report could not be written")

    monkeypatch.setattr(session, "run_scenario", must_not_run)
    sc = _one_row_scenario(tmp_path)
    (tmp_path / "file").write_text("")
    r = CliRunner().invoke(main, ["simulate", str(sc), "--junit", str(tmp_path / "file" / "r.xml")])
    assert r.exit_code == 1 and "--junit" in r.output and "cannot write in" in r.output, r.output
    assert r.exception is None or isinstance(r.exception, SystemExit)


def test_a_folder_named_like_a_shipped_scene_or_scenario_is_not_taken_for_it(tmp_path, monkeypatch):
    from i2snake.config.placement import scene_path
    from i2snake.resources import scenes_dir

    for name in ("ent", "nullspace_elbow"):
        (tmp_path / name).mkdir()
    monkeypatch.chdir(tmp_path)
    assert scene_path("ent") == scenes_dir() / "ent.yaml"
    r = CliRunner().invoke(main, ["simulate", "nullspace_elbow", "--junit", "/proc/x/r.xml"])
    assert "cannot write in" in r.output, r.output  # found the shipped scenario, then the check


def test_a_bare_name_is_the_shipped_scenario_else_name_yaml_in_the_working_folder(
    tmp_path, monkeypatch
):
    """``simulate mine`` looked for the shipped scenarios/mine.yaml only, not ./mine.yaml."""
    import shutil
    from pathlib import Path

    from i2snake.errors import I2SnakeError
    from i2snake.resources import scenarios_dir
    from i2snake.runtime import session

    ran = []

    def note_the_file(sc, **kw):
        ran.append(Path(sc.source).resolve())
        raise I2SnakeError("noted")

    monkeypatch.setattr(session, "run_scenario", note_the_file)
    mine = _one_row_scenario(tmp_path).rename(tmp_path / "mine.yaml")
    shutil.copy(mine, tmp_path / "nullspace_elbow.yaml")  # a file named like a shipped one
    monkeypatch.chdir(tmp_path)
    for arg, want in [
        ("mine", mine),
        ("nullspace_elbow", scenarios_dir() / "nullspace_elbow.yaml"),  # the shipped one wins
        ("nullspace_elbow.yaml", tmp_path / "nullspace_elbow.yaml"),  # a file, as written
        ("./mine.yaml", mine),
    ]:
        r = CliRunner().invoke(main, ["simulate", arg])
        assert r.exit_code == 1 and "noted" in r.output, (arg, r.output)
        assert ran.pop() == want.resolve(), arg
    r = CliRunner().invoke(main, ["simulate", "nope"])
    assert r.exit_code == 1 and not ran, r.output
    assert "unknown scenario 'nope': not a shipped one (demo, " in r.output
    assert f"and no nope.yaml in the working folder {tmp_path}" in " ".join(r.output.split())
    assert "simulate my_test" in main.commands["simulate"].help  # the rule is in --help


@pytest.mark.parametrize("command", ["simulate", "teleop"])
def test_an_existing_recording_is_refused_before_the_run_and_kept(tmp_path, monkeypatch, command):
    """A repeated command with the same --record would have truncated the first recording."""
    from i2snake.runtime import session

    def must_not_run(*a, **k):
        raise AssertionError("ran although its recording would be refused")

    monkeypatch.setattr(session, "run_scenario", must_not_run)
    sc = _one_row_scenario(tmp_path)
    rec = tmp_path / "r.mcap"
    rec.write_bytes(b"a recording")
    args = [str(sc)] if command == "simulate" else ["--headless"]
    r = CliRunner().invoke(main, [command, *args, "--record", str(rec)])
    assert r.exit_code == 1 and "already exists" in r.output and "--overwrite" in r.output, r.output
    assert r.exception is None or isinstance(r.exception, SystemExit)
    assert rec.read_bytes() == b"a recording"


def test_overwrite_replaces_a_recording_but_never_an_input(tmp_path):
    sc = _one_row_scenario(tmp_path)
    rec = tmp_path / "r.mcap"
    rec.write_bytes(b"an old recording")
    r = CliRunner().invoke(main, ["simulate", str(sc), "--record", str(rec), "--overwrite"])
    assert r.exit_code == 0, r.output
    assert rec.read_bytes()[:8] == b"\x89MCAP0\r\n"  # a new recording, not the old bytes
    for victim in (sc, tmp_path / "m.csv"):
        before = victim.read_bytes()
        r = CliRunner().invoke(main, ["simulate", str(sc), "--record", str(victim), "--overwrite"])
        assert r.exit_code == 1 and "one of this run's inputs" in r.output, r.output
        assert victim.read_bytes() == before


def test_every_short_help_is_a_whole_phrase_and_every_shipped_scenario_is_named():
    """click cuts a command's one-line help at its first full stop: "Fig. 6" became "Fig."."""
    import click

    from i2snake.resources import scenarios_dir

    def walk(cmd, name):
        yield name, cmd
        if isinstance(cmd, click.Group):
            for sub, c in cmd.commands.items():
                yield from walk(c, f"{name} {sub}")

    for name, cmd in walk(main, "i2snake"):
        short = cmd.get_short_help_str(limit=200)
        assert short and not short.endswith(("Fig.", "Figs.", "e.g.", "i.e.", "vs.")), (name, short)
    text = main.commands["simulate"].help
    for p in scenarios_dir().glob("*.yaml"):
        assert p.stem in text, p.stem


def test_a_junit_report_and_a_recording_go_into_a_folder_still_to_be_made(tmp_path):
    """Checked writable up front as a folder to make, then written without making it: the
    run passed and exited 1, like a failed criterion."""
    sc = _one_row_scenario(tmp_path)
    report = tmp_path / "reports" / "ci" / "junit.xml"
    r = CliRunner().invoke(main, ["simulate", str(sc), "--junit", str(report)])
    assert r.exit_code == 0, r.output
    assert "<testsuite" in report.read_text()
    # and a recording the same (it was refused: "cannot write (No such file or directory)")
    from i2snake.recording.mcap_log import read_recording

    rec = tmp_path / "runs" / "today" / "r.mcap"
    r = CliRunner().invoke(main, ["simulate", str(sc), "--record", str(rec)])
    assert r.exit_code == 0, r.output
    assert read_recording(rec).topic("/tip")


@pytest.mark.sim
def test_a_headless_sim_prints_its_json_alone_and_nothing_on_stderr(tmp_path):
    # a real process (the native writes go to its file descriptors, which CliRunner does not
    # see): PyBullet's build-time line at import came on stderr with every command
    import subprocess
    import sys

    cli = [sys.executable, "-c", "from i2snake.cli import main; main()"]
    out = subprocess.run(
        [*cli, "sim", "--duration", "0.01", "--json"],
        capture_output=True,
        text=True,
        check=False,
        cwd=tmp_path,  # (not a checkout: its i2snake/ would shadow the installed package)
    )
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout)["steps"] == 10
    assert out.stderr == ""


def test_a_scenario_that_cannot_run_is_a_junit_error_not_a_failure(tmp_path):
    # a CI saw a broken scenario as a failed test (exit 1, no report at all)
    import xml.etree.ElementTree as ET

    sc = _one_row_scenario(tmp_path, "  criteria: {tip_trackin_error_max: 0.005}\n")
    report = tmp_path / "reports" / "junit.xml"
    r = CliRunner().invoke(main, ["simulate", str(sc), "--junit", str(report)])
    assert r.exit_code == 1 and "unknown key" in r.output, r.output
    suite = ET.parse(report).getroot()
    assert (suite.get("tests"), suite.get("failures"), suite.get("errors")) == ("1", "0", "1")
    (case,) = suite.findall("testcase")
    assert case.get("name") == "scenario" and case.get("classname") == "t"  # scenario.name
    assert "tip_trackin_error_max: unknown key" in case.find("error").get("message")
    # a missing scenario file too
    r = CliRunner().invoke(main, ["simulate", str(tmp_path / "no.yaml"), "--junit", str(report)])
    assert r.exit_code == 1
    assert ET.parse(report).getroot().get("errors") == "1"


def test_a_criterion_not_measured_keeps_its_name_in_junit_and_json(tmp_path):
    import xml.etree.ElementTree as ET

    sc = _one_row_scenario(tmp_path, "  criteria: {tip_tracking_error_max: 0.005}\n")
    report = tmp_path / "junit.xml"
    r = CliRunner().invoke(main, ["simulate", str(sc), "--json", "--junit", str(report)])
    assert r.exit_code == 1, r.output
    (row,) = [c for c in json.loads(r.stdout)["criteria"] if not c["passed"]]
    assert row["name"] == "tip_tracking_error_max_m (not measured: no teleop mode)"
    assert row["criterion"] == "tip_tracking_error_max_m"
    suite = ET.parse(report).getroot()
    assert suite.get("errors") == "0" and suite.get("failures") == "1"
    names = [c.get("name") for c in suite.findall("testcase")]
    assert names == ["tip_tracking_error_max_m", "limit_violations"]
    failed = suite.find("testcase/failure").get("message")
    assert failed.startswith("tip_tracking_error_max_m (not measured: no teleop mode) = nan")


def test_a_junit_report_is_never_written_over_an_input(tmp_path):
    sc = _one_row_scenario(tmp_path)
    before = sc.read_text()
    for target in (sc, tmp_path / "m.csv"):
        r = CliRunner().invoke(main, ["simulate", str(sc), "--junit", str(target)])
        assert r.exit_code == 1 and "one of this run's inputs" in r.output, r.output
    assert sc.read_text() == before
    bad = tmp_path / "bad.yaml"
    bad.write_text("scenario: [\n")
    r = CliRunner().invoke(main, ["simulate", str(bad), "--junit", str(bad)])
    assert r.exit_code == 1 and bad.read_text() == "scenario: [\n"  # (its error, not a report)


def test_a_junit_report_spares_a_scenario_named_without_yaml_its_scene_and_the_recording(
    tmp_path, monkeypatch
):
    # `simulate my_test --junit my_test.yaml` wrote the error report over the broken
    # my_test.yaml; --junit onto the scene file replaced the scene, onto --record the recording
    import shutil

    from i2snake.resources import scenes_dir

    monkeypatch.chdir(tmp_path)
    (tmp_path / "m.csv").write_text("t,x,y,z,qx,qy,qz,qw,grip,pedal\n0,0,0,0,0,0,0,1,0,none\n")
    broken = "scenario:\n  name: t\n  master: m.csv\n  duraton: 1.0\n"
    (tmp_path / "my_test.yaml").write_text(broken)
    r = CliRunner().invoke(main, ["simulate", "my_test", "--junit", "my_test.yaml"])
    assert r.exit_code == 1 and "one of this run's inputs" in r.output, r.output
    assert (tmp_path / "my_test.yaml").read_text() == broken
    shutil.copy(scenes_dir() / "ent.yaml", tmp_path / "room.yaml")
    scene = (tmp_path / "room.yaml").read_text()
    (tmp_path / "ok.yaml").write_text(
        "scenario:\n  name: t\n  scene: room.yaml\n  master: m.csv\n  duration: 0.05\n"
    )
    r = CliRunner().invoke(main, ["simulate", "ok.yaml", "--junit", "room.yaml"])
    assert r.exit_code == 1 and "one of this run's inputs" in r.output, r.output
    assert (tmp_path / "room.yaml").read_text() == scene
    r = CliRunner().invoke(main, ["simulate", "ok.yaml", "--record", "r.mcap", "--junit", "r.mcap"])
    assert r.exit_code == 1 and "that is the --record file" in r.output, r.output
    assert not (tmp_path / "r.mcap").exists()
    # the suite of a scenario that cannot load is named as when it runs (scenario.name)
    (tmp_path / "named.yaml").write_text(broken.replace("name: t", "name: my_run"))
    CliRunner().invoke(main, ["simulate", "named.yaml", "--junit", "j.xml"])
    assert '<testsuite name="my_run"' in (tmp_path / "j.xml").read_text()


def _scenarios_for_ci(tmp_path):
    """Three scenario files of a CI's kind: one that passes, one that fails a criterion, one
    that cannot run."""
    (tmp_path / "m.csv").write_text("t,x,y,z,qx,qy,qz,qw,grip,pedal\n0,0,0,0,0,0,0,1,0,none\n")
    files = {}
    for name, extra in (
        ("ok", "  criteria: {no_limit_violations: true}\n"),
        ("fails", "  criteria: {tip_tracking_error_max: 0.005}\n"),  # never measured: fails
        ("broken", "  duraton: 1.0\n"),
    ):
        duration = "" if name == "broken" else "  duration: 0.05\n"
        files[name] = tmp_path / f"{name}.yaml"
        files[name].write_text(f"scenario:\n  name: {name}\n  master: m.csv\n" + duration + extra)
    return files


def test_several_scenarios_run_to_the_end_with_a_suite_each_and_exit_1(tmp_path):
    """A CI runs its scenarios in one call: each runs even after one before it failed or
    could not run; the report has a test suite each, the JSON a document each, the exit
    code is 1, and a table ends the run."""
    import xml.etree.ElementTree as ET

    f = _scenarios_for_ci(tmp_path)
    report = tmp_path / "reports" / "sim.xml"
    args = ["simulate", str(f["fails"]), str(f["broken"]), str(f["ok"]), "--junit", str(report)]
    r = CliRunner().invoke(main, args)
    assert r.exit_code == 1, r.output
    assert "[3/3] ok" in r.stdout and "1 of 3 scenarios passed" in r.stdout, r.stdout
    assert "Error: broken:" in r.stderr and "duraton: unknown key" in r.stderr, r.stderr
    root = ET.parse(report).getroot()
    assert root.tag == "testsuites"
    suites = {s.get("name"): s for s in root.findall("testsuite")}
    assert list(suites) == ["fails", "broken", "ok"]
    assert (suites["fails"].get("failures"), suites["fails"].get("errors")) == ("1", "0")
    assert (suites["broken"].get("failures"), suites["broken"].get("errors")) == ("0", "1")
    assert (suites["ok"].get("failures"), suites["ok"].get("errors")) == ("0", "0")
    for name, suite in suites.items():  # the file: two scenarios of one name told apart
        (prop,) = suite.findall("properties/property")
        assert (prop.get("name"), prop.get("value")) == ("file", str(f[name]))
    r = CliRunner().invoke(main, [*args[:4], "--json"])
    assert r.exit_code == 1
    doc = json.loads(r.stdout)
    assert doc["passed"] is False
    assert [(d["scenario"], d["passed"]) for d in doc["scenarios"]] == [
        ("fails", False),
        ("broken", False),
        ("ok", True),
    ]
    assert "duraton: unknown key" in doc["scenarios"][1]["error"]
    assert doc["scenarios"][2]["criteria"][0]["criterion"] == "limit_violations"
    # all passing: exit 0
    r = CliRunner().invoke(main, ["simulate", str(f["ok"]), str(f["ok"]), "--junit", str(report)])
    assert r.exit_code == 0, r.output
    assert len(ET.parse(report).getroot().findall("testsuite")) == 2


def test_several_scenarios_refuse_a_record_and_a_report_over_any_ones_input(tmp_path, monkeypatch):
    from i2snake.runtime import session

    def must_not_run(*a, **k):
        raise AssertionError("ran a scenario of a run that is refused")

    monkeypatch.setattr(session, "run_scenario", must_not_run)
    f = _scenarios_for_ci(tmp_path)
    two = [str(f["ok"]), str(f["fails"])]
    r = CliRunner().invoke(main, ["simulate", *two, "--record", str(tmp_path / "r.mcap")])
    assert r.exit_code == 2 and "--record takes one scenario, and 2 are given" in r.output
    master = tmp_path / "m.csv"
    before = master.read_text()
    # the second scenario's master script: refused before the first runs and writes a report
    r = CliRunner().invoke(main, ["simulate", *two, "--junit", str(master)])
    assert r.exit_code == 1 and "one of this run's inputs" in r.output, r.output
    assert master.read_text() == before


def test_a_stop_during_the_second_scenario_keeps_the_first_ones_report(tmp_path, monkeypatch):
    import xml.etree.ElementTree as ET

    from i2snake.runtime import session

    real = session.run_scenario
    calls = []

    def stopped_on_the_second(sc, **kw):
        calls.append(sc.name)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(sc, **kw)

    monkeypatch.setattr(session, "run_scenario", stopped_on_the_second)
    f = _scenarios_for_ci(tmp_path)
    report = tmp_path / "sim.xml"
    r = CliRunner().invoke(
        main, ["simulate", str(f["ok"]), str(f["fails"]), str(f["ok"]), "--junit", str(report)]
    )
    assert calls == ["ok", "fails"]
    assert r.exit_code != 0
    root = ET.parse(report).getroot()
    assert root.tag == "testsuites"  # the report of a run of several, however many ended
    (suite,) = root.findall("testsuite")
    assert suite.get("name") == "ok" and suite.get("errors") == "0"


def test_a_report_is_never_written_over_a_file_a_broken_scenario_names(tmp_path):
    """A scenario that does not load (a typo in a key) still names its master and scene:
    --junit onto either was replaced by the report, with one scenario or several; and a file
    that is not a report is not replaced either."""
    f = _scenarios_for_ci(tmp_path)
    master = tmp_path / "m.csv"
    before = master.read_text()
    for args in ([str(f["broken"])], [str(f["ok"]), str(f["broken"])]):
        r = CliRunner().invoke(main, ["simulate", *args, "--junit", str(master)])
        assert r.exit_code == 1 and "one of this run's inputs" in r.output, r.output
        assert master.read_text() == before
    notes = tmp_path / "notes.txt"
    notes.write_text("my notes\n")
    r = CliRunner().invoke(main, ["simulate", str(f["ok"]), "--junit", str(notes)])
    assert r.exit_code == 1 and "not a JUnit report" in r.output, r.output
    assert notes.read_text() == "my notes\n"
    r = CliRunner().invoke(main, ["simulate", str(f["ok"]), str(f["ok"]), "--ft-samples"])
    assert r.exit_code == 2 and "--ft-samples goes with --record" in r.output, r.output


def test_several_scenarios_go_on_past_a_bug_and_a_report_that_cannot_be_written(
    tmp_path, monkeypatch
):
    """An error of ours in one scenario is its error suite (with its traceback on stderr),
    and the others run; a report that cannot be written mid-run is said once, the
    scenarios go on, their JSON is printed, and the run ends in error."""
    import xml.etree.ElementTree as ET

    from i2snake.runtime import session

    real = session.run_scenario
    report = tmp_path / "sim.xml"
    calls = []

    def flaky(sc, **kw):
        calls.append(sc.name)
        if len(calls) == 2:
            raise RuntimeError("a bug")
        return real(sc, **kw)

    monkeypatch.setattr(session, "run_scenario", flaky)
    f = _scenarios_for_ci(tmp_path)
    three = [str(f["ok"]), str(f["ok"]), str(f["ok"])]
    r = CliRunner().invoke(main, ["simulate", *three, "--junit", str(report)])
    assert r.exit_code == 1 and len(calls) == 3, r.output
    assert "Traceback" in r.stderr and "Error: ok: internal error: RuntimeError: a bug" in r.stderr
    errors = [s.get("errors") for s in ET.parse(report).getroot().findall("testsuite")]
    assert errors == ["0", "1", "0"]

    def report_becomes_a_folder(sc, **kw):
        calls.append(sc.name)
        if report.exists() and not report.is_dir():
            report.unlink()
            report.mkdir()
        return real(sc, **kw)

    monkeypatch.setattr(session, "run_scenario", report_becomes_a_folder)
    calls.clear()
    r = CliRunner().invoke(main, ["simulate", *three, "--junit", str(report), "--json"])
    assert len(calls) == 3 and r.exit_code == 1, r.output
    assert r.stderr.count("cannot write the report") == 1, r.stderr
    assert "the report could not be written" in r.stderr
    doc = json.loads(r.stdout)
    assert [d["passed"] for d in doc["scenarios"]] == [True, True, True]
    assert not list(tmp_path.glob(".sim.xml*"))  # no half-written report left beside it


def test_a_control_character_in_a_name_leaves_the_report_readable(tmp_path):
    import xml.etree.ElementTree as ET

    f = _scenarios_for_ci(tmp_path)
    text = f["ok"].read_text().replace("name: ok", 'name: "o\\x01k"')
    f["ok"].write_text(text)
    report = tmp_path / "r.xml"
    for args in ([str(f["ok"])], [str(f["ok"]), str(f["broken"])]):
        CliRunner().invoke(main, ["simulate", *args, "--junit", str(report)])
        names = [s.get("name") for s in ET.parse(report).getroot().iter("testsuite")]
        assert names[0] == "ok", names
