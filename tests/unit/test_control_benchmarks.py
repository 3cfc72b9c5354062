"""Benchmark configuration, trajectories and the CSV format."""

from __future__ import annotations

import math

import numpy as np
import pytest
import yaml

from i2snake.control import benchmarks as B
from i2snake.errors import ConfigError, InvalidInput
from i2snake.resources import scenes_dir


@pytest.fixture(scope="module")
def setup():
    cfg = B.load_bench_config()
    return cfg, B.make_setup(cfg)


def test_bench_yaml_does_not_repeat_the_placement() -> None:
    data = yaml.safe_load((scenes_dir() / "bench_ik.yaml").read_text(encoding="utf-8"))
    text = repr(data)
    assert "placement" not in data and "arm_home" not in text and "arm_base" not in text
    assert data["scene"] == "ent"


def test_trajectories_start_at_home_and_the_screw_retroflexes(setup) -> None:
    cfg, s = setup
    T_home = s.home_tip_pose()
    line = B.line_trajectory(s, cfg.ik.line, 10)
    screw = B.screw_trajectory(s, cfg.ik.screw, 10)
    assert np.allclose(line[0], T_home) and np.allclose(screw[0], T_home)
    # the snake base at home: 3 cm outside the mouth along the RCM normal
    T_rcm_sb = np.linalg.inv(s.T_world_rcm) @ s.T_world_arm_base @ s.arm.frame_pose(s.q_arm_home)
    assert T_rcm_sb[2, 3] == pytest.approx(-0.03, abs=1e-6)
    d_rcm = np.linalg.inv(s.T_world_rcm)[:3, :3] @ (line[-1, :3, 3] - line[0, :3, 3])
    assert np.allclose(d_rcm, cfg.ik.line.displacement, atol=1e-12)
    assert B.tip_axis_turn(screw, s.T_world_rcm) > math.radians(110)


def test_csv_round_trip_and_resampling(tmp_path, setup) -> None:
    cfg, s = setup
    poses = B.screw_trajectory(s, cfg.ik.screw, 20)
    path = tmp_path / "screw.csv"
    B.write_trajectory_csv(path, poses)
    assert path.read_text().splitlines()[0] == "x,y,z,qx,qy,qz,qw"
    back = B.read_trajectory_csv(path)
    assert np.abs(back - poses).max() < 1e-14
    again = B.resample(back, 20)
    assert np.abs(again - poses).max() < 1e-12
    finer = B.resample(back, 40)
    assert np.allclose(finer[::2], poses, atol=1e-12)


@pytest.mark.parametrize(
    ("text", "where"),
    [
        ("x,y,z,qx,qy,qz,qw\n0,0,0,0,0,0,1\n1,2,three,0,0,0,1\n", "line 3"),
        ("x,y,z,qx,qy,qz,qw\n0,0,0,0,0,0,1\n1,2,3,0,0,0\n", "line 3"),
        ("x,y,z,qx,qy,qz,qw\n0,0,0,0,0,0,0\n", "line 2"),
        ("a,b,c\n", "line 1"),
    ],
)
def test_malformed_csv_names_file_and_line(tmp_path, text: str, where: str) -> None:
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(ConfigError) as exc:
        B.read_trajectory_csv(path)
    msg = str(exc.value)
    assert str(path) in msg and where in msg and "\n" not in msg


