"""``i2snake calibrate``: tendons, F/T sensor, master registration, motor homing, payload.

Thin commands over :mod:`i2snake.calibration.procedures`: build the devices (one function,
:func:`_make_backends`), run the procedure with a progress bar on stderr, merge the result into
the calibration YAML (atomically: a failed run leaves the previous file byte-identical), write
PNG plots with ``--plot DIR``, and print a table, or with ``--json`` the identified values (and,
in sim, the ground truth beside them, read only after the fit).
"""

from __future__ import annotations

import contextlib
import datetime
import math
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click
import numpy as np
from i2snake.cli._common import (
    FiniteFloatRange,
    check_writable,
    echo_json,
    make_plot_dir,
    run_guarded,
)

if TYPE_CHECKING:  # pragma: no cover - imported lazily: `i2snake --help` stays fast
    from i2snake.calibration.procedures import CalibrationRig

DEFAULT_OUT = Path("calibration.yaml")


def _make_backends(
    backend: str,
    scene: str,
    command: str = "tendons",
    *,
    sweep: str = "full",
    jam: tuple[str, ...] = (),
    emulate: bool = False,
    hardware: Path | None = None,
    cal_file: Path | None = None,
) -> CalibrationRig:
    """The devices and callbacks of ``backend`` (``"sim"`` or ``"real"``) for ``scene``.

    The one place where the calibration commands meet the simulator and the drivers.
    ``command`` (tendons, ft, master, home) says which devices the rig presents.  ``real``:
    the drivers at the addresses of ``hardware`` (required: the shipped ``hardware.yaml``
    holds examples), or with ``emulate`` against emulators on this machine with a hidden
    ground truth.
    """
    if backend == "real":
        if jam:
            raise click.ClickException("--sim-jam is a simulator fault injection (--backend sim)")
        if hardware is None and not emulate:  # as teleop: never the example addresses
            raise click.ClickException(
                "--backend real calibrates the robot at the addresses of its hardware file: "
                "give it with --hardware FILE (the shipped assets/config/hardware.yaml holds "
                "example addresses); --emulate runs the real drivers on emulated devices instead"
            )
        from i2snake.drivers.calibration_rig import make_real_rig

        return make_real_rig(
            scene, command, hardware=hardware, emulate=emulate, sweep=sweep, cal_file=cal_file
        )
    if emulate or hardware is not None or cal_file is not None:
        raise click.ClickException("--emulate, --hardware and --cal go with --backend real")
    from i2snake.sim.calibration_devices import make_sim_rig

    return make_sim_rig(scene, command, sweep=sweep, jam=jam)


def _options(f: Callable[..., Any]) -> Callable[..., Any]:
    for opt in reversed(
        [
            click.option(
                "--backend",
                type=click.Choice(["sim", "real"]),
                default="sim",
                show_default=True,
                help="Simulated devices (PyBullet) or the real robot's drivers.",
            ),
            click.option(
                "--emulate",
                is_flag=True,
                help="With --backend real: run the real drivers against emulated devices on "
                "this machine (virtual CAN, 127.0.0.1) with a hidden ground truth.",
            ),
            click.option(
                "--hardware",
                type=click.Path(dir_okay=False, path_type=Path),
                default=None,
                help="Hardware YAML for --backend real: the robot's addresses (required "
                "without --emulate; with it, its settings on the emulated devices; default: "
                "the shipped assets/config/hardware.yaml).",
            ),
            click.option(
                "--scene", default="ent", show_default=True, help="Scene name or YAML file."
            ),
            click.option("--json", "as_json", is_flag=True, help="Print JSON alone on stdout."),
            click.option(
                "--plot",
                "plot_dir",
                type=click.Path(file_okay=False, path_type=Path),
                default=None,
                help="Write PNG plots of the fits into this directory.",
            ),
            click.option(
                "--out",
                type=click.Path(dir_okay=False, path_type=Path),
                default=DEFAULT_OUT,
                show_default=True,
                help="Calibration file to update (only this command's section is replaced).",
            ),
        ]
    ):
        f = opt(f)
    return f


def _now() -> str:
    return datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")


