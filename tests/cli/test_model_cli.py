"""The model commands, as a user runs them (click's CliRunner)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from i2snake.cli import main


@pytest.fixture()
def run():
    runner = CliRunner()

    def _run(*args):
        return runner.invoke(main, list(args), catch_exceptions=False)

    return _run


def _all_commands(group, prefix=()):
    for name, cmd in sorted(group.commands.items()):
        yield (*prefix, name)
        if hasattr(cmd, "commands"):
            yield from _all_commands(cmd, (*prefix, name))


def test_help_of_every_command(run):
    res = run("--help")
    assert res.exit_code == 0 and "i²Snake" in res.output
    for path in _all_commands(main):
        res = run(*path, "--help")
        assert res.exit_code == 0, path
        assert "Usage:" in res.output


def test_info_json_reports_the_papers_numbers(run):
    res = run("info", "--json")
    assert res.exit_code == 0
    doc = json.loads(res.stdout)
    s = doc["snake"]
    assert (s["dof"], s["vertebrae"], s["rolling_joints"], s["sections"]) == (7, 13, 12, 3)
    assert s["length_m"] == pytest.approx(0.366, abs=1e-3)
    assert s["outer_diameter_m"] == pytest.approx(0.016)
    assert (s["channels"], s["channel_diameter_m"]) == (4, pytest.approx(0.004))
    assert (s["tendons"], s["motors"]) == (26, 7)
    assert len(s["joint_limits_rad"]) == 7
    assert doc["instrument"] == {
        "count": 2,
        "dof": 5,
        "grasper": True,
        "diameter_m": pytest.approx(0.0038),
    }
    arm = doc["arm"]
    assert arm["dof"] == 7 and "iiwa 14" in arm["model"]
    assert np.degrees(arm["velocity_limits_rad_s"]) == pytest.approx(
        [85, 85, 100, 75, 130, 135, 135]
    )


def test_fk_json_contract(run, snake):
    res = run("fk", "--q", "0,60,0,60,0,60,0", "--deg", "--json")
    assert res.exit_code == 0
    doc = json.loads(res.stdout)
    q = np.radians([0, 60, 0, 60, 0, 60, 0])
    tip = snake.frame_pose(q, "tip")
    assert doc["tip"]["position_m"] == pytest.approx(tip[:3, 3].tolist(), abs=1e-12)
    assert np.array(doc["tip"]["rotation"]) == pytest.approx(tip[:3, :3], abs=1e-12)
    assert set(doc["camera"]) == {"position_m", "rotation"}
    assert set(doc["urdf_joint_positions"]) == set(snake.urdf_joint_names)
    assert math.degrees(doc["bend_angle_rad"]) == pytest.approx(180)  # retroflexed


def test_fk_s_shape_from_the_cli(run):
    res = run("fk", "--q", "0,37,0,-74,0,37,0", "--deg", "--json")
    doc = json.loads(res.stdout)
    assert doc["bend_angle_rad"] == pytest.approx(0, abs=1e-9)  # tip parallel to the base…
    assert doc["tip"]["position_m"][2] < 0.366 - 0.01  # …but the body is curved


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (("fk", "--q", "0,1"), "expected 7 values"),
        (("fk", "--q", "a,b,c,d,e,f,g"), "comma-separated numbers"),
        (("fk", "--q", "0,2,0,0,0,0,0"), "outside its limits"),
        (("info", "--config", "/nonexistent/platform.yaml"), "file not found"),
    ],
)
def test_bad_input_is_one_line_not_a_traceback(run, args, words):
    res = run(*args)
    assert res.exit_code != 0
    assert words in res.output
    assert "Traceback" not in res.output


@pytest.mark.parametrize(
    ("q", "deg", "words"),
    [
        (
            "0,2,0,0,0,0,0",
            False,
            "joint 'proximal_A' = 2 rad is outside its limits [-1.39626 rad, 1.39626 rad]",
        ),
        ("0,200,0,0,0,0,0", True, "joint 'proximal_A' = 200° is outside its limits [-80°, 80°]"),
        ("-2,0,0,0,0,0,0", False, "joint 'roll' = -2 rad is outside its limits [-1.5708 rad,"),
    ],
)
def test_fk_q_beyond_a_limit_is_a_usage_error_in_either_unit(run, q, deg, words):
    """It exited 2 with --deg and 1 without, for the same mistake."""
    res = run("fk", "--q", q, *(["--deg"] if deg else []))
    assert res.exit_code == 2, res.output
    assert f"Invalid value for --q: {words}" in res.output


def test_export_urdf_writes_loadable_files(run, tmp_path):
    res = run("export-urdf", "--out", str(tmp_path / "u"), "--json")
    assert res.exit_code == 0
    files = json.loads(res.stdout)
    for role in ("snake", "instrument", "assembly"):
        text = Path(files[role]).read_text()
        assert text.startswith("<?xml") and "</robot>" in text
    assert (tmp_path / "u" / "meshes" / "link_0.obj").is_file()


def test_tendons_report(run):
    res = run("tendons", "--samples", "50", "--json")
    doc = json.loads(res.stdout)
    assert doc["tendons"] == 26 and len(doc["pairs"]) == 6
    assert all(p["max_slack_m"] < 1e-12 for p in doc["pairs"])  # holes on the rolling-centre line
