"""``i2snake bench ik | nullspace | admittance | rates | loop``: the control benchmarks (Figs. 6,
8) and the control loop's cost per tick.

Thin: options are parsed here, the work is :mod:`i2snake.control.benchmarks`; tables go to
stdout, progress to stderr, ``--json`` prints JSON alone, ``--plot DIR`` writes PNG figures.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import click
import numpy as np
from i2snake.cli._common import echo_json, make_plot_dir, parse_floats, run_guarded

CONFIG = click.option(
    "--config",
    "config_path",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="Benchmark YAML (default: the shipped scenes/bench_ik.yaml).",
)
PLATFORM = click.option(
    "--platform",
    "platform_path",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="Platform YAML (default: the shipped assets/config/platform.yaml).",
)
JSON = click.option("--json", "as_json", is_flag=True, help="Print JSON alone on stdout.")
LOST_TIP_ERROR = 0.01  # [m] a method this far from its trajectory did not follow it
MAX_SAMPLES = 1_000_000  # a million IK iterations per method: minutes; more is a typo

PLOT = click.option(
    "--plot",
    "plot_dir",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    help="Write PNG figures into this directory.",
)


def _err(msg: str) -> None:
    click.echo(msg, err=True)


def _load(config_path: Path | None, platform_path: Path | None, **rcm):
    from i2snake.config.platform import load_platform
    from i2snake.control import benchmarks as B

    cfg = B.load_bench_config(config_path)
    return cfg, B.make_setup(cfg, load_platform(platform_path), **rcm)


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save_figure(fig, plot_dir: Path, name: str) -> str:
    """Lay out, write ``plot_dir/name`` (110 dpi) and close a figure; its path."""
    fig.tight_layout()
    path = plot_dir / name
    fig.savefig(path, dpi=110)
    _pyplot().close(fig)
    return str(path)


def _table(title: str, columns: list[str], rows: list[list[str]]) -> None:
    import sys

    from rich.console import Console
    from rich.table import Table

    t = Table(title=title)
    for c in columns:
        t.add_column(
            c, justify="right" if c not in ("trajectory", "method", "quantity") else "left"
        )
    for r in rows:
        t.add_row(*r)
    Console(width=None if sys.stdout.isatty() else 200, markup=False).print(t)


@click.group(short_help="The paper's Figs. 6 and 8, loop rates, the simulator's speed.")
def bench() -> None:
    """Benchmarks of the control algorithms (the paper's Figs. 6 and 8)."""


# -- ik --------------------------------------------------------------------------------------
@bench.command(short_help="Fig. 6: dual-step IK against the two RCM baselines.")
@click.option(
    "--samples",
    type=click.IntRange(min=1, max=MAX_SAMPLES),
    default=None,
    help="Samples per trajectory (default: the YAML's list, 100 and 6000).",
)
@click.option(
    "--trajectory",
    "traj_file",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="Your own trajectory: CSV x,y,z,qx,qy,qz,qw (m, world frame).",
)
@click.option("--rcm", "rcm_text", default=None, metavar="X,Y,Z", help="RCM point [m] (world).")
@click.option(
    "--normal",
    "normal_text",
    default=None,
    metavar="NX,NY,NZ",
    help="Insertion direction at the RCM (world).",
)
@click.option(
    "--method",
    "methods",
    multiple=True,
    type=click.Choice(
        [
            "dual_step",
            "dual_step_plain_dls",
            "dual_step_one_arm_iteration",
            "rcm_2d_orth_cart",
            "rcm_2d_orth_cart_fixed_approach",
            "rcm_2d_orth_pri_cart_sec",
            "rcm_2d_orth_pri_cart_sec_projected",
        ]
    ),
    help="Only these methods (repeatable; default: all).",
)
@click.option(
    "--export",
    "export_dir",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    help="Write the built-in trajectories (line.csv, screw.csv, near_limit.csv, rcm.json) "
    "and stop.",
)
@CONFIG
@PLATFORM
@JSON
@PLOT
@run_guarded
def ik(
    samples,
    traj_file,
    rcm_text,
    normal_text,
    methods,
    export_dir,
    config_path,
    platform_path,
    as_json,
    plot_dir,
) -> None:
    """Fig. 6: tip and RCM errors of the dual-step IK and the two whole-chain baselines.

    Each trajectory is tracked with one IK iteration per sample, from the home pose; errors
    are measured on the real 14-DOF chain. dual_step makes one virtual-chain iteration and
    then solves the iiwa to T_vir,p (the paper's step ii); dual_step_one_arm_iteration cuts
    that to one iiwa iteration, so every solve of every method gets one iteration. The RCM
    error is the distance from the RCM to the line through the snake base along its z axis,
    for every method. rcm_2d_orth_cart_fixed_approach (not in the paper) is Locke & Patel's
    solve with the snake base's orientation held, the constraint the paper puts on its dual
    step: the two compare on equal terms. ik.dual_step.insertion_length in the --config
    YAML sets the metric of the dual step's least-norm solve (L metres of insertion cost as
    much as 1 rad of a snake coordinate; 1 m, the default, is the paper's plain J†; the
    damping's virtual.mu0 is judged in that metric). The near-limit screw (near_limit in
    the YAML) compares the dual step's joint-limit Jacobian modification with plain DLS
    (dual_step vs dual_step_plain_dls): limit margin and clamped samples.

    \b
    Examples:
      i2snake bench ik
      i2snake bench ik --samples 100 --json
      i2snake bench ik --export /tmp/traj
      i2snake bench ik --trajectory /tmp/traj/screw.csv --samples 500 \\
          --rcm -0.1,0,0.92 --normal 0.766,0,-0.643
    """
    from i2snake.control import benchmarks as B

    if (rcm_text is not None or normal_text is not None) and traj_file is None:
        raise click.UsageError(
            "--rcm and --normal go with --trajectory (the built-in trajectories are defined "
            "about the scene's RCM: change it in a --config scene)"
        )
    make_plot_dir(plot_dir)
    rcm = {}
    if rcm_text is not None:
        rcm["rcm_point"] = tuple(parse_floats(rcm_text, 3, "--rcm"))
    if normal_text is not None:
        rcm["rcm_normal"] = tuple(parse_floats(normal_text, 3, "--normal"))
    cfg, setup = _load(config_path, platform_path, **rcm)
    methods = list(methods) or list(B.IK_METHODS)

    if export_dir is not None:
        n = samples or cfg.ik.samples[0]
        export_dir.mkdir(parents=True, exist_ok=True)
        files = []
        for name, poses in B.ik_runs(setup, cfg.ik, n):
            path = export_dir / f"{name}.csv"
            B.write_trajectory_csv(path, poses)
            files.append(str(path))
        rcm_path = export_dir / "rcm.json"
        rcm_path.write_text(
            json.dumps(
                {
                    "point": setup.T_world_rcm[:3, 3].tolist(),
                    "normal": setup.T_world_rcm[:3, 2].tolist(),
                },
                indent=2,
            )
            + "\n",
            encoding="utf-8",
        )
        files.append(str(rcm_path))
        if as_json:
            echo_json({"exported": files, "samples": n})
        else:
            for f in files:
                click.echo(f)
        return

    if traj_file is not None:
        poses = B.read_trajectory_csv(traj_file)
        B.check_reach(poses, setup, str(traj_file))
        if samples is not None:
            poses = B.resample(poses, samples)
        # the file's name, not its stem: a user's near_limit.csv is not the built-in one
        runs = [(traj_file.name, poses)]
    else:
        runs = []
        for n in [samples] if samples else list(cfg.ik.samples):
            runs.extend(B.ik_runs(setup, cfg.ik, n))
    B.warm_up(setup, cfg)
    cases = []
    for name, poses in runs:
        for m in B.methods_for(name, methods):
            _err(f"bench ik: {name}, {len(poses) - 1} samples, {m} …")
            cases.append(B.run_ik_case(setup, cfg.ik, name, poses, m, time.perf_counter))
    if not cases:
        raise click.UsageError(
            f"no case to run: the near-limit trajectory runs only {', '.join(B.JLM_METHODS)}"
        )
    doc = {
        "cases": [c.summary() for c in cases],
        "tip_axis_turn_rad": {name: B.tip_axis_turn(p, setup.T_world_rcm) for name, p in runs},
        "rcm": {
            "point": setup.T_world_rcm[:3, 3].tolist(),
            "normal": setup.T_world_rcm[:3, 2].tolist(),
        },
        "dual_step": {
            "virtual_joints": list(cfg.ik.dual_step.virtual_joints),
            "insertion_length_m": cfg.ik.dual_step.insertion_length,
        },
    }
    jlm = B.jlm_comparison(cases)
    if jlm:
        doc["jlm_comparison"] = jlm
    # a method that lost the trajectory (poses it cannot reach about this RCM) is a finding,
    # not a benchmark number: say so beside the table
    lost = [
        f"{c['trajectory']} / {c['method']}: tip up to {c['tip_error_max_m'] * 1e3:.1f} mm "
        "from the trajectory "
        + (
            "(this method converges over hundreds of iterations, one is run per sample)"
            if c["method"] == "rcm_2d_orth_pri_cart_sec_projected"
            else "(poses out of reach about this RCM, or too few samples?)"
        )
        for c in doc["cases"]
        if c["tip_error_max_m"] > LOST_TIP_ERROR
    ]
    if lost:
        doc["warnings"] = lost
    if plot_dir is not None:
        doc["plots"] = _plot_ik(plot_dir, runs, cases, setup)
    if as_json:
        echo_json(doc)
        return
    rows = []
    for s in doc["cases"]:
        rows.append(
            [
                s["trajectory"],
                str(s["samples"]),
                s["method"],
                f"{s['tip_error_max_m'] * 1e6:.4g}",
                f"{s['tip_error_mean_m'] * 1e6:.4g}",
                f"{s['orientation_error_max_rad'] * 1e3:.4g}",
                f"{s['rcm_error_max_m'] * 1e6:.3g}",
                f"{s['rcm_error_mean_m'] * 1e6:.3g}",
                f"{math.degrees(s['snake_limit_margin_min_rad']):.2f}",
                str(s["snake_limit_clamped_samples"]),
                f"{math.degrees(s['shaft_pivot_max_rad']):.2f}",
                f"{s['seconds_per_sample'] * 1e6:.0f}",
            ]
        )
    _table(
        "IK along the trajectories (Fig. 6)",
        [
            "trajectory",
            "samples",
            "method",
            "tip max µm",
            "tip mean µm",
            "orient. max mrad",
            "RCM max µm",
            "RCM mean µm",
            "snake margin °",
            "clamped",
            "shaft pivot °",
            "µs/sample",
        ],
        rows,
    )
    for name, turn in doc["tip_axis_turn_rad"].items():
        click.echo(
            f"{name}: tip axis turns up to {math.degrees(turn):.1f}° from the insertion axis"
        )
    ds = cfg.ik.dual_step
    if ds.virtual_joints != ("insertion",) or ds.insertion_length != 1.0:
        click.echo(  # a table not made with the paper's dual step says so beside it
            f"dual step: virtual joints {', '.join(ds.virtual_joints)}, insertion_length "
            f"{ds.insertion_length:g} m (the paper: insertion only, 1 m: the plain J†)"
        )
    for c in doc.get("jlm_comparison", []):
        j, d = c["dual_step"], c["dual_step_plain_dls"]
        click.echo(
            f"{c['trajectory']}, {c['samples']} samples: JLM keeps "
            f"{math.degrees(j['snake_limit_margin_min_rad']):.2f}° to the snake's limits "
            f"({j['snake_limit_clamped_samples']} clamped samples), plain DLS "
            f"{math.degrees(d['snake_limit_margin_min_rad']):.2f}° "
            f"({d['snake_limit_clamped_samples']} clamped); tip max "
            f"{j['tip_error_max_m'] * 1e6:.3g} vs {d['tip_error_max_m'] * 1e6:.3g} µm"
        )
    for w in doc.get("warnings", []):
        click.echo(f"warning: {w}", err=True)
    for p in doc.get("plots", []):
        click.echo(f"wrote {p}")


_STYLE = {
    "dual_step": {"lw": 2.0, "color": "tab:blue"},
    "dual_step_plain_dls": {"lw": 1.0, "color": "tab:cyan", "ls": "--"},
    "dual_step_one_arm_iteration": {"lw": 1.0, "color": "tab:purple", "ls": "-."},
    "rcm_2d_orth_cart": {"lw": 2.0, "color": "tab:red"},
    "rcm_2d_orth_cart_fixed_approach": {"lw": 1.0, "color": "tab:green", "ls": "-."},
    "rcm_2d_orth_pri_cart_sec": {"lw": 1.0, "color": "tab:orange", "ls": ":"},
    "rcm_2d_orth_pri_cart_sec_projected": {"lw": 1.0, "color": "tab:brown", "ls": "--"},
}


def _plot_ik(plot_dir: Path, runs, cases, setup) -> list[str]:
    plt = _pyplot()
    plot_dir.mkdir(parents=True, exist_ok=True)
    out = []
    fig = plt.figure(figsize=(10, 5))
    seen = {}
    for name, poses in runs:
        seen.setdefault(name, poses)
    for i, (name, poses) in enumerate(seen.items()):
        ax = fig.add_subplot(1, len(seen), i + 1, projection="3d")
        P = poses[:, :3, 3]
        ax.plot(P[:, 0], P[:, 1], P[:, 2], lw=1.5, label="desired tip")
        r = setup.T_world_rcm[:3, 3]
        ax.scatter([r[0]], [r[1]], [r[2]], s=80, c="c", label="RCM")
        step = max(len(poses) // 12, 1)
        Z = poses[::step, :3, 2]
        ax.quiver(
            P[::step, 0],
            P[::step, 1],
            P[::step, 2],
            Z[:, 0],
            Z[:, 1],
            Z[:, 2],
            length=0.02,
            color="r",
        )
        ax.set_title(f"{name} (tip axis in red)")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_zlabel("z [m]")
        ax.legend(loc="upper left", fontsize=7)
    path = _save_figure(fig, plot_dir, "fig6_trajectories.png")
    out.append(str(path))
    keys = sorted({(c.trajectory, c.samples) for c in cases}, key=lambda k: (k[1], k[0]))
    for what, attr in (("tip position error [m]", "tip_error"), ("RCM error [m]", "rcm_error")):
        fig, axes = plt.subplots(1, len(keys), figsize=(4.2 * len(keys), 3.6), squeeze=False)
        for ax, key in zip(axes[0], keys, strict=True):
            for c in cases:
                if (c.trajectory, c.samples) == key:
                    y = np.maximum(getattr(c, attr), 1e-17)
                    ax.semilogy(
                        np.arange(1, c.samples + 1), y, label=c.method, **_STYLE.get(c.method, {})
                    )
            ax.set_title(f"{key[0]}, {key[1]} samples")
            ax.set_xlabel("sample")
            ax.set_ylabel(what)
            ax.grid(True, which="both", alpha=0.3)
        axes[0][0].legend(fontsize=7)
        path = _save_figure(fig, plot_dir, f"fig6_{attr}.png")
        out.append(str(path))
    lim = [c for c in cases if c.trajectory == "near_limit" and c.q is not None]
    if lim:
        out.append(_plot_near_limit(plot_dir, lim, setup))
    return out


def _plot_near_limit(plot_dir: Path, cases, setup) -> str:
    """The JLM comparison: smallest limit margin and the section angles, JLM vs plain DLS."""
    plt = _pyplot()
    ns = sorted({c.samples for c in cases})
    fig, axes = plt.subplots(2, len(ns), figsize=(5.0 * len(ns), 6.5), squeeze=False)
    upper = setup.snake.upper
    for col, n in enumerate(ns):
        ax0, ax1 = axes[0][col], axes[1][col]
        for c in cases:
            if c.samples != n:
                continue
            st = _STYLE.get(c.method, {})
            x = np.arange(1, n + 1) / n
            lab = f"{c.method} (min {math.degrees(float(c.snake_margin.min())):.2f}°)"
            ax0.plot(x, np.degrees(c.snake_margin), label=lab, **st)
            # each section's larger coordinate (its two planes) against the limit
            for sec in range(3):
                a = np.abs(c.q[:, 8 + 2 * sec : 10 + 2 * sec]).max(axis=1)
                ax1.plot(x, np.degrees(a), **{**st, "alpha": 0.4 + 0.3 * sec})
        ax0.axhline(0.0, c="k", lw=0.8)
        ax0.set_title(f"near-limit screw, {n} samples")
        ax0.set_ylabel("snake limit margin [°]")
        ax0.grid(True, alpha=0.3)
        ax0.legend(fontsize=7)
        ax1.axhline(math.degrees(float(upper[1:].min())), c="k", ls="--", lw=0.8, label="limit")
        ax1.set_title("sections, light → dark: proximal → distal", fontsize=9)
        ax1.set_ylabel("max(|A|, |B|) per section [°]")
        ax1.set_xlabel("trajectory fraction")
        ax1.grid(True, alpha=0.3)
        ax1.legend(fontsize=7)
    path = _save_figure(fig, plot_dir, "fig6_near_limit_jlm.png")
    return str(path)


# -- nullspace ------------------------------------------------------------------------------
@bench.command(short_help="Figs. 8b-d: null-space elbow motion, end-effector drift.")
@CONFIG
@PLATFORM
@JSON
@PLOT
@run_guarded
def nullspace(config_path, platform_path, as_json, plot_dir) -> None:
    """Figs. 8b–d: a handle force drives joint 3 in the null space; the end effector holds.

    \b
    Examples:
      i2snake bench nullspace
      i2snake bench nullspace --json --plot /tmp/bench_plots
    """
    from i2snake.control import benchmarks as B

    make_plot_dir(plot_dir)
    cfg, setup = _load(config_path, platform_path)
    _err("bench nullspace: running …")
    res = B.run_nullspace(setup, cfg.nullspace)
    doc = dict(res["summary"])
    if plot_dir is not None:
        plt = _pyplot()
        plot_dir.mkdir(parents=True, exist_ok=True)
        fig, axes = plt.subplots(3, 1, figsize=(7, 8), sharex=True)
        for i, _name in enumerate(setup.arm.joint_names):
            axes[0].plot(res["t"], res["q"][:, i], label=f"A{i + 1}")
        axes[0].set_ylabel("joint [rad]")
        axes[0].legend(ncol=7, fontsize=7)
        axes[0].set_title("(b) joints during null-space motion")
        axes[1].plot(res["t"], res["drift"] * 1e6)
        axes[1].set_ylabel("end-effector drift [µm]")
        axes[1].set_title("(c) distance of the end effector from its start")
        axes[2].plot(res["t"], res["elbow"])
        axes[2].set_ylabel("elbow distance [m]")
        axes[2].set_xlabel("t [s]")
        axes[2].set_title("(d) distance of the elbow (base of joint 5) from its start")
        path = _save_figure(fig, plot_dir, "fig8bcd_nullspace.png")
        doc["plots"] = [str(path)]
    if as_json:
        echo_json(doc)
        return
    _table(
        "Null-space motion (Figs. 8b–d)",
        ["quantity", "value"],
        [
            ["end-effector drift, max", f"{doc['ee_drift_max_m'] * 1e6:.3g} µm"],
            [
                "end-effector orientation drift, max",
                f"{doc['ee_orientation_drift_max_rad']:.3g} rad",
            ],
            ["elbow travel (max distance from start)", f"{doc['elbow_travel_m']:.3f} m"],
            ["duration", f"{doc['duration_s']:.1f} s"],
            [
                "joints the projector cannot move (start)",
                ", ".join(doc["immobile_joints_at_start"]) or "none",
            ],
            ["joint travel [rad]", " ".join(f"{v:.2f}" for v in doc["joint_travel_rad"])],
        ],
    )
    for p in doc.get("plots", []):
        click.echo(f"wrote {p}")


# -- admittance -----------------------------------------------------------------------------
@bench.command(short_help="Fig. 8a: the admittance's step response with Coulomb friction.")
@CONFIG
@JSON
@PLOT
@run_guarded
def admittance(config_path, as_json, plot_dir) -> None:
    """Fig. 8a: a force on one handle axis through the admittance law (paper's parameters).

    \b
    Examples:
      i2snake bench admittance --json
    """
    from i2snake.control import benchmarks as B

    make_plot_dir(plot_dir)
    cfg = B.load_bench_config(config_path)
    res = B.run_admittance(cfg.admittance)
    doc = dict(res["summary"])
    if plot_dir is not None:
        plt = _pyplot()
        plot_dir.mkdir(parents=True, exist_ok=True)
        fig, axes = plt.subplots(3, 1, figsize=(7, 7), sharex=True)
        axes[0].plot(res["t"], res["force"])
        axes[0].axhline(0.1, ls="--", c="gray", lw=0.8)
        axes[0].set_ylabel("force [N]")
        axes[0].set_title("(a) admittance: m = 0.5 kg, f = 8 kg/s, f_c = 0.1, ε_v = 1e-9, 50 µs")
        axes[1].plot(res["t"], res["v"])
        axes[1].set_ylabel("velocity [m/s]")
        axes[2].plot(res["t"], res["x"])
        axes[2].set_ylabel("position [m]")
        axes[2].set_xlabel("t [s]")
        path = _save_figure(fig, plot_dir, "fig8a_admittance.png")
        doc["plots"] = [str(path)]
    if as_json:
        echo_json(doc)
        return
    _table(
        "Admittance (Fig. 8a)",
        ["quantity", "value"],
        [
            ["max speed while |F| < f_c", f"{doc['max_speed_below_fc_m_s']:.3g} m/s"],
            ["steady-state speed", f"{doc['steady_state_speed_m_s']:.6f} m/s"],
            ["expected (F − f_c)/f", f"{doc['expected_steady_state_speed_m_s']:.6f} m/s"],
            ["sign changes after release", str(doc["sign_changes_after_release"])],
            ["stopped after release", f"{doc['stop_time_after_release_s']} s"],
        ],
    )
    for p in doc.get("plots", []):
        click.echo(f"wrote {p}")


# -- rates ----------------------------------------------------------------------------------
@bench.command(short_help="Iterations per second: iiwa IK, dual-step IK, admittance steps.")
@click.option(
    "--iterations",
    type=click.IntRange(min=1),
    default=None,
    help="Timed calls per measurement (default: the YAML's).",
)
@CONFIG
@PLATFORM
@JSON
@PLOT
@run_guarded
def rates(iterations, config_path, platform_path, as_json, plot_dir) -> None:
    """Iterations per second, in-process: iiwa IK step, dual-step IK step, admittance step.

    Each rate is the best of the YAML's `repeats` runs of `iterations` calls, after a
    warm-up that loads the compiled kernels.  The table sets each beside the paper's C++
    rate and this project's target; the machine's speed can vary by 1.5-2x from minute to
    minute, so run it more than once before reading a small margin.

    \b
    Examples:
      i2snake bench rates
      i2snake bench rates --json --plot /tmp/bench_plots
    """
    import dataclasses

    make_plot_dir(plot_dir)

    from i2snake.control import benchmarks as B

    cfg, setup = _load(config_path, platform_path)
    if iterations is not None:
        cfg = dataclasses.replace(cfg, rates=dataclasses.replace(cfg.rates, iterations=iterations))
    B.warm_up(setup, cfg)
    _err("bench rates: timing …")
    doc = B.measure_rates(setup, cfg, time.perf_counter)
    plots = [_plot_rates(plot_dir, doc)] if plot_dir is not None else []
    if as_json:
        echo_json({**doc, "plots": plots} if plots else doc)
        return

    def khz(v: float | None) -> str:
        return "—" if v is None else f"{v / 1e3:.1f} kHz"

    rows = []
    for key, (label, paper, target) in B.RATE_REFERENCES.items():
        met = "" if target is None else ("yes" if doc[key] >= target else "NO")
        rows.append([label, khz(doc[key]), f"{1e6 / doc[key]:.2f}", khz(paper), khz(target), met])
    _table(
        "In-process rates",
        ["quantity", "rate", "µs per call", "paper (C++)", "target", "met"],
        rows,
    )
    for p in plots:
        click.echo(f"wrote {p}")


@bench.command(short_help="The control loop's own cost per tick, per mode, against its period.")
@click.option(
    "--scenario",
    "scenario_name",
    default="demo",
    show_default=True,
    help="A shipped scenario NAME or a scenario YAML (as `i2snake simulate`).",
)
@JSON
@PLOT
@run_guarded
def loop(scenario_name, as_json, plot_dir) -> None:
    """The control loop's own cost per tick, per mode, against the tick period.

    Runs the scenario in the simulator and times each tick of the teleoperation runtime —
    pedals, master, F/T block, admittance or dual-step IK, limits, commands — without the
    physics step and without the simulator's observer (contacts, true poses: the robot has
    neither).  This is what the 1 kHz loop on the robot must fit in, beside the drivers'
    threads; the table gives median, 99th percentile and largest tick per mode and the ticks
    over the period.  A busy machine shows in the largest and the 99th percentile first.

    \b
    Examples:
      i2snake bench loop
      i2snake bench loop --scenario global_positioning --json --plot /tmp/bench_plots

    \b
    JSON: {"scenario", "period_s", "modes": {MODE | "all": {"ticks", "median_s", "p99_s",
          "max_s", "over_budget"}}, "plots"}
    """
    import gc

    from i2snake.cli.teleop_cmds import _resolve_scenario

    from i2snake.runtime.clock import tick_cost_stats
    from i2snake.runtime.session import run_scenario
    from i2snake.teleop.config import load_scenario

    make_plot_dir(plot_dir)
    sc = load_scenario(_resolve_scenario(scenario_name))
    log: list[tuple[float, str]] = []
    _err(f"bench loop: {sc.name}, {sc.duration:g} s simulated …")
    gc.collect()
    summary, _ = run_scenario(sc, tick_clock=time.perf_counter, tick_log=log)
    period = summary.duration_s / max(len(log), 1)
    log = log[1:]  # the first tick loads what the runtime's warm-up could not
    doc = {"scenario": sc.name, "period_s": period, "modes": tick_cost_stats(log, period)}
    plots = [_plot_loop(plot_dir, log, period, sc.name)] if plot_dir is not None else []
    if plots:
        doc["plots"] = plots
    if as_json:
        echo_json(doc)
        return
    rows = [
        [
            m,
            str(v["ticks"]),
            f"{v['median_s'] * 1e6:.0f}",
            f"{v['p99_s'] * 1e6:.0f}",
            f"{v['max_s'] * 1e6:.0f}",
            f"{v['over_budget']} ({100 * v['over_budget'] / v['ticks']:.2f} %)",
        ]
        for m, v in doc["modes"].items()
    ]
    _table(
        f"Control loop cost per tick — {sc.name}, period {period * 1e3:g} ms",
        ["mode", "ticks", "median [µs]", "p99 [µs]", "max [µs]", "over the period"],
        rows,
    )
    for p in plots:
        click.echo(f"wrote {p}")


def _plot_loop(plot_dir: Path, log, period: float, name: str) -> str:
    """Histogram of the tick cost per mode (log scale), the period marked."""
    plt = _pyplot()
    plot_dir.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(8.0, 3.6))
    costs = np.array([c for c, _ in log]) * 1e6
    bins = np.geomspace(max(costs.min(), 1.0), max(costs.max(), period * 1e6) * 1.1, 60)
    for m in sorted({m for _, m in log}):
        ax.hist([c * 1e6 for c, mm in log if mm == m], bins=bins, histtype="step", lw=1.5, label=m)
    ax.axvline(period * 1e6, c="black", ls="--", lw=1.2, label=f"period {period * 1e3:g} ms")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("tick cost [µs] (control loop only)")
    ax.set_ylabel("ticks")
    ax.set_title(f"Control loop cost per tick: {name}")
    ax.legend(fontsize=8)
    path = _save_figure(fig, plot_dir, "loop.png")
    return str(path)


def _plot_rates(plot_dir: Path, doc: dict) -> str:
    """Bars of the measured rates (log scale) with the paper's rate and the target marked."""
    from i2snake.control import benchmarks as B

    plt = _pyplot()
    plot_dir.mkdir(parents=True, exist_ok=True)
    refs = list(B.RATE_REFERENCES.items())
    fig, ax = plt.subplots(figsize=(9.5, 3.6))
    y = np.arange(len(refs))[::-1]
    ax.barh(y, [doc[k] for k, _ in refs], color="tab:blue", alpha=0.8, label="measured")
    for yi, (key, (_, paper, target)) in zip(y, refs, strict=True):
        if paper is not None:
            ax.plot([paper] * 2, [yi - 0.4, yi + 0.4], c="tab:orange", lw=2.5)
        if target is not None:
            ax.plot([target] * 2, [yi - 0.4, yi + 0.4], c="black", lw=1.5, ls="--")
        ax.text(doc[key] * 1.08, yi, f"{doc[key] / 1e3:.0f} kHz", va="center", fontsize=8)
    ax.plot([], [], c="tab:orange", lw=2.5, label="paper (C++)")
    ax.plot([], [], c="black", lw=1.5, ls="--", label="target")
    ax.set_yticks(y, [label for _, (label, _, _) in refs], fontsize=8)
    ax.set_xscale("log")
    ax.set_xlim(5e2, max(doc.values()) * 4)
    ax.set_xlabel("iterations per second (this machine, one core, in-process)")
    ax.set_title("Control rates against the paper's and the targets")
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
    path = _save_figure(fig, plot_dir, "rates.png")
    return str(path)