def _check_out(out: Path) -> None:
    """Refuse an ``--out`` that could not be written *before* any device moves: a file there
    must be a calibration file (it is merged into), and its directory must take a new file."""
    from i2snake.calibration.files import load_calibration

    if out.exists():
        load_calibration(out)  # ConfigError (one line) if it is not a calibration file
    if not out.parent.is_dir():  # a mistyped folder is not made: the file would be lost in it
        raise click.ClickException(f"--out {out}: there is no folder {out.parent}")
    check_writable(out, "--out")


@contextlib.contextmanager
def _rig(
    backend: str, scene: str, command: str, out: Path, plot_dir: Path | None, **opts: Any
) -> Iterator[CalibrationRig]:
    _check_out(out)
    make_plot_dir(plot_dir)
    opts = {k: v for k, v in opts.items() if v not in (None, False, ())}
    before = _contents(out)

    def what_of_out() -> str:  # said on a stop: was the file written before it?
        if _contents(out) == before:
            return f"{out} was not changed (it is saved only when a procedure has finished)"
        return f"{out} was saved before the stop"

    if backend != "real":
        try:
            rig = _make_backends(backend, scene, command, **opts)
            try:
                yield rig
            finally:
                rig.close()
        except KeyboardInterrupt:  # click's own word for it was "Aborted!", and no more
            raise click.ClickException(f"stopped (Ctrl-C); {what_of_out()}") from None
        return
    from i2snake.runtime.robot_session import StoppedBySignal, safe_stop_signals

    # the robot's drives, arm and sensors: SIGTERM as Ctrl-C from the first device opened to
    # the last closed (SIGTERM had killed the process with the drives enabled and turning),
    # and a second signal does not cut the return and the close short
    try:
        with safe_stop_signals() as guard:
            rig = _make_backends(backend, scene, command, **opts)
            try:
                yield rig
            finally:
                guard.stopping = True  # the close (the drives' safe stop) runs to its end
                rig.close()
    except StoppedBySignal as exc:
        raise click.ClickException(
            f"{exc}: the devices were brought back and closed; {what_of_out()}"
        ) from None


def _contents(path: Path) -> bytes | None:
    try:
        return path.read_bytes()
    except OSError:
        return None


@contextlib.contextmanager
def _progress(what: str) -> Iterator[Callable[[int, int, str], None]]:
    """A rich progress bar on stderr, where it is a terminal (as teleop's: a log or a pipe got
    only the blank line the transient bar leaves); yields the procedures' ``progress``
    callback."""
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

    console = Console(stderr=True)
    if not console.is_terminal:
        yield lambda done, total, label: None
        return
    with Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        TextColumn("{task.completed}/{task.total}"),
        TimeRemainingColumn(),
        console=console,
        transient=True,
    ) as bar:
        task = bar.add_task(what, total=None)

        def update(done: int, total: int, label: str) -> None:
            bar.update(task, completed=done, total=total, description=f"{what}: {label}")

        yield update


def _need(rig: CalibrationRig, *names: str) -> None:
    missing = [n for n in names if getattr(rig, n) is None]
    if missing:
        raise click.ClickException(f"this backend provides no {', '.join(missing)}")


def _save(out: Path, rig: CalibrationRig, date: str, **sections: Any) -> Path:
    from i2snake.calibration.files import SECTION_DEVICE, dumps, update_calibration
    from i2snake.calibration.procedures import calibration_update
    from i2snake.errors import I2SnakeError

    # only the devices this command measured: a section made on another device of a role
    # this command did not use (the snake, for `calibrate ft`) is kept
    roles = {SECTION_DEVICE[s] for s in sections}
    devices = {r: i for r, i in rig.devices().items() if r in roles}
    update = calibration_update(date, devices, **sections)
    try:
        update_calibration(out, update)
    except (I2SnakeError, OSError) as exc:  # checked before the run; the file changed since
        why = str(exc) if isinstance(exc, I2SnakeError) else f"{exc.strerror or exc}"
        raise click.ClickException(
            f"{out}: not saved ({why}); the new result, to paste into a calibration file:\n"
            + dumps(update)
        ) from None
    return out


