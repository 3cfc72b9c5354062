"""``i2snake bench …``: help, small JSON runs, export / custom trajectory, one-line errors."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner
from i2snake.cli import main

from i2snake.resources import scenes_dir

SMALL = """
scene: ent
ik:
  samples: [4]
  duration: 1.0
  line: {displacement: [0.002, -0.001, 0.01]}
  screw: {advance: 0.01, turns: 0.1, bend: 0.3}
nullspace:
  dt: 0.001
  gain: 0.3
  profile: [[0.0, 0.0], [0.05, 2.0], [0.1, 0.0]]
admittance:
  axis: 1
  profile: [[0.0, 0.0], [0.01, 0.05], [0.02, 0.05], [0.02, 1.0], [0.8, 1.0], [0.8, 0.0], [1.0, 0.0]]
rates: {iterations: 5, repeats: 1}
"""


@pytest.fixture()
def small(tmp_path):
    path = tmp_path / "bench_small.yaml"
    path.write_text(SMALL)
    return str(path)


def _json(result) -> dict:
    assert result.exit_code == 0, result.output
    return json.loads(result.stdout)


@pytest.mark.parametrize(
    "cmd", [[], ["ik"], ["nullspace"], ["admittance"], ["rates"], ["loop"], ["sim"], ["contact"]]
)
def test_help(cmd) -> None:
    r = CliRunner().invoke(main, ["bench", *cmd, "--help"])
    assert r.exit_code == 0 and "Usage:" in r.output
    if not cmd:  # every one-line help whole, not cut by click at 45 characters
        listed = r.output.split("Commands:")[1]
        assert "..." not in listed, listed


def test_ik_json(small) -> None:
    doc = _json(CliRunner().invoke(main, ["bench", "ik", "--config", small, "--json"]))
    methods = {c["method"] for c in doc["cases"]}
    assert methods == {
        "dual_step",
        "dual_step_plain_dls",
        "dual_step_one_arm_iteration",
        "rcm_2d_orth_cart",
        "rcm_2d_orth_cart_fixed_approach",
        "rcm_2d_orth_pri_cart_sec",
        "rcm_2d_orth_pri_cart_sec_projected",
    }
    assert {(c["trajectory"], c["samples"]) for c in doc["cases"]} == {("line", 4), ("screw", 4)}
    for c in doc["cases"]:
        assert c["tip_error_max_m"] >= c["tip_error_mean_m"] >= 0.0
        if c["method"] in ("dual_step", "dual_step_plain_dls"):
            assert c["rcm_error_max_m"] < 1e-12


def test_ik_with_an_insertion_length_changes_the_dual_step_alone_and_says_so(tmp_path) -> None:
    """ik.dual_step.insertion_length reaches the dual step (its cases change, the baselines'
    do not), the JSON carries it, and a table not made with the paper's J† says so."""
    runs = {}
    for L in (1.0, 0.03):
        path = tmp_path / f"b{L}.yaml"
        path.write_text(
            SMALL.replace("  screw:", f"  dual_step: {{insertion_length: {L}}}\n  screw:")
        )
        args = ["bench", "ik", "--config", str(path), "--samples", "4"]
        methods = ["--method", "dual_step", "--method", "rcm_2d_orth_cart"]
        doc = _json(CliRunner().invoke(main, [*args, *methods, "--json"]))
        assert doc["dual_step"] == {"virtual_joints": ["insertion"], "insertion_length_m": L}
        runs[L] = {(c["trajectory"], c["method"]): c["tip_error_max_m"] for c in doc["cases"]}
        table = CliRunner().invoke(main, [*args, *methods])
        assert table.exit_code == 0, table.output
        said = "insertion_length 0.03 m (the paper: insertion only, 1 m: the plain J†)"
        assert (said in table.stdout) == (L != 1.0), table.stdout
    for key, err in runs[1.0].items():
        if key[1] == "dual_step":
            assert runs[0.03][key] != err, key
        else:
            assert runs[0.03][key] == err, key


