"""``i2snake scene list|show``, ``i2snake sim`` and ``i2snake bench sim``: the simulator."""

from __future__ import annotations

import contextlib
import sys
from pathlib import Path

import click
from i2snake.cli._common import FiniteFloatRange, check_writable, echo_json, run_guarded


@click.group()
def scene() -> None:
    """Simulator scenes (scenes/*.yaml with kind: simulator)."""


@scene.command("list")
@click.option("--json", "as_json", is_flag=True, help="Print JSON alone on stdout.")
@run_guarded
def scene_list(as_json: bool) -> None:
    """List the shipped simulator scenes.

    \b
    Example:
      i2snake scene list
    """
    from i2snake.config.scene import list_scenes, load_scene

    names = list_scenes()
    rows = []
    for n in names:
        try:
            rows.append({"name": n, "description": load_scene(n).description, "error": None})
        except Exception as exc:  # a broken scene is listed with its one-line error
            rows.append({"name": n, "description": "", "error": str(exc)})
    if as_json:
        echo_json(rows)
        return
    for r in rows:
        click.echo(f"{r['name']:<16} {r['error'] or r['description']}")


@scene.command("show")
@click.argument("name")
@click.option(
    "--camera",
    type=click.Choice(["overview", "tip"]),
    default="overview",
    show_default=True,
    help="Room view or the snake's tip camera (with its light).",
)
@click.option(
    "--out",
    "out",
    type=click.Path(dir_okay=False, path_type=Path),
    required=True,
    help="PNG file to write.",
)
@click.option(
    "--settle",
    type=FiniteFloatRange(min=0.0, max=600.0),
    default=0.1,
    show_default=True,
    help="Simulated seconds before the shot.",
)
@run_guarded
def scene_show(name: str, camera: str, out: Path, settle: float) -> None:
    """Render a scene headless to a PNG file.

    \b
    Examples:
      i2snake scene show ent --out room.png
      i2snake scene show ent --camera tip --out tip.png
    """
    from i2snake.sim import World
    from i2snake.sim.png import write_png

    kind = out.suffix.lower()
    if kind not in (".png", ".jpg", ".jpeg"):  # now, not after the render
        raise click.ClickException(f"--out {out}: a .png or .jpg file name, got {kind or 'none'!r}")
    check_writable(out, "--out")
    with World(name) as w:
        w.run(max(0.0, settle))
        rgb = w.render_tip()[0] if camera == "tip" else w.render_overview()
    if kind == ".png":
        write_png(out, rgb)
    else:
        from PIL import Image

        Image.fromarray(rgb).save(out, format="JPEG", quality=92)
    click.echo(f"wrote {out} ({rgb.shape[1]}×{rgb.shape[0]}, {camera} camera)", err=True)


@click.command()
@click.option(
    "--scene", "scene_name", default="ent", show_default=True, help="Scene name or YAML path."
)
@click.option("--gui", is_flag=True, help="Open the PyBullet GUI, paced to the wall clock.")
@click.option(
    "--duration",
    type=FiniteFloatRange(min=0.0, min_open=True, max=3600.0),
    default=5.0,
    show_default=True,
    help="Simulated seconds to run (Ctrl-C ends it early, with its summary).",
)
@click.option(
    "--json", "as_json", is_flag=True, help="Print the run summary as JSON alone on stdout."
)
@run_guarded
def sim(scene_name: str, gui: bool, duration: float, as_json: bool) -> None:
    """Run a scene with the arm holding still (headless by default).

    \b
    Examples:
      i2snake sim --scene ent --duration 2
      i2snake sim --scene ent --gui            # keys: i/k j/l u/o push the handle, 1/2/3 pedals
    """
    from i2snake.sim import World
    from i2snake.sim._pybullet import stdout_to_stderr
    from i2snake.sim.run import run_hold

    # the GUI's threads print to stdout while they start and stop: keep stdout for --json
    quiet = stdout_to_stderr() if gui else contextlib.nullcontext()
    with quiet, World(scene_name, gui=gui) as w:
        summary = run_hold(w, duration, gui=gui)
    if as_json:
        echo_json(summary.as_dict())
        if summary.stopped:
            sys.exit(1)
        return
    s = summary
    click.echo(
        f"simulated {s.sim_time:.3f} s in {s.wall_time:.3f} s (real-time factor {s.rtf:.2f}); "
        f"arm drift {s.max_arm_error:.2e} rad; largest contact force {s.max_contact_force:.3f} N"
    )
    if s.arm_stopped:
        click.echo(f"the arm stopped at {s.arm_stopped}")
    if s.stopped:
        click.echo(f"stopped by {s.stopped} after {s.sim_time:.3f} s", err=True)
        sys.exit(1)