def _table(title: str, columns: list[str], rows: list[list[str]]) -> None:
    from rich.console import Console
    from rich.table import Table

    t = Table(title=title)
    for c in columns:
        t.add_column(c)
    for r in rows:
        t.add_row(*r)
    Console(markup=False).print(t)  # "[rad]" is a unit, not rich markup


@click.group()
def calibrate() -> None:
    """Identify what the hardware really does and save it for teleoperation.

    Each subcommand runs one procedure on the chosen backend, updates its own section of the
    calibration file (written atomically; a failed run leaves the old file untouched) and
    prints a table, or JSON with --json.

    \b
    Examples:
      i2snake calibrate tendons --backend sim --scene ent --json
      i2snake calibrate tendons --backend real --emulate --sweep short
      i2snake calibrate ft --plot plots/
      i2snake calibrate master --out calib.yaml
      i2snake calibrate home --backend sim
      i2snake calibrate payload --plot plots/
    """


# ---------------------------------------------------------------------------------------------


def run_tendons(rig: CalibrationRig, out: Path, plot_dir: Path | None) -> dict:
    """Sweep, fit, save; the ``calibrate tendons --json`` document."""
    from i2snake.calibration.procedures import calibrate_tendons

    _need(rig, "snake", "pose_sensor")
    with _progress("tendon sweep") as progress:
        result = calibrate_tendons(
            rig.snake,
            rig.pose_sensor,
            rig.advance,
            snake=rig.snake_model,
            config=rig.tendon_config,
            progress=progress,
        )
    date = _now()
    _save(out, rig, date, tendons=result.section(date))
    if plot_dir is not None:
        from i2snake.calibration.plots import plot_tendon_fits

        plot_tendon_fits(result, plot_dir / "tendons.png")
    truth = rig.ground_truth_tendons() if rig.ground_truth_tendons is not None else None
    stretch = rig.ground_truth_stretch() if rig.ground_truth_stretch is not None else None
    dofs = []
    for f in result.fits:
        d: dict[str, Any] = {
            "name": f.name,
            "backlash_rad": f.backlash,
            "backlash_std_rad": f.backlash_std,
            "gain": f.gain,
            "gain_std": f.gain_std,
            "offset_rad": f.offset,
            "offset_std_rad": f.offset_std,
            "rms_residual_rad": f.rms_residual,
        }
        if truth is not None and f.name in truth:
            d["backlash_true_rad"], d["gain_true"] = (float(v) for v in truth[f.name])
        if stretch is not None and f.name in stretch:
            d["compliance_true_m_per_n"] = float(stretch[f.name])
        dofs.append(d)
    return {"dofs": dofs, "file": str(out), "_fits": result}