def test_small_ik_cases(setup) -> None:
    cfg, s = setup
    poses = B.line_trajectory(s, cfg.ik.line, 10)
    dual = B.run_ik_case(s, cfg.ik, "line", poses, "dual_step").summary()
    base = B.run_ik_case(s, cfg.ik, "line", poses, "rcm_2d_orth_cart").summary()
    assert dual["rcm_error_max_m"] < 1e-12
    assert dual["tip_error_max_m"] < 1e-4 and base["tip_error_max_m"] < 1e-4
    # the dual step (prismatic virtual joint only) never turns the shaft about the RCM; the
    # whole-chain baselines do (they are free to: only the 2-D offset at the RCM is a task)
    assert dual["shaft_pivot_max_rad"] < 1e-12
    assert base["shaft_pivot_max_rad"] > math.radians(1.0)
    # Locke & Patel with the snake base's orientation held: the dual step's constraint, so
    # it turns the shaft only by its one-step residual
    held = B.run_ik_case(s, cfg.ik, "line", poses, "rcm_2d_orth_cart_fixed_approach").summary()
    assert held["shaft_pivot_max_rad"] < 1e-4  # (2.3e-5 rad here)
    assert held["tip_error_max_m"] < 1e-4
    # step (ii) cut to one iiwa iteration: the arm lags T_vir,p, so the shaft leaves the RCM
    one = B.run_ik_case(s, cfg.ik, "line", poses, "dual_step_one_arm_iteration").summary()
    assert 1e-12 < one["rcm_error_max_m"] < 1e-4 and one["tip_error_max_m"] < 1e-4
    case = B.run_ik_case(s, cfg.ik, "line", poses, "rcm_2d_orth_cart")
    z = [(s.T_world_arm_base @ s.arm.frame_pose(q[:7], "snake_base"))[:3, 2] for q in case.q]
    z0 = s.T_world_rcm[:3, 2]  # the start: the shaft along the insertion direction
    ang = [math.degrees(math.acos(min(1.0, float(z0 @ zk)))) for zk in z]
    assert max(ang) == pytest.approx(math.degrees(base["shaft_pivot_max_rad"]), abs=1e-5)
    assert set(dual) >= {
        "trajectory",
        "samples",
        "method",
        "tip_error_max_m",
        "tip_error_mean_m",
        "orientation_error_max_rad",
        "rcm_error_max_m",
        "rcm_error_mean_m",
        "seconds_per_sample",
    }


def test_unknown_key_in_the_bench_yaml_is_rejected(tmp_path) -> None:
    text = (
        (scenes_dir() / "bench_ik.yaml")
        .read_text()
        .replace("  duration: 10.0", "  durations: 10.0")
    )
    path = tmp_path / "b.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=r"ik\.durations"):
        B.load_bench_config(path)


@pytest.mark.parametrize(
    ("old", "new", "where"),
    [
        ("  samples: [100, 6000]", "  samples: []", r"ik\.samples: expected at least one"),
        (
            "  profile: [[0.0, 0.0], [0.5, 4.0], [6.0, 4.0], [6.5, 0.0], [7.0, 0.0]]",
            "  profile: [[0.0, 0.0], [0.0, 4.0]]",
            r"nullspace\.profile: the profile lasts 0 s",
        ),
        (  # a day of 1 ms steps, with no progress shown: refused
            "  profile: [[0.0, 0.0], [0.5, 4.0], [6.0, 4.0], [6.5, 0.0], [7.0, 0.0]]",
            "  profile: [[0.0, 0.0], [0.5, 4.0], [6.0, 4.0], [6.5, 0.0], [100000.0, 0.0]]",
            r"nullspace\.profile: the profile lasts 100000 s: at most 600 s",
        ),
        (
            "  dt: 0.001 ",
            "  dt: 10.0 ",
            r"nullspace\.profile: the profile lasts 7\.0 s, less than dt",
        ),
        # the elbow moved against the handle's push (and the bench reported its travel), or
        # not at all
        ("  gain: 0.3 ", "  gain: -0.3 ", r"nullspace\.gain: expected a number > 0 rad/\(s·N\)"),
        ("  gain: 0.3 ", "  gain: 0.0 ", r"nullspace\.gain: expected a number > 0 rad/\(s·N\)"),
        (  # it was refused only once the bench had loaded its models, and not by its key
            "    virtual_joints: [insertion]",
            "    virtual_joints: [insertoin]",
            r"ik\.dual_step\.virtual_joints: unknown joint 'insertoin'",
        ),
        (
            "    insertion_length: 1.0",
            "    insertion_length: 0",
            r"ik\.dual_step\.insertion_length: expected a number >= 0\.001 m",
        ),
        (
            "  profile: [[0.0, 0.0], [0.1, 0.09]",
            "  profile: [[0.0, 0.0], [0.0, 0.09]",
            None,  # still non-decreasing, so valid as long as it ends after 0
        ),
    ],
)
def test_bench_yaml_without_a_run_is_refused_at_load(tmp_path, old, new, where) -> None:
    text = (scenes_dir() / "bench_ik.yaml").read_text()
    assert old in text
    path = tmp_path / "b.yaml"
    path.write_text(text.replace(old, new))
    if where is None:
        B.load_bench_config(path)
        return
    with pytest.raises(ConfigError, match=where):
        B.load_bench_config(path)