@click.command(
    "sim", short_help="The simulator's real-time factor, without and with the tip camera."
)
@click.option(
    "--scene", "scene_name", default="ent", show_default=True, help="Scene name or YAML path."
)
@click.option(
    "--duration",
    type=FiniteFloatRange(min=0.1),
    default=2.0,
    show_default=True,
    help="Simulated seconds per measurement.",
)
@click.option("--json", "as_json", is_flag=True, help="Print JSON alone on stdout.")
@run_guarded
def bench_sim(scene_name: str, duration: float, as_json: bool) -> None:
    """Benchmark the simulator: real-time factor without/with the tip camera, frame time.

    \b
    Example:
      i2snake bench sim --json
    """
    from i2snake.sim.run import bench_sim as run_bench

    click.echo(f"benchmarking scene {scene_name} ({duration:g} s per measurement)…", err=True)
    res = run_bench(scene_name, duration)
    if as_json:
        echo_json(res)
        return
    targets = {"rtf_no_camera": ">= 5", "rtf_with_camera": ">= 1", "camera_frame_ms": "<= 66"}
    for k, v in res.items():
        click.echo(f"{k:<20} {v:10.2f}   {targets.get(k, '')}")
    sys.stdout.flush()


@click.command(
    "contact", short_help="Contact quality: each snake section pressed into the oesophagus wall."
)
@click.option(
    "--scene", "scene_name", default="ent", show_default=True, help="Scene name or YAML path."
)
@click.option("--json", "as_json", is_flag=True, help="Print JSON alone on stdout.")
@click.option(
    "--plot",
    "plot_dir",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    help="Write contact.png (swing and penetration of each press) into this directory.",
)
@run_guarded
def bench_contact(scene_name: str, as_json: bool, plot_dir: Path | None) -> None:
    """Contact quality: press each snake section into the oesophagus wall and see it settle.

    Each of the six section coordinates is bent by its motors to six angles (ideal
    transmission), well past where the wall lets it go, held, then watched for 0.1 s.  A press
    settles when the body is less than 1 mm inside the wall and no joint swings by 0.1 rad or
    more.  It takes about 3.5 minutes on a 2-core machine (204 s here), and says which press
    it is at on stderr.

    \b
    Examples:
      i2snake bench contact
      i2snake bench contact --json --plot /tmp/bench_plots
    """
    from i2snake.sim.run import bench_contact as run_bench

    def progress(i: int, n: int) -> None:
        click.echo(f"press {i + 1}/{n}…", err=True)

    if plot_dir is not None:  # before minutes of presses, not after
        plot_dir.mkdir(parents=True, exist_ok=True)
    res = run_bench(scene_name, progress=progress)
    if plot_dir is not None:
        res["plots"] = [_plot_contact(plot_dir, res)]
    if as_json:
        echo_json(res)
        return
    for c in res["cases"]:
        click.echo(
            f"section {c['section']}  bend {c['bend_rad']:+.2f} rad  swing "
            f"{c['swing_rad'] * 1e3:7.1f} mrad  penetration {c['penetration_m'] * 1e3:5.2f} mm  "
            f"force {c['force_n']:6.1f} N  {'settled' if c['settled'] else 'NOT SETTLED'}"
        )
    click.echo(
        f"{res['settled']}/{res['presses']} settled; swing median "
        f"{res['swing_median_rad'] * 1e3:.1f} mrad, 90 % {res['swing_p90_rad'] * 1e3:.1f}, max "
        f"{res['swing_max_rad'] * 1e3:.1f}; penetration max {res['penetration_max_m'] * 1e3:.2f} mm"
    )


def _plot_contact(plot_dir: Path, res: dict) -> str:
    """Swing and penetration of each press, bars coloured by whether it settled."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plot_dir.mkdir(parents=True, exist_ok=True)
    cases = res["cases"]
    x = range(len(cases))
    colours = ["tab:green" if c["settled"] else "tab:red" for c in cases]
    labels = [f"s{c['section']} {c['bend_rad']:+.1f}" for c in cases]
    fig, axes = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    axes[0].bar(x, [c["swing_rad"] * 1e3 for c in cases], color=colours)
    axes[0].axhline(100.0, color="k", lw=0.8, ls="--", label="settled below 100 mrad")
    axes[0].set_ylabel("joint swing, peak to peak [mrad]")
    axes[0].legend(fontsize=8)
    axes[0].set_title(
        f"a section pressed into the oesophagus wall: {res['settled']}/{res['presses']} settled"
    )
    axes[1].bar(x, [c["penetration_m"] * 1e3 for c in cases], color=colours)
    axes[1].axhline(1.0, color="k", lw=0.8, ls="--", label="1 mm")
    axes[1].set_ylabel("penetration [mm]")
    axes[1].legend(fontsize=8)
    axes[1].set_xticks(list(x))
    axes[1].set_xticklabels(labels, rotation=90, fontsize=7)
    axes[1].set_xlabel("section coordinate and commanded bend [rad]")
    fig.tight_layout()
    path = plot_dir / "contact.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return str(path)