@calibrate.command()
@_options
@click.option(
    "--sweep",
    type=click.Choice(["full", "short"]),
    default="full",
    show_default=True,
    help="Sweep length: full (three amplitudes) or short (one amplitude, coarser stairs; for CI).",
)
@click.option(
    "--sim-jam",
    "sim_jam",
    multiple=True,
    hidden=True,
    help="Sim fault injection: seize the motor of this DOF (repeatable).",
)
@run_guarded
def tendons(
    backend: str,
    emulate: bool,
    hardware: Path | None,
    scene: str,
    as_json: bool,
    plot_dir: Path | None,
    out: Path,
    sweep: str,
    sim_jam: tuple[str, ...],
) -> None:
    """Backlash (deadband) and gain (elongation) of each snake DOF.

    Sweeps every DOF with triangle waves of growing amplitude while the tip sensor measures
    the joint angles, fits deadband b and gain g with uncertainties, and saves them;
    teleoperation compensates with u = (x_d − c)/g + (b/2)·tanh(ẋ_d/v₀).

    \b
    --backend sim: the simulated snake and its tip pose sensor.
    --backend real: the snake's EPOS2 drives (CANopen) and the EM sensor on the tip from
      PLUS Server over OpenIGTLink (hardware.yaml tip_sensor: a TRANSFORM of the tip in
      the snake base frame, mm); the snake is swept in free space, so clear it first.
    --backend real --emulate: the same drivers against emulated drives and a simulated
      snake (scene play, hidden gains) streaming its tip pose.

    The ± of each value is its standard uncertainty from the fit's residuals: the sensor's
    noise, not the model's error.  A tendon that stretches under load (the simulated scene's
    compliance, `transmission.ground_truth_compliance`) is no pure deadband: the fit takes
    the stretch as more play and less gain, which the true values (the play and the gain of
    the transmission) leave out.  On the ent scene (full sweep) that is 0.3–0.7 mrad more
    play and 0.15–0.5 % less gain on each bending DOF; on a copy of it without the stretch
    every fit lies within 2σ of the truth.

    \b
    JSON: {"dofs": [{"name", "backlash_rad", "backlash_std_rad", "gain", "gain_std",
                     "offset_rad", "offset_std_rad", "rms_residual_rad",
                     "backlash_true_rad", "gain_true", "compliance_true_m_per_n"}],
           "file"}   (the _true values only in sim and with --emulate; the compliance only
                       in sim: the emulated snake carries no load, so it does not stretch)
    """
    with _rig(
        backend,
        scene,
        "tendons",
        out,
        plot_dir,
        sweep=sweep,
        jam=tuple(sim_jam),
        emulate=emulate,
        hardware=hardware,
    ) as rig:
        doc = run_tendons(rig, out, plot_dir)
    fits = doc.pop("_fits")
    if as_json:
        echo_json(doc)
        return
    rows = []
    for f, d in zip(fits.fits, doc["dofs"], strict=True):
        row = [
            f.name,
            f"{f.backlash * 1e3:.2f} ± {f.backlash_std * 1e3:.2f}",
            f"{f.gain:.4f} ± {f.gain_std:.4f}",
            f"{f.rms_residual * 1e3:.2f}",
        ]
        if "gain_true" in d:
            row += [f"{d['backlash_true_rad'] * 1e3:.2f}", f"{d['gain_true']:.4f}"]
        rows.append(row)
    cols = ["DOF", "backlash [mrad]", "gain", "residual [mrad]"]
    if rows and len(rows[0]) > 4:
        cols += ["true backlash [mrad]", "true gain"]
    _table(f"tendon calibration → {out}", cols, rows)
    stretching = [d["name"] for d in doc["dofs"] if d.get("compliance_true_m_per_n", 0.0) > 0]
    if stretching:
        click.echo(
            f"The true values leave out the stretch of {len(stretching)} DOFs' tendons "
            f"(compliance up to {max(d['compliance_true_m_per_n'] for d in doc['dofs']):.3g} "
            "m/N), which the fit takes as more play and less gain; ± is the fit's noise only."
        )


# ---------------------------------------------------------------------------------------------


def run_ft(rig: CalibrationRig, out: Path, plot_dir: Path | None) -> dict:
    """Bias (and known-load check), save; the ``calibrate ft --json`` document."""
    from i2snake.calibration.procedures import calibrate_ft

    _need(rig, "force_sensor")
    loads = rig.known_loads if rig.apply_load is not None else None
    with _progress("F/T sensor") as progress:
        result = calibrate_ft(
            rig.force_sensor,
            rig.advance,
            known_loads=loads,
            apply_load=rig.apply_load,
            cal_file=rig.cal_file,
            progress=progress,
        )
    date = _now()
    _save(out, rig, date, ft=result.section(date))
    if plot_dir is not None:
        from i2snake.calibration.plots import plot_ft

        plot_ft(result, plot_dir / "ft.png")
    doc: dict[str, Any] = {
        "bias": result.bias,
        "bias_std": result.rest.bias_std,
        "noise_std": result.rest.noise_std,
        "gain_error": None if result.check is None else result.check.gain_error,
        "max_crosstalk": None if result.check is None else result.check.max_crosstalk,
    }
    if loads is None:
        doc["axis_check"] = "skipped (sim only)"
    info = rig.extra.get("ft_calibration")
    if info is not None:
        doc["cal"] = {
            "serial": info.serial,
            "body_style": info.body_style,
            "part_number": info.part_number,
            "rated": info.max,
        }
    if rig.ground_truth_ft_bias is not None:
        doc["bias_true"] = np.asarray(rig.ground_truth_ft_bias(), dtype=float)
    doc["file"] = str(out)
    return doc


