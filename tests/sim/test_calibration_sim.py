"""``i2snake calibrate --backend sim`` end to end on PyBullet (DIRECT), ground truth hidden.

The procedures see only the rig's devices; the world's ``ground_truth_*`` methods are made to
raise while the commands run, and the truth of the tendons is read only after the last
physics step of the sweep.  Short sweeps keep this file around half a minute.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from i2snake.cli import main

from i2snake.calibration.files import load_calibration
from i2snake.sim import calibration_devices
from i2snake.sim.world import World

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture()
def hidden_truth(monkeypatch):
    """World.ground_truth_* raise (nothing in a calibration run may read them)."""
    for name in [n for n in dir(World) if n.startswith("ground_truth_")]:

        def refuse(*a, _n=name, **k):
            raise AssertionError(f"World.{_n} read during a calibration run")

        monkeypatch.setattr(World, name, refuse)


def _run(*args: str):
    return CliRunner().invoke(main, list(args), catch_exceptions=False)


def test_tendons_cli_contract_and_recovery(tmp_path, hidden_truth, monkeypatch):
    reads = []
    original = calibration_devices.true_tendons

    worlds = []

    def spy(world, section):
        reads.append(world.steps)
        worlds.append(world)
        out = original(world, section)
        world.step(1)  # any step after this read would show as a later step count
        return out

    monkeypatch.setattr(calibration_devices, "true_tendons", spy)
    out = tmp_path / "calib.yaml"
    res = _run(
        "calibrate", "tendons", "--backend", "sim", "--scene", "ent", "--sweep", "short",
        "--json", "--out", str(out),
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    assert set(doc) == {"dofs", "file"} and doc["file"] == str(out)
    assert [d["name"] for d in doc["dofs"]] == list(calibration_devices.ACTUATED)
    for d in doc["dofs"]:
        assert set(d) == {
            "name", "backlash_rad", "backlash_std_rad", "gain", "gain_std", "offset_rad",
            "offset_std_rad", "rms_residual_rad", "backlash_true_rad", "gain_true",
            "compliance_true_m_per_n",
        }  # fmt: skip
        assert abs(d["backlash_rad"] - d["backlash_true_rad"]) <= 0.10 * d["backlash_true_rad"], d
        assert abs(d["gain"] - d["gain_true"]) <= 0.02 * d["gain_true"], d
        assert 0 < d["backlash_std_rad"] < 0.05 * d["backlash_rad"] and 0 < d["gain_std"] < 0.01
        # the ent scene's tendons stretch (all but the roll's): the fit takes it as more play
        # than the transmission's, by more than its noise (--help); the roll's is the truth
        z = (d["backlash_rad"] - d["backlash_true_rad"]) / d["backlash_std_rad"]
        assert z > 0.5 if d["compliance_true_m_per_n"] > 0 else abs(z) < 3, d
    # the truth is read once, after the sweep: no step but the spy's own came after it
    assert len(reads) == 1 and worlds[0].steps == reads[0] + 1 and reads[0] > 10000
    # the true values are the scene's play [m at the capstan] over the actuation radius
    sc = calibration_devices.load_scene("ent")
    pf = sc.load_platform().snake.tendons
    play = np.add(sc.transmission.ground_truth_backlash, sc.transmission.ground_truth_elongation)
    radius = [pf.roll_pulley_radius] + [pf.actuation_radius] * 6
    assert [d["backlash_true_rad"] for d in doc["dofs"]] == pytest.approx(play / radius)
    calib = load_calibration(out)
    assert calib.devices == {"snake": "sim snake motors"}
    by_name = {d["name"]: d for d in doc["dofs"]}
    for e in calib.tendons.dofs:
        assert e.backlash_rad == pytest.approx(by_name[e.name]["backlash_rad"])
        assert e.gain == pytest.approx(by_name[e.name]["gain"])


def test_without_the_tendons_stretch_each_fit_is_within_three_sigma_of_the_truth(
    tmp_path, hidden_truth
):
    # the ± is the fit's noise: honest where the model is the truth (a copy of the ent scene
    # whose tendons do not stretch; with the stretch, the test above)
    text = (ROOT / "scenes" / "ent.yaml").read_text()
    stretch = "ground_truth_compliance: [0.0, 2.0e-6, 2.0e-6, 2.0e-6, 2.0e-6, 2.0e-6, 2.0e-6]"
    assert stretch in text
    scene = tmp_path / "stiff.yaml"
    scene.write_text(text.replace(stretch, "ground_truth_compliance: [0, 0, 0, 0, 0, 0, 0]"))
    res = _run(
        "calibrate", "tendons", "--scene", str(scene), "--sweep", "short", "--json",
        "--out", str(tmp_path / "calib.yaml"),
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    for d in json.loads(res.stdout)["dofs"]:
        assert d["compliance_true_m_per_n"] == 0.0
        assert abs(d["backlash_rad"] - d["backlash_true_rad"]) < 3 * d["backlash_std_rad"], d
        assert abs(d["gain"] - d["gain_true"]) < 3 * d["gain_std"], d


def test_stuck_dof_stops_naming_it_and_keeps_the_file(tmp_path, hidden_truth):
    out = tmp_path / "calib.yaml"
    out.write_bytes(b"calibration: {version: 1}\n# previous, must survive byte for byte\n")
    before = out.read_bytes()
    res = _run(
        "calibrate", "tendons", "--backend", "sim", "--sweep", "short",
        "--sim-jam", "proximal_A", "--out", str(out),
    )  # fmt: skip
    assert res.exit_code == 1
    assert "DOF 'proximal_A'" in res.output and "no motion measured" in res.output
    assert "Traceback" not in res.output
    assert out.read_bytes() == before


def test_master_registration_within_1mm_and_half_degree(tmp_path, hidden_truth):
    res = _run(
        "calibrate", "master", "--backend", "sim", "--json", "--out", str(tmp_path / "c.yaml")
    )
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    T, Tt = np.array(doc["T_monitor_tracker"]), np.array(doc["T_monitor_tracker_true"])
    # independent errors: rotation angle of R·Rtᵀ, and where the fit maps the hand's start
    c = (np.trace(T[:3, :3] @ Tt[:3, :3].T) - 1) / 2
    assert math.degrees(math.acos(min(1.0, c))) < 0.5
    p0 = np.linalg.inv(Tt)[:3, 3]  # tracker coordinates of the true monitor origin
    assert np.linalg.norm(T[:3, :3] @ p0 + T[:3, 3]) < 1e-3
    assert not np.allclose(Tt, np.eye(4), atol=0.1)  # a non-trivial hidden transform


def test_ft_bias_within_the_sensor_noise(tmp_path, hidden_truth):
    res = _run("calibrate", "ft", "--backend", "sim", "--json", "--out", str(tmp_path / "c.yaml"))
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    err = np.abs(np.subtract(doc["bias"], doc["bias_true"]))
    noise = np.array(doc["noise_std"])
    assert np.all(noise > 0) and np.all(err < noise)
    assert max(abs(g) for g in doc["gain_error"]) < 0.01  # known loads read back


def test_homing_finds_the_hidden_offsets(tmp_path, hidden_truth):
    res = _run("calibrate", "home", "--backend", "sim", "--json", "--out", str(tmp_path / "c.yaml"))
    assert res.exit_code == 0, res.output
    axes = json.loads(res.stdout)["axes"]
    assert len(axes) == 7
    for a in axes:
        assert abs(a["offset_rad"] - a["offset_true_rad"]) < 1e-3
    assert max(abs(a["offset_true_rad"]) for a in axes) > 0.01  # offsets are really there


def test_tendon_calibration_halves_the_teleop_tip_error():
    """The shipped insertion scenario (ENT transmission: backlash + compliance; insertion,
    then right/left and up/down), with and without the shipped sim calibration."""
    from i2snake.runtime.session import run_scenario
    from i2snake.teleop.config import load_scenario

    sc = load_scenario(ROOT / "scenarios" / "insertion_calibrated.yaml")
    assert sc.calibration and not sc.ideal_transmission and not sc.phantom
    plain, _ = run_scenario(sc, calibration="")
    comp, _ = run_scenario(sc)
    assert plain.tip_tracking_error_mean_m > 1e-3  # the transmission really spoils tracking
    assert comp.tip_tracking_error_mean_m <= 0.5 * plain.tip_tracking_error_mean_m
    assert comp.tip_tracking_error_max_m <= 0.5 * plain.tip_tracking_error_max_m
    assert comp.limit_violations == 0 and comp.holds == 0
