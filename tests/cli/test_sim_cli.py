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