@calibrate.command(name="ft")
@_options
@click.option(
    "--cal",
    "cal_file",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="ATI .cal file (XML) of the transducer, for --backend real (default: hardware.yaml "
    "force_sensor.netft.calibration, or daq.calibration; with --emulate the shipped "
    "synthetic one).",
)
@run_guarded
def ft_cmd(
    backend: str,
    emulate: bool,
    hardware: Path | None,
    scene: str,
    as_json: bool,
    plot_dir: Path | None,
    out: Path,
    cal_file: Path | None,
) -> None:
    """Force/torque sensor bias at rest, and (sim only) the axis check with known loads.

    The bias is taken only if the samples show rest (no hand on the handle, no drift).

    \b
    --backend sim: bias, then the known-load axis check (gain error, cross-talk).
    --backend real: the ATI Net F/T over RDT (hardware.yaml force_sensor.netft), or with
      force_sensor.kind: daq the paper's ATI transducer on an NI DAQ (NI-DAQmx, the daq
      extra), and its ATI .cal file (serial = the device id in the calibration file, rated
      range); bias only: the known-load axis check is sim only (no loads are applied on
      hardware).

    \b
    With a payload on the sensor (the platform's mount.payload, or the file's payload
    section) the bias includes its weight in the present pose, and a note says so:
    `calibrate payload` fits the two together.

    \b
    JSON: {"bias", "bias_std", "noise_std", "gain_error", "max_crosstalk", "bias_true",
          "payload_kg", "file"}
          [N, N·m; bias_true only in sim and with --emulate; on --backend real also
          "axis_check": "skipped (sim only)" and "cal": {serial, body_style, part_number,
          rated}]
    """
    from i2snake.calibration.ft import AXES, UNITS

    with _rig(
        backend, scene, "ft", out, plot_dir, emulate=emulate, hardware=hardware, cal_file=cal_file
    ) as rig:
        doc = run_ft(rig, out, plot_dir)
    hangs = _payload_on_the_sensor(scene, out)
    doc["payload_kg"] = hangs[0] if hangs else 0.0
    if as_json:
        echo_json(doc)
        return
    rows = []
    for i, ax in enumerate(AXES):
        row = [f"{ax} [{UNITS[i]}]", f"{doc['bias'][i]:.4g}", f"{doc['noise_std'][i]:.3g}"]
        row.append("" if doc["gain_error"] is None else f"{doc['gain_error'][i] * 100:+.2f} %")
        if "bias_true" in doc:
            row.append(f"{doc['bias_true'][i]:.4g}")
        rows.append(row)
    cols = ["axis", "bias", "noise σ", "gain error"] + (["true bias"] if "bias_true" in doc else [])
    _table(f"F/T calibration → {out}", cols, rows)
    if "cal" in doc:
        c = doc["cal"]
        click.echo(f"ATI .cal: {c['serial']} {c['body_style']} {c['part_number']}", err=True)
    if "axis_check" in doc:
        click.echo(f"known-load axis check: {doc['axis_check']}", err=True)
    if hangs:
        click.echo(
            f"note: {hangs[0]:g} kg hang on the sensor ({hangs[1]}); this bias includes "
            "their weight in the arm's present pose.  Teleoperation tares at its start and "
            "takes the weight out at every pose; `i2snake calibrate payload` fits the bias "
            "and the payload together.",
            err=True,
        )


def _payload_on_the_sensor(scene: str, out: Path) -> tuple[float, str] | None:
    """``(mass, where it is said)`` of what hangs on the F/T sensor, as teleoperation takes
    it (the calibration file's ``payload`` section, else the platform's ``mount.payload``);
    ``None`` for none."""
    from i2snake.calibration.files import load_calibration
    from i2snake.config.scene import load_scene
    from i2snake.errors import I2SnakeError

    with contextlib.suppress(I2SnakeError, OSError):
        section = load_calibration(out).payload if out.exists() else None
        if section is not None:
            return (float(section.mass), f"the payload section of {out}") if section.mass else None
    mass = float(load_scene(scene).load_platform().mount.payload.mass)
    return (mass, "the platform's mount.payload") if mass > 0 else None