def test_ik_export_then_run_own_trajectory(small, tmp_path) -> None:
    out = tmp_path / "traj"
    doc = _json(
        CliRunner().invoke(main, ["bench", "ik", "--config", small, "--export", str(out), "--json"])
    )
    assert sorted(p.rsplit("/", 1)[1] for p in doc["exported"]) == [
        "line.csv",
        "rcm.json",
        "screw.csv",
    ]
    rcm = json.loads((out / "rcm.json").read_text())
    args = [
        "bench",
        "ik",
        "--config",
        small,
        "--trajectory",
        str(out / "screw.csv"),
        "--samples",
        "3",
        "--rcm",
        ",".join(map(str, rcm["point"])),
        "--normal",
        ",".join(map(str, rcm["normal"])),
        "--method",
        "dual_step",
        "--json",
    ]
    doc = _json(CliRunner().invoke(main, args))
    assert [(c["trajectory"], c["samples"], c["method"]) for c in doc["cases"]] == [
        ("screw.csv", 3, "dual_step")
    ]


def test_malformed_trajectory_is_a_one_line_error(small, tmp_path) -> None:
    bad = tmp_path / "bad.csv"
    bad.write_text("x,y,z,qx,qy,qz,qw\n0,0,0,0,0,0,1\n0,0,zero,0,0,0,1\n")
    r = CliRunner().invoke(main, ["bench", "ik", "--config", small, "--trajectory", str(bad)])
    assert r.exit_code == 1
    assert "line 3" in r.output and str(bad) in r.output and "Traceback" not in r.output
    r = CliRunner().invoke(main, ["bench", "ik", "--config", small, "--rcm", "1,2"])
    assert r.exit_code == 2 and "--rcm" in r.output


def test_nullspace_json(small) -> None:
    doc = _json(CliRunner().invoke(main, ["bench", "nullspace", "--config", small, "--json"]))
    assert doc["duration_s"] == pytest.approx(0.1)
    assert doc["ee_drift_max_m"] < 1e-9 and doc["elbow_travel_m"] > 0.0
    assert doc["immobile_joints_at_start"] == ["lbr_iiwa_joint_4"]


def test_admittance_json(small) -> None:
    doc = _json(CliRunner().invoke(main, ["bench", "admittance", "--config", small, "--json"]))
    assert doc["max_speed_below_fc_m_s"] == 0.0
    assert doc["expected_steady_state_speed_m_s"] == pytest.approx(0.1125)
    assert doc["steady_state_speed_m_s"] == pytest.approx(0.1125, rel=1e-3)
    assert doc["sign_changes_after_release"] == 0


def test_rates_json(small) -> None:
    doc = _json(CliRunner().invoke(main, ["bench", "rates", "--config", small, "--json"]))
    assert set(doc) == {
        "iiwa_ik_hz",
        "dual_step_ik_hz",
        "admittance_step_hz",
        "fk_jacobian_floor_hz",
    }
    assert all(v > 0 for v in doc.values())


def test_rates_table_and_plot(small, tmp_path) -> None:
    from i2snake.control.benchmarks import RATE_REFERENCES

    out = tmp_path / "plots"
    r = CliRunner().invoke(main, ["bench", "rates", "--config", small, "--plot", str(out)])
    assert r.exit_code == 0, r.output
    for label, paper, target in RATE_REFERENCES.values():
        assert label in r.stdout
        if target is not None:
            assert f"{target / 1e3:.1f} kHz" in r.stdout and f"{paper / 1e3:.1f} kHz" in r.stdout
    png = out / "rates.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
    assert f"wrote {png}" in r.stdout
    doc = _json(
        CliRunner().invoke(
            main, ["bench", "rates", "--config", small, "--json", "--plot", str(out)]
        )
    )
    assert doc["plots"] == [str(png)]


def test_plots_are_written(small, tmp_path) -> None:
    r = CliRunner().invoke(
        main, ["bench", "admittance", "--config", small, "--plot", str(tmp_path), "--json"]
    )
    doc = _json(r)
    assert (tmp_path / "fig8a_admittance.png").stat().st_size > 1000
    assert doc["plots"] == [str(tmp_path / "fig8a_admittance.png")]


def test_shipped_config_is_found() -> None:
    assert (scenes_dir() / "bench_ik.yaml").is_file()