def test_admittance_profile_shorter_than_one_sample_is_refused() -> None:
    cfg = B.AdmittanceBench(profile=((0.0, 0.0), (1e-5, 1.0)))
    with pytest.raises(InvalidInput, match="less than dt"):
        B.run_admittance(cfg)


# -- the joint-limit Jacobian modification against plain DLS, near the snake's limits ----------
@pytest.fixture(scope="module")
def near_limit_cases(setup):
    cfg, s = setup
    poses = B.screw_trajectory(s, cfg.ik.near_limit, 100)
    return poses, {m: B.run_ik_case(s, cfg.ik, "near_limit", poses, m) for m in B.JLM_METHODS}


def test_near_limit_path_itself_comes_within_a_degree_of_a_limit(setup) -> None:
    cfg, s = setup
    assert cfg.ik.near_limit is not None
    q = np.array([B.screw_joint_path(s, cfg.ik.near_limit, u)[1] for u in np.linspace(0, 1, 201)])
    margin = np.minimum(q - s.snake.lower, s.snake.upper - q).min()
    assert 0.0 < margin < math.radians(1.0)
    bad = B.NearLimitSpec(advance=0.0, turns=0.5, section_bend=(0.2, 0.2, 1.5))
    with pytest.raises(InvalidInput, match="section 3"):
        B.screw_trajectory(s, bad, 4)


def test_jlm_keeps_a_larger_limit_margin_than_plain_dls(setup, near_limit_cases) -> None:
    _, s = setup
    _, cases = near_limit_cases
    sc = s.platform.snake  # the limits straight from the platform YAML
    lo = np.array([sc.roll_limits[0]] + [sc.section_limits[0]] * 6)
    hi = np.array([sc.roll_limits[1]] + [sc.section_limits[1]] * 6)
    margins = {}
    for m, c in cases.items():
        # independent margin: straight from the recorded coordinates and the platform YAML
        qs = c.q[:, 7:]
        margins[m] = float(np.min(np.minimum(qs - lo, hi - qs)))
        assert margins[m] == pytest.approx(c.summary()["snake_limit_margin_min_rad"], abs=1e-15)
        assert margins[m] >= -1e-12  # both stay within the limits
        assert c.summary()["snake_limit_violations"] == 0
        assert c.rcm_error.max() < 1e-12
    jlm, plain = margins["dual_step"], margins["dual_step_plain_dls"]
    assert jlm > plain + math.radians(1.0)
    assert jlm > math.radians(1.0)
    # plain DLS runs into a limit (a coordinate stopped on it); the JLM never does
    assert cases["dual_step_plain_dls"].summary()["snake_limit_clamped_samples"] >= 1
    assert cases["dual_step"].summary()["snake_limit_clamped_samples"] == 0


def test_near_limit_tip_errors_match_an_independent_forward_kinematics(
    setup, near_limit_cases
) -> None:
    _, s = setup
    poses, cases = near_limit_cases
    for c in cases.values():
        for k in (0, 49, 99):
            q = c.q[k]
            # arm FK to the snake base, then the snake's own FK (not the 14-DOF model)
            T = s.T_world_arm_base @ s.arm.frame_pose(q[:7], "snake_base")
            T = T @ s.snake.frame_pose(q[7:], "tip")
            assert np.linalg.norm(T[:3, 3] - poses[k + 1][:3, 3]) == pytest.approx(
                c.tip_error[k], rel=1e-6, abs=1e-12
            )
    # the JLM tracks the tip no worse than plain DLS here (the clamped joint costs plain DLS)
    assert cases["dual_step"].tip_error.max() < cases["dual_step_plain_dls"].tip_error.max()