# ---------------------------------------------------------------------------------------------


def run_payload(rig: CalibrationRig, out: Path, plot_dir: Path | None) -> dict:
    """Wrist poses, fit, save; the ``calibrate payload --json`` document."""
    from i2snake.calibration.procedures import calibrate_payload

    _need(rig, "arm", "force_sensor", "sensor_rotation")
    with _progress("payload") as progress:
        result = calibrate_payload(
            rig.arm,
            rig.force_sensor,
            rig.advance,
            rig.sensor_rotation,
            rig.gravity,
            config=rig.payload_config,
            progress=progress,
        )
    date = _now()
    _save(out, rig, date, payload=result.section(date))
    if plot_dir is not None:
        from i2snake.calibration.plots import plot_payload

        plot_payload(result, plot_dir / "payload.png")
    f = result.fit
    doc: dict[str, Any] = {
        "mass_kg": f.mass,
        "mass_std_kg": f.mass_std,
        "com_m": f.com,
        "com_std_m": f.com_std,
        "bias": result.bias,
        "rms_force_n": f.rms_residual[0],
        "rms_torque_nm": f.rms_residual[1],
        "poses": f.poses,
        "spread_deg": math.degrees(f.spread),
    }
    if rig.ground_truth_payload is not None:
        m, c = rig.ground_truth_payload()
        doc["mass_true_kg"], doc["com_true_m"] = float(m), np.asarray(c, dtype=float)
    if rig.ground_truth_ft_bias is not None:
        doc["bias_true"] = np.asarray(rig.ground_truth_ft_bias(), dtype=float)
    doc["file"] = str(out)
    return doc


@calibrate.command()
@_options
@run_guarded
def payload(
    backend: str,
    emulate: bool,
    hardware: Path | None,
    scene: str,
    as_json: bool,
    plot_dir: Path | None,
    out: Path,
) -> None:
    """Mass and centre of mass of what hangs on the F/T sensor (the paper: the handle alone).

    A single tare takes the payload's weight out only in the pose it was taken in: turned
    in global positioning, the handle reads its weight's new direction as a push, which
    the admittance follows (1.2 kg turned 4° read 0.8 N, 8× f_c).  This command turns the
    wrist (joints 5–7) through 7 poses from where the arm stands, averages the readings at
    rest at each, and fits mass, centre of mass and bias by least squares.  Teleoperation
    then takes the weight out at every orientation (without this section: the platform's
    mount.payload).  Nobody may touch the handle; a swinging snake is refused like a hand.

    
    --backend sim: the simulated arm and F/T sensor; the payload is the scene's platform's
      mount.payload (zero in the shipped one), with a hidden bias and sensor noise.
    --backend real: the KUKA through FRI (start the FRI application on the pendant; the
      wrist turns by up to 1.2 rad, so clear the snake's surroundings) and the ATI Net F/T
      (or with force_sensor.kind: daq the ATI transducer on an NI DAQ).
    --backend real --emulate: the same drivers against a KUKA controller emulator and a
      Net F/T (or NI DAQ) emulator that reads a hidden payload's weight at the emulated
      arm's pose.

    
    JSON: {"mass_kg", "mass_std_kg", "com_m", "com_std_m", "bias", "rms_force_n",
          "rms_torque_nm", "poses", "spread_deg", "mass_true_kg", "com_true_m",
          "bias_true", "file"}  [the *_true in sim and with --emulate only]
    """
    with _rig(backend, scene, "payload", out, plot_dir, emulate=emulate, hardware=hardware) as rig:
        doc = run_payload(rig, out, plot_dir)
    if as_json:
        echo_json(doc)
        return
    empty = doc["mass_kg"] == 0.0  # nothing hangs on it: a centre of mass is not defined
    rows = [
        ["mass [kg]", f"{doc['mass_kg']:.5g}", f"{doc['mass_std_kg']:.2g}"],
        *[
            [f"com {a} [mm]", "—", ""]
            if empty
            else [
                f"com {a} [mm]",
                f"{doc['com_m'][i] * 1e3:.4g}",
                f"{doc['com_std_m'][i] * 1e3:.2g}",
            ]
            for i, a in enumerate("xyz")
        ],
        ["residual force [N]", f"{doc['rms_force_n']:.3g}", ""],
        ["residual torque [N·m]", f"{doc['rms_torque_nm']:.3g}", ""],
    ]
    cols = ["", "identified", "σ"]
    if "mass_true_kg" in doc:
        truth = [doc["mass_true_kg"], *(doc["com_true_m"] * 1e3)]
        for r, v in zip(rows, truth, strict=False):
            r.append(f"{v:.4g}")
        for r in rows[4:]:
            r.append("")
        cols.append("true")
    _table(f"payload on the F/T sensor ({doc['poses']} poses) → {out}", cols, rows)
    if empty:
        click.echo(
            "note: nothing hangs on the sensor (the fitted mass is within its noise of 0 kg);"
            " the bias is the mean reading.",
            err=True,
        )