def test_ik_near_limit_compares_jlm_with_plain_dls(tmp_path) -> None:
    path = tmp_path / "bench_limit.yaml"
    path.write_text(
        SMALL.replace(
            "  screw: {advance: 0.01, turns: 0.1, bend: 0.3}\n",
            "  screw: {advance: 0.01, turns: 0.1, bend: 0.3}\n"
            "  near_limit: {advance: 0.01, turns: 0.1, section_bend: [0.2, 0.3, 0.5]}\n",
        )
    )
    plots = tmp_path / "plots"
    r = CliRunner().invoke(
        main, ["bench", "ik", "--config", str(path), "--json", "--plot", str(plots)]
    )
    doc = _json(r)
    near = [c for c in doc["cases"] if c["trajectory"] == "near_limit"]
    assert {c["method"] for c in near} == {"dual_step", "dual_step_plain_dls"}
    (cmp,) = doc["jlm_comparison"]
    assert cmp["samples"] == 4
    for m in ("dual_step", "dual_step_plain_dls"):
        assert cmp[m]["snake_limit_violations"] == 0
        assert cmp[m]["snake_limit_margin_min_rad"] > 0.8  # 1.396 − 0.5 rad, less tracking
    assert (plots / "fig6_near_limit_jlm.png").stat().st_size > 1000
    assert str(plots / "fig6_tip_error.png") in doc["plots"]
    # the table form names the comparison too
    r = CliRunner().invoke(main, ["bench", "ik", "--config", str(path), "--samples", "3"])
    assert r.exit_code == 0 and "near_limit, 3 samples: JLM keeps" in r.output


def _own(tmp_path, small, *rows, bom=False, name="t.csv"):
    """A trajectory CSV from the exported screw with ``rows`` appended."""
    out = tmp_path / "traj"
    CliRunner().invoke(main, ["bench", "ik", "--config", small, "--export", str(out)])
    text = (out / "screw.csv").read_text() + "".join(r + "\n" for r in rows)
    p = tmp_path / name
    p.write_bytes((b"\xef\xbb\xbf" if bom else b"") + text.encode())
    return p, json.loads((out / "rcm.json").read_text())


@pytest.mark.parametrize(
    ("row", "words"),
    [
        ("5.3,0,0.9,0,0,0,1", "pose 6 is 5.400 m from the RCM, beyond the snake's reach"),
        ("-0.1,0,0.9,0,0,0,2", "line 7: expected a unit quaternion, got one of norm 2"),
    ],
)
def test_a_pose_no_configuration_reaches_is_refused_before_the_run(small, tmp_path, row, words):
    p, _ = _own(tmp_path, small, row)
    r = CliRunner().invoke(
        main, ["bench", "ik", "--config", small, "--trajectory", str(p), "--method", "dual_step"]
    )
    assert r.exit_code == 1 and words in r.output, r.output
    assert "bench ik:" not in r.output  # nothing ran


def test_trajectory_files_from_other_tools_and_names_of_built_in_ones(small, tmp_path) -> None:
    """A byte-order mark (Excel) is read; a user's near_limit.csv runs every method asked for
    (it was taken for the built-in near-limit screw and ran none of the baselines)."""
    p, _ = _own(tmp_path, small, bom=True, name="near_limit.csv")
    args = ["bench", "ik", "--config", small, "--trajectory", str(p), "--samples", "3"]
    doc = _json(CliRunner().invoke(main, [*args, "--method", "rcm_2d_orth_cart", "--json"]))
    assert [(c["trajectory"], c["method"]) for c in doc["cases"]] == [
        ("near_limit.csv", "rcm_2d_orth_cart")
    ]
    (tmp_path / "latin1.csv").write_bytes(b"x,y,z,qx,qy,qz,qw\n\xff,0,0,0,0,0,1\n")
    r = CliRunner().invoke(main, ["bench", "ik", "--trajectory", str(tmp_path / "latin1.csv")])
    assert r.exit_code == 1 and "not UTF-8 text" in r.output and "Traceback" not in r.output