def _prompt_guide(step: str) -> None:
    from i2snake.calibration.registration import MOTION_PROMPTS

    click.echo(f"{step}: {MOTION_PROMPTS.get(step, step)}", err=True)
    click.pause("press any key to start recording …", err=True)


def _rotation_deg(R: np.ndarray) -> float:
    return math.degrees(math.acos(max(-1.0, min(1.0, (float(np.trace(R)) - 1.0) / 2.0))))


def run_master(rig: CalibrationRig, out: Path, plot_dir: Path | None, scale: float = 0.3) -> dict:
    """Guided motions, Kabsch fit, save; the ``calibrate master --json`` document."""
    from i2snake.calibration.procedures import calibrate_master

    _need(rig, "master")
    with _progress("master registration") as progress:
        result = calibrate_master(
            rig.master, rig.advance, rig.guide or _prompt_guide, scale=scale, progress=progress
        )
    date = _now()
    _save(out, rig, date, master=result.section(date))
    if plot_dir is not None:
        from i2snake.calibration.plots import plot_master

        plot_master(result, plot_dir / "master.png")
    r = result.registration
    T = r.T_monitor_tracker
    doc: dict[str, Any] = {
        "T_monitor_tracker": T,
        "rms_m": r.rms_m,
        "max_m": r.max_m,
        "rms_rad": r.rms_rad,
        "max_rad": r.max_rad,
        "scale": result.scale,
        "scale_limits": list(result.scale_limits),
    }
    if rig.ground_truth_T_monitor_tracker is not None:
        Tt = np.asarray(rig.ground_truth_T_monitor_tracker(), dtype=float)
        doc["T_monitor_tracker_true"] = Tt
        doc["rotation_error_rad"] = math.radians(_rotation_deg(T[:3, :3] @ Tt[:3, :3].T))
        # where the fit puts the true monitor origin, i.e. the error at the start point
        p = np.linalg.inv(Tt)[:3, 3]
        doc["translation_error_m"] = float(np.linalg.norm(T[:3, :3] @ p + T[:3, 3]))
    doc["file"] = str(out)
    return doc


@calibrate.command()
@_options
@click.option(
    "--scale",
    type=FiniteFloatRange(0.05, 1.0),
    default=0.3,
    show_default=True,
    help="Motion scaling hand → target to store (within 0.05–1); a live master (`teleop --master igtl://… --calibration`) starts with it.",
)
@run_guarded
def master(
    backend: str,
    emulate: bool,
    hardware: Path | None,
    scene: str,
    as_json: bool,
    plot_dir: Path | None,
    out: Path,
    scale: float,
) -> None:
    """Tracker → monitor registration from guided motions along the monitor's axes.

    Hold the master at a start point, then move it to the right of the screen, down the
    screen and towards the screen (holding at the end of each); the Kabsch fit gives
    T_monitor_tracker with its residuals.

    \b
    --backend sim: a scripted hand performs the motions.
    --backend real: the EM master from PLUS Server over OpenIGTLink (hardware.yaml
      master); each motion is prompted on stderr, press a key and perform it.
    --backend real --emulate: the emulated PLUS server's hand performs them.

    \b
    JSON: {"T_monitor_tracker", "rms_m", "max_m", "rms_rad", "max_rad", "scale",
           "scale_limits", "file"}  (+ the truth and errors in sim and with --emulate)
    """
    with _rig(backend, scene, "master", out, plot_dir, emulate=emulate, hardware=hardware) as rig:
        doc = run_master(rig, out, plot_dir, scale)
    if as_json:
        echo_json(doc)
        return
    rows = [
        ["residual RMS / max", f"{doc['rms_m'] * 1e3:.2f} / {doc['max_m'] * 1e3:.2f} mm"],
        [
            "axis error RMS / max",
            f"{math.degrees(doc['rms_rad']):.2f} / {math.degrees(doc['max_rad']):.2f}°",
        ],
        [
            "scale",
            f"{doc['scale']:g} (limits {doc['scale_limits'][0]:g}–{doc['scale_limits'][1]:g})",
        ],
    ]
    if "rotation_error_rad" in doc:
        rows.append(
            [
                "error vs truth",
                f"{doc['translation_error_m'] * 1e3:.2f} mm, "
                f"{math.degrees(doc['rotation_error_rad']):.3f}°",
            ]
        )
    _table(f"master registration → {out}", ["", ""], rows)


# ---------------------------------------------------------------------------------------------


def run_home(rig: CalibrationRig, out: Path, plot_dir: Path | None) -> dict:
    """Hard-stop homing, save; the ``calibrate home --json`` document."""
    from i2snake.calibration.procedures import home_axes

    _need(rig, "snake")
    if not rig.homing_stops:
        raise click.ClickException("this backend defines no hard stops to home against")
    with _progress("homing") as progress:
        result = home_axes(
            rig.snake,
            rig.advance,
            rig.homing_stops,
            threshold=rig.homing_threshold,
            speed=rig.homing_speed,
            progress=progress,
        )
    date = _now()
    _save(out, rig, date, homing=result.section(date))
    if plot_dir is not None:
        from i2snake.calibration.plots import plot_homing

        plot_homing(result, plot_dir / "homing.png")
    truth = rig.ground_truth_homing_offsets() if rig.ground_truth_homing_offsets else None
    axes = []
    for name, off in result.offsets.items():
        a: dict[str, Any] = {"name": name, "offset_rad": off}
        if truth is not None and name in truth:
            a["offset_true_rad"] = float(truth[name])
        axes.append(a)
    return {"axes": axes, "file": str(out)}


@calibrate.command()
@_options
@run_guarded
def home(
    backend: str,
    emulate: bool,
    hardware: Path | None,
    scene: str,
    as_json: bool,
    plot_dir: Path | None,
    out: Path,
) -> None:
    """Motor zero (straight snake) per axis by hard stop, saved as offsets.

    Each axis is driven slowly to its mechanical stop; the stall is found by the
    current-threshold method and offset = measured − known stop position.
    `teleop --backend real --calibration FILE` takes them as the snake drives' zero
    (q_true = q_measured − offset) when the file has no tendon fit (`calibrate tendons`
    sweeps un-homed: its offsets hold that zero already), valid while the drives stay
    powered: an incremental encoder counts from where its drive powers up.

    \b
    --backend real: the snake's EPOS2 drives in Position Mode, the current read from
      the drives; hardware.yaml snake: homing_method −3/−4 (direction), homing_offset
      (the stop's distance from zero [rad]), homing_current [A], homing_speed [rad/s].

    \b
    JSON: {"axes": [{"name", "offset_rad", "offset_true_rad"}], "file"}
          (_true only in sim and with --emulate)
    """
    with _rig(backend, scene, "home", out, plot_dir, emulate=emulate, hardware=hardware) as rig:
        doc = run_home(rig, out, plot_dir)
    if as_json:
        echo_json(doc)
        return
    rows = [
        [a["name"], f"{a['offset_rad'] * 1e3:.3f}"]
        + ([f"{a['offset_true_rad'] * 1e3:.3f}"] if "offset_true_rad" in a else [])
        for a in doc["axes"]
    ]
    cols = ["axis", "offset [mrad]"] + (["true [mrad]"] if rows and len(rows[0]) > 2 else [])
    _table(f"homing → {out}", cols, rows)