def test_a_vertical_normal_needs_no_up_and_a_lost_trajectory_is_flagged(tmp_path) -> None:
    """The shipped screw about an RCM 20 cm to the side, inserting vertically: it runs (the
    scene's 'up' is along that normal: any other roll of the RCM frame will do), and the
    36 mm by which the dual step misses the trajectory is flagged beside the numbers."""
    out = tmp_path / "traj"
    CliRunner().invoke(main, ["bench", "ik", "--export", str(out), "--samples", "20"])
    rcm = json.loads((out / "rcm.json").read_text())
    point = ",".join(str(v + 0.2 * (i == 1)) for i, v in enumerate(rcm["point"]))
    args = ["bench", "ik", "--trajectory", str(out / "screw.csv"), "--method", "dual_step"]
    doc = _json(CliRunner().invoke(main, [*args, "--rcm", point, "--json"]))
    assert doc["warnings"] and "dual_step: tip up to" in doc["warnings"][0]
    assert "warnings" not in _json(CliRunner().invoke(main, [*args, "--json"]))
    vertical = [*args, "--samples", "3", "--normal", "0,0,-1", "--json"]
    assert _json(CliRunner().invoke(main, vertical))["rcm"]["normal"] == [0.0, 0.0, -1.0]


def test_options_that_cannot_work_are_refused_before_any_work(small, tmp_path, monkeypatch):
    from i2snake.control import benchmarks as B

    def must_not_run(*a, **k):
        raise AssertionError("ran a benchmark whose options could not work")

    monkeypatch.setattr(B, "run_ik_case", must_not_run)
    monkeypatch.setattr(B, "run_nullspace", must_not_run)
    monkeypatch.setattr(B, "run_admittance", must_not_run)
    (tmp_path / "file").write_text("")
    under_a_file = str(tmp_path / "file" / "plots")
    for args, words in (
        (["ik", "--samples", "1000000000000"], "1<=x<=1000000"),
        (["ik", "--rcm", "0,0,1"], "--rcm and --normal go with --trajectory"),
        (["ik", "--plot", under_a_file], "cannot create it"),
        (["nullspace", "--plot", under_a_file], "cannot create it"),
        (["admittance", "--plot", under_a_file], "cannot create it"),
    ):
        r = CliRunner().invoke(main, ["bench", *args, "--config", small])
        assert r.exit_code in (1, 2) and words in r.output, (args, r.output)
        assert r.exception is None or isinstance(r.exception, SystemExit)


def test_bench_loop_times_every_tick_of_the_scenario_per_mode(tmp_path):
    """Structure, not speed (timings are the benchmark's, never a test's): every tick after
    the first is counted once, in the mode it ran in, the modes being the scenario's."""
    res = CliRunner().invoke(
        main,
        ["bench", "loop", "--scenario", "global_positioning", "--json", "--plot", str(tmp_path)],
    )
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    assert doc["period_s"] == pytest.approx(1e-3)
    modes = doc["modes"]
    from i2snake.resources import scenarios_dir
    from i2snake.runtime.session import run_scenario
    from i2snake.teleop.config import load_scenario

    summary, _ = run_scenario(load_scenario(scenarios_dir() / "global_positioning.yaml"))
    seconds = {m: s for m, s in summary.mode_seconds.items() if s > 0}
    assert set(modes) == {*seconds, "all"}
    assert modes["all"]["ticks"] == round(summary.duration_s / 1e-3) - 1
    for m, s in seconds.items():  # the mode a tick ran in, as the summary counts it
        assert abs(modes[m]["ticks"] - round(s / 1e-3)) <= 1, (m, modes[m], s)
    for v in modes.values():
        assert 0 < v["median_s"] <= v["p99_s"] <= v["max_s"]
    assert (tmp_path / "loop.png").stat().st_size > 10_000


def test_tick_cost_stats_against_numpy():
    from i2snake.runtime.clock import tick_cost_stats

    rng = np.random.default_rng(4)
    c = rng.exponential(1e-4, 500)
    log = [(float(x), "teleop" if i % 3 else "global") for i, x in enumerate(c)]
    st = tick_cost_stats(log, budget=2e-4)
    g = c[::3]
    assert st["global"]["ticks"] == g.size and st["all"]["ticks"] == 500
    assert st["global"]["p99_s"] == pytest.approx(np.percentile(g, 99))
    assert st["all"]["over_budget"] == int((c > 2e-4).sum())
    assert tick_cost_stats([], 1e-3) == {}
