"""``i2snake teleop``, ``simulate``, ``replay`` and ``plot``: the product's main job."""

from __future__ import annotations

import math
import os
import sys
from pathlib import Path
from xml.sax.saxutils import escape, quoteattr

import click
from i2snake.cli._common import (
    FiniteFloatRange,
    check_recording,
    check_writable,
    echo_json,
    json_text,
    run_guarded,
)

from i2snake.resources import scenarios_dir

DEMO_SCENARIO = "demo"


def _progress(duration: float, label: str):
    """A rich progress bar on stderr for ``duration`` simulated seconds (None if quiet)."""
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

    console = Console(stderr=True)
    if not console.is_terminal:
        return None, None
    prog = Progress(
        TextColumn(label),
        BarColumn(),
        TextColumn("{task.completed:.1f}/{task.total:.1f} s"),
        TimeRemainingColumn(),
        console=console,
        transient=True,
    )
    task = prog.add_task(label, total=duration)
    return prog, (lambda t: prog.update(task, completed=t))


def _resolve_scenario(name_or_path: str) -> Path:
    """The scenario file ``simulate`` runs (:func:`i2snake.teleop.config.scenario_path`)."""
    from i2snake.teleop.config import scenario_path

    return scenario_path(name_or_path)


def _with_ft_samples(sc, ft_samples: bool):
    """The scenario recording every F/T sample (``--ft-samples``)."""
    import dataclasses

    if not ft_samples:
        return sc
    return dataclasses.replace(sc, teleop=dataclasses.replace(sc.teleop, record_ft_samples=True))


def _same_file(a: Path, b: Path) -> bool:
    return Path(b).exists() and Path(a).resolve() == Path(b).resolve()


def _scenario_inputs(sc) -> list[Path]:
    """The files a scenario run reads (a ``--record`` or ``--junit`` may not be one of
    them): the scenario, its scripts, its calibration and its scene file."""
    rels = [sc.master, sc.wrench, sc.calibration]
    out = [Path(sc.source)] + [sc.path_of(r) for r in rels if r]
    if Path(sc.scene).suffix in (".yaml", ".yml"):  # (load_scenario resolved it)
        out.append(Path(sc.scene))
    return out


def _suite_name(path: Path) -> str:
    """The JUnit suite of a scenario file that may not load: its ``scenario.name`` if that
    much reads (the name the suite has when it runs), else the file's stem."""
    from i2snake.config.schema import load_yaml
    from i2snake.errors import I2SnakeError

    try:
        name = load_yaml(path)["scenario"]["name"]
    except (I2SnakeError, OSError, KeyError, TypeError):
        return path.stem
    return name if isinstance(name, str) and name else path.stem


def _print_summary(summary, verdict=None, *, robot: bool = False, emulated: bool = False) -> None:
    from rich.console import Console
    from rich.table import Table
    from rich.text import Text

    from i2snake.runtime.session import BOUND_SIGNS

    s = summary
    t = Table(
        title=f"{s.duration_s:.2f} s on the robot"
        if robot
        else f"{s.duration_s:.2f} s on the emulated platform (real drivers) in "
        f"{s.wall_seconds:.2f} s"
        if emulated
        else f"{s.duration_s:.2f} s simulated in {s.wall_seconds:.2f} s "
        f"(×{s.duration_s / max(s.wall_seconds, 1e-9):.1f} real time)"
    )
    t.add_column("measure")
    t.add_column("value", justify="right")

    unmeasured = s.not_measured()

    def shown(x: float, scale: float, fmt: str, unit: str, key: str = "") -> str:
        if key in unmeasured:  # the modes it is measured in never ran: not a 0
            return f"not measured ({unmeasured[key]})"
        # NaN: a measure the run could not take (no observer, a reading that was not a number)
        return "not measured" if math.isnan(x) else format(x * scale, fmt) + unit

    if "tip_tracking_error_max_m" in unmeasured:
        tip = shown(0.0, 1.0, "", "", "tip_tracking_error_max_m")
    else:
        tip = (
            f"{shown(s.tip_tracking_error_max_m, 1e3, '.3f', '')} / "
            f"{shown(s.tip_tracking_error_mean_m, 1e3, '.3f', ' mm')}"
        )
    t.add_row("tip tracking error max / mean", tip)
    t.add_row("RCM error max", shown(s.rcm_error_max_m, 1e3, ".3f", " mm", "rcm_error_max_m"))
    contact = shown(s.contact_force_max_n, 1.0, ".3f", " N")
    if math.isnan(s.contact_force_max_n):  # (the README's "not measured (why)")
        why = "nothing senses contact here" if robot or emulated else "a reading was not a number"
        contact = f"not measured ({why})"
    t.add_row("contact force max", contact)
    t.add_row(
        "end-effector drift in null space",
        shown(s.ee_drift_nullspace_max_m, 1e6, ".2f", " µm", "ee_drift_nullspace_max_m"),
    )
    t.add_row("elbow travel", shown(s.elbow_travel_m, 1e3, ".1f", " mm"))
    t.add_row("tip bend max", shown(math.degrees(s.tip_bend_max_rad), 1.0, ".1f", "°"))
    t.add_row(
        "limit violations / holds / deadline misses",
        f"{s.limit_violations} / {s.holds} / {s.deadline_misses}",
    )
    t.add_row("modes", ", ".join(f"{k} {v:.2f} s" for k, v in s.contract()["mode_seconds"].items()))
    if s.fault:
        t.add_row(Text("ended early", style="bold red"), s.fault)
    Console(markup=False).print(t)  # "[rad]" is a unit, not rich markup
    if verdict is not None:
        v = Table(title="criteria: " + ("PASS" if verdict.passed else "FAIL"))
        for col in ("criterion", "measured", "limit", "result"):
            v.add_column(col)
        for (name, ok, measured, limit), bound in zip(verdict.checks, verdict.bounds, strict=True):
            shown_m = "—" if math.isnan(measured) else f"{measured:.6g}"
            v.add_row(name, shown_m, f"{BOUND_SIGNS[bound]} {limit:.6g}", "pass" if ok else "FAIL")
        Console(markup=False).print(v)


_XML_INVALID = "".join(chr(c) for c in range(32) if chr(c) not in "\t\n\r")


def _x(text: str) -> str:
    """``text`` without the control characters XML 1.0 cannot hold (one in a scenario's
    name or an error made the whole report unreadable)."""
    return str(text).translate({ord(c): None for c in _XML_INVALID})


def _properties(file: Path | None) -> str:
    """A suite's ``<properties>`` in a run of several: the scenario file, which tells apart
    two scenarios of the same name (JUnit's own place for it; none with one scenario)."""
    if file is None:
        return ""
    return f'  <properties><property name="file" value={quoteattr(_x(str(file)))}/></properties>\n'


def _junit_suite(name: str, verdict, summary, file: Path | None = None) -> str:
    """The verdict as a JUnit test suite: a test case per criterion, named by the criterion
    alone (a measure not taken fails with the reason in its message, under the same name)."""
    from i2snake.runtime.session import BOUND_SIGNS

    cases = []
    for (crit, ok, measured, limit), bound, key in zip(
        verdict.checks, verdict.bounds, verdict.criteria, strict=True
    ):
        why = f"{crit} = {measured:.6g}, wanted {BOUND_SIGNS[bound]} {limit:.6g}"
        body = "" if ok else f"<failure message={quoteattr(_x(why))}/>"
        cases.append(
            f"  <testcase classname={quoteattr(_x(name))} name={quoteattr(_x(key))} "
            f'time="0">{body}</testcase>'
        )
    failures = sum(1 for _, ok, _, _ in verdict.checks if not ok)
    return (
        f'<testsuite name={quoteattr(_x(name))} tests="{len(cases)}" failures="{failures}" '
        f'errors="0" time="{summary.wall_seconds:.3f}">\n'
        + _properties(file)
        + "\n".join(cases)
        + "\n"
        f"  <system-out>{escape(json_text(summary.contract()))}</system-out>\n</testsuite>\n"
    )


def _junit_error_suite(name: str, message: str, file: Path | None = None) -> str:
    """The JUnit suite of a scenario that could not run (a bad file or value): one test case
    in error, not a failure — CI tells a broken scenario from a failing one."""
    return (
        f'<testsuite name={quoteattr(_x(name))} tests="1" failures="0" errors="1" time="0">\n'
        + _properties(file)
        + f'  <testcase classname={quoteattr(_x(name))} name="scenario" time="0">'
        f"<error message={quoteattr(_x(message))}/></testcase>\n</testsuite>\n"
    )


def _write_junit(path: Path, suites: list[str], several: bool = False) -> None:
    """One scenario's suite is the report's root (as it always was); the suites of a run of
    ``several`` go in a ``<testsuites>`` root, however many have ended."""
    path.parent.mkdir(parents=True, exist_ok=True)  # reports/junit.xml: as pytest makes it
    body = "<testsuites>\n" + "".join(suites) + "</testsuites>\n" if several else suites[0]
    # a new file moved into place: a stop while it is written leaves the last report whole
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        tmp.write_text('<?xml version="1.0" encoding="UTF-8"?>\n' + body, encoding="utf-8")
        os.replace(tmp, path)
    except OSError:
        tmp.unlink(missing_ok=True)  # (no stray half-report beside the one that failed)
        raise


def _is_report(path: Path) -> bool:
    """Whether ``path`` holds a JUnit report this command could have written (or nothing)."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(64).lstrip()
    except OSError:
        return True  # (check_writable says what is wrong with it)
    return not head or head.startswith((b"<?xml", b"<testsuite"))


def _try_write_junit(junit: Path, suites: list[str], said: str | None) -> str | None:
    """Rewrite a run of several's report; a report that cannot be written is said once on
    stderr and the run goes on (tried again after the next scenario). Returns the error, or
    None once written."""
    try:
        _write_junit(junit, suites, several=True)
    except OSError as exc:
        text = _error_text(exc)
        if said is None:
            click.echo(
                f"Error: --junit {junit}: cannot write the report ({text}); the scenarios go on",
                err=True,
            )
        return text
    return None


def _error_text(exc: BaseException) -> str:
    """An error as the command's one line says it (:func:`run_guarded`'s words)."""
    if isinstance(exc, click.ClickException):
        return exc.format_message()
    if isinstance(exc, OSError):
        return f"{exc.filename}: {exc.strerror or exc}" if exc.filename else str(exc)
    return str(exc)


def _record_options(f):
    """``--record FILE``, ``--overwrite``, ``--ft-samples`` (teleop and simulate)."""
    f = click.option(
        "--ft-samples",
        is_flag=True,
        help="With --record: every F/T sample the loop reads (/wrench_samples, 7-8 kHz, "
        "about 0.18 MB/s with a noisy sensor), not only the newest per 10 ms (/wrench).",
    )(f)
    f = click.option(
        "--overwrite", is_flag=True, help="Let --record replace a file already at that path."
    )(f)
    f = click.option(
        "--record",
        type=click.Path(dir_okay=False, path_type=Path),
        help="Record the run to an MCAP file, which Foxglove opens (a new file: an existing "
        "one is refused).",
    )(f)
    return f


def _backend_options(f):
    """``--backend sim|real``, ``--emulate``, ``--hardware FILE`` (teleop and simulate)."""
    f = click.option(
        "--hardware",
        type=click.Path(dir_okay=False, path_type=Path),
        help="Hardware YAML of --backend real: the robot's devices and addresses (required "
        "on the robot; with --emulate the shipped assets/config/hardware.yaml by default, "
        "its addresses replaced by the emulators').",
    )(f)
    f = click.option(
        "--emulate",
        is_flag=True,
        help="With --backend real: start an emulator of every device on this machine "
        "(virtual CAN bus, 127.0.0.1) and run the real drivers against them.",
    )(f)
    return f


def _check_backend_options(backend: str, emulate: bool, hardware: Path | None) -> None:
    """``--emulate`` and ``--hardware`` choose real drivers: without ``--backend real`` they
    would be ignored, and the run would be the simulator's without a word."""
    from i2snake.errors import I2SnakeError

    if backend != "real" and (emulate or hardware is not None):
        given = "--emulate" if emulate else "--hardware"
        raise I2SnakeError(f"{given} goes with --backend real (this run is --backend {backend})")


def _real_runner(emulate: bool, hardware: Path | None):
    """The scenario runner of ``--backend real``: the emulated platform, or a one-line error."""
    from i2snake.errors import I2SnakeError

    if not emulate:
        raise I2SnakeError(
            "a scenario scripts the hand, which a robot does not take: run the robot with "
            "`i2snake teleop --backend real --hardware FILE`, or add --emulate to run the "
            "scenario through the real drivers against emulated devices"
        )
    from i2snake.config.hardware import load_hardware
    from i2snake.runtime.emulated_session import run_scenario_emulated

    hw = load_hardware(hardware)
    return lambda sc, **kw: run_scenario_emulated(sc, hardware=hw, **kw)


def _run_one(sc_file: Path, runner, junit, record, overwrite, ft_samples):
    """Load and run one scenario file: ``(scenario, summary, verdict)``; a file or value that
    cannot run raises its one-line error."""
    from i2snake.teleop.config import load_scenario

    sc = load_scenario(sc_file)
    inputs = _scenario_inputs(sc)
    if junit is not None and any(_same_file(junit, p) for p in inputs):
        raise click.ClickException(f"--junit {junit}: that is one of this run's inputs")
    check_recording(record, overwrite, *inputs, ft_samples=ft_samples)
    sc = _with_ft_samples(sc, ft_samples)
    prog, cb = _progress(sc.duration, sc.name)
    rec = {"record": record, "overwrite_record": overwrite}
    if prog is not None:
        with prog:
            summary, verdict = runner(sc, progress=cb, **rec)
    else:
        summary, verdict = runner(sc, **rec)
    return sc, summary, verdict


def _inputs_of(sc_file: Path) -> list[Path]:
    """The files a scenario file's run reads (:func:`_scenario_inputs`), or the file alone if
    it does not load."""
    from i2snake.errors import I2SnakeError
    from i2snake.teleop.config import load_scenario

    try:
        return _scenario_inputs(load_scenario(sc_file))
    except (I2SnakeError, OSError):
        pass
    # it does not load (a typo in a key): the files its text names are still inputs
    from i2snake.config.schema import load_yaml

    out = [sc_file]
    try:
        raw = load_yaml(sc_file)
    except (I2SnakeError, OSError):
        return out
    body = raw.get("scenario") if isinstance(raw, dict) else None
    if isinstance(body, dict):
        for key in ("master", "wrench", "calibration", "scene"):
            v = body.get(key)
            if isinstance(v, str) and v and (key != "scene" or Path(v).suffix in (".yaml", ".yml")):
                out.append(Path(v) if Path(v).is_absolute() else Path(sc_file).parent / v)
    return out


def _scenario_doc(sc, summary, verdict) -> dict:
    return {
        "scenario": sc.name,
        "passed": verdict.passed,
        "summary": summary.contract(),
        "criteria": verdict.rows(),
    }


@click.command()
@click.argument("scenario_paths", metavar="NAME|FILE.yaml...", nargs=-1, required=True)
@click.option("--json", "as_json", is_flag=True, help="Print the summary and the verdict as JSON.")
@click.option(
    "--junit",
    type=click.Path(dir_okay=False, path_type=Path),
    help="Write JUnit XML (one test case per criterion; with several scenarios a test suite "
    "each, written as each one ends).",
)
@_record_options
@click.option(
    "--backend",
    type=click.Choice(["sim", "real"]),
    default="sim",
    show_default=True,
    help="sim: the simulator; real: the hardware drivers (with --emulate: on emulated devices).",
)
@_backend_options
@run_guarded
def simulate(
    scenario_paths: tuple[str, ...],
    as_json: bool,
    junit: Path | None,
    record: Path | None,
    overwrite: bool,
    ft_samples: bool,
    backend: str,
    emulate: bool,
    hardware: Path | None,
) -> None:
    """Run scenarios headless and check their pass criteria; exit 1 if one fails.

    A scenario that cannot run (a bad file, key or value) exits 1 too, with its one-line
    error; with --junit its report then holds one test case in error (not a failure), so a
    CI tells a broken scenario from a failing one.  Each criterion's test case is named by
    the criterion alone, in every run (JSON: "criterion").

    Given more than one, the scenarios run one after the other, each to its end even when
    one before it failed or could not run; a table of their verdicts ends the run (JSON:
    {"passed", "scenarios": [...]}, a scenario that could not run with its "error"; JUnit: a
    <testsuites> root, a suite each), and the exit code is 1 if any did not pass. With one
    (a glob that matched one file too) the output is one scenario's. --record takes one
    scenario. A --junit file that is not a JUnit report is never replaced.

    A scenario (scenarios/*.yaml) is a scene, a master script, a handle-wrench script, where
    the platform starts, and the criteria: tip tracking error, RCM error, contact force, no
    limit violation, reaching a target. The shipped ones (by name): demo, global_positioning,
    insertion_oesophagus, insertion_calibrated, insertion_uncalibrated, lookback_free,
    nullspace_elbow, instrument_grasp (the master drives an instrument).

    An argument with a / or a .yaml/.yml suffix is a file, relative to the working folder. A
    bare NAME is the shipped scenario of that name; if none is shipped, NAME.yaml in the
    working folder. A shipped name wins over a file of the same name there: give NAME.yaml
    to run the file.

    \b
    Examples:
      i2snake simulate scenarios/insertion_oesophagus.yaml
      i2snake simulate nullspace_elbow --junit report.xml
      i2snake simulate my_test            # ./my_test.yaml (no shipped my_test)
      i2snake simulate demo nullspace_elbow lookback_free --junit reports/sim.xml
      i2snake simulate lookback_free --backend real --emulate
    """
    from i2snake.errors import I2SnakeError
    from i2snake.runtime.session import run_scenario

    _check_backend_options(backend, emulate, hardware)
    runner = _real_runner(emulate, hardware) if backend == "real" else run_scenario
    n = len(scenario_paths)
    if n > 1 and record is not None:
        raise click.UsageError(
            f"--record takes one scenario, and {n} are given: record each on its own"
        )
    if n > 1 and (ft_samples or overwrite):
        given = "--ft-samples" if ft_samples else "--overwrite"
        raise click.UsageError(
            f"{given} goes with --record, which takes one scenario, and {n} are given"
        )
    files = []
    for arg in scenario_paths:
        try:
            files.append(_resolve_scenario(arg))
        except I2SnakeError:
            files.append(Path(arg))  # (load_scenario says why, when it runs)
    if junit is not None:
        if any(_same_file(junit, f) for f in files):
            raise click.ClickException(f"--junit {junit}: that is one of this run's inputs")
        if record is not None and Path(junit).resolve() == Path(record).resolve():
            raise click.ClickException(f"--junit {junit}: that is the --record file")
        if any(_same_file(junit, p) for f in files for p in _inputs_of(f)):
            # (refused at once: a report written after the first scenario would overwrite it)
            raise click.ClickException(f"--junit {junit}: that is one of this run's inputs")
        if Path(junit).is_file() and not _is_report(Path(junit)):
            raise click.ClickException(
                f"--junit {junit}: a file that is not a JUnit report is there, and is not "
                "replaced (remove it, or name another)"
            )
        check_writable(junit, "--junit")  # now, not after the run
    errors = (I2SnakeError, click.ClickException, OSError)
    if len(files) == 1:
        sc_file = files[0]
        try:
            sc, summary, verdict = _run_one(sc_file, runner, junit, record, overwrite, ft_samples)
        except errors as exc:
            if junit is not None and not any(_same_file(junit, p) for p in _inputs_of(sc_file)):
                _write_junit(junit, [_junit_error_suite(_suite_name(sc_file), _error_text(exc))])
            raise
        if as_json:
            echo_json(_scenario_doc(sc, summary, verdict))
        else:
            _print_summary(summary, verdict, emulated=backend == "real")
        if junit is not None:  # after the summary: a report that cannot be written loses nothing
            _write_junit(junit, [_junit_suite(sc.name, verdict, summary)])
        if not verdict.passed:
            sys.exit(1)
        return

    suites: list[str] = []
    docs: list[dict] = []
    report_error: str | None = None
    for k, sc_file in enumerate(files, start=1):
        name = _suite_name(sc_file)
        if not as_json:
            click.echo(f"[{k}/{len(files)}] {name} ({sc_file})")
        try:
            sc, summary, verdict = _run_one(sc_file, runner, junit, None, False, False)
        except Exception as exc:  # one scenario's end is not the run's
            if isinstance(exc, errors):
                text = _error_text(exc)
            else:  # a bug of ours: its traceback for the report, and the others still run
                import traceback

                traceback.print_exc(file=sys.stderr)
                text = f"internal error: {type(exc).__name__}: {exc}"
            click.echo(f"Error: {name}: {text}", err=True)
            suites.append(_junit_error_suite(name, text, sc_file))
            docs.append({"scenario": name, "file": str(sc_file), "passed": False, "error": text})
        else:
            if not as_json:
                _print_summary(summary, verdict, emulated=backend == "real")
            suites.append(_junit_suite(sc.name, verdict, summary, sc_file))
            docs.append({**_scenario_doc(sc, summary, verdict), "file": str(sc_file)})
        if junit is not None:  # each scenario's report as it ends: a Ctrl-C keeps the others
            report_error = _try_write_junit(junit, suites, report_error)
    passed = all(d["passed"] for d in docs) and report_error is None
    if as_json:
        echo_json({"passed": passed, "scenarios": docs})
    else:
        _print_verdicts(docs)
    if report_error is not None:
        raise click.ClickException(
            f"--junit {junit}: the report could not be written: {report_error}"
        )
    if not passed:
        sys.exit(1)


def _print_verdicts(docs: list[dict]) -> None:
    """The table that ends a run of several scenarios: each one's verdict, and what failed."""
    from rich.console import Console
    from rich.table import Table

    n_pass = sum(1 for d in docs if d["passed"])
    t = Table(title=f"{n_pass} of {len(docs)} scenarios passed")
    for col in ("scenario", "result", "failed criteria / error"):
        t.add_column(col)
    for d in docs:
        if "error" in d:
            t.add_row(d["scenario"], "ERROR", d["error"])
            continue
        failed = ", ".join(r["criterion"] for r in d["criteria"] if not r["passed"])
        t.add_row(d["scenario"], "pass" if d["passed"] else "FAIL", failed)
    Console(markup=False).print(t)


@click.command()
@click.option("--scene", default="ent", show_default=True, help="Scene name or YAML file.")
@click.option(
    "--gui/--headless", default=None, help="Open the PyBullet GUI (default: if there is a display)."
)
@click.option(
    "--master",
    "master_spec",
    default=None,
    metavar="keyboard|igtl://HOST:PORT|replay:FILE",
    help="The master device (default: keyboard in the GUI, the shipped demo script headless); "
    "replay:FILE plays a master CSV (t,x,y,z,qx,qy,qz,qw,grip,pedal), igtl:// streams a PLUS "
    "Server's EM master with the teleoperation pedal held (no pedal device).",
)
@click.option(
    "--wrench",
    type=click.Path(dir_okay=False, path_type=Path),
    help="Handle-wrench CSV t,fx,fy,fz,tx,ty,tz (headless).",
)
@click.option(
    "--backend",
    type=click.Choice(["sim", "real"]),
    default="sim",
    show_default=True,
    help="sim: the simulator; real: the robot at the addresses of --hardware FILE (with "
    "--emulate: the real drivers on emulated devices, headless, on the demo scripts).",
)
@_backend_options
@_record_options
@click.option(
    "--duration",
    type=FiniteFloatRange(min=0.001),
    help="Seconds to run; in simulation at least one master period, 0.01 s at 100 Hz "
    "(default: the demo scenario's 7.8 s, a replayed script's length + 0.5 s; on the robot: "
    "until Ctrl-C).",
)
@click.option(
    "--calibration",
    type=click.Path(dir_okay=False, path_type=Path),
    help="Calibration YAML: its master registration maps the tracker to the monitor (EM "
    "master, replayed tracker poses), its tendon section compensates the snake motors, its "
    "payload section is the weight taken out of the F/T readings.",
)
@click.option(
    "--target",
    type=click.Choice(["snake", "instrument_left", "instrument_right"]),
    default="snake",
    show_default=True,
    help="What the master drives in teleoperation: the snake's tip, or an instrument's (its "
    "tip position and pointing axis; the grip opens its grasper). On the robot an "
    "instrument's EPOS2 drives are opened too. In the GUI the T key switches it instead.",
)
@click.option("--json", "as_json", is_flag=True, help="Print the run's summary as JSON at the end.")
@run_guarded
def teleop(
    scene: str,
    gui: bool | None,
    master_spec: str | None,
    wrench: Path | None,
    backend: str,
    emulate: bool,
    hardware: Path | None,
    record: Path | None,
    overwrite: bool,
    ft_samples: bool,
    duration: float | None,
    calibration: Path | None,
    target: str,
    as_json: bool,
) -> None:
    """Teleoperate the platform in the three pedal modes of the paper.

    \b
    Pedals (held): global positioning (hands-on admittance from the handle's wrench),
    teleoperation (master → snake tip through the dual-step IK with the RCM at the mouth, or on
    the snake's axis within 1 cm of it after a global positioning),
    collision prevention (handle force → iiwa elbow in the null space; the tip stays still).
    Releasing a pedal holds the platform and clutches the master.

    \b
    With a display this opens the GUI on the scene with the keyboard master; without one it
    runs the scene headless on the shipped demo master and wrench scripts and prints the
    summary.  Script formats (CSV with a header):
      master: t,x,y,z,qx,qy,qz,qw,grip,pedal   (metres; pedal none|global|teleop|nullspace)
      wrench: t,fx,fy,fz,tx,ty,tz              (N, N·m in the F/T sensor frame)

    \b
    On the robot (--backend real --hardware FILE): the EM master from PLUS Server, the foot
    switch, the handle's F/T sensor, the KUKA over FRI and the EPOS2 drives, all at the
    file's addresses. It starts where the robot stands, tares the F/T sensor first (hands
    off the handle for 0.5 s: a touched handle is refused), and runs until --duration or
    Ctrl-C or SIGTERM (hold, then drives disabled and the FRI session left; a second signal
    is ignored until that is done and the recording closed). Tested against emulators
    on this machine, not yet on a robot.
    """
    from i2snake.errors import I2SnakeError

    replayed = (
        Path(master_spec[len("replay:") :])
        if master_spec and master_spec.startswith("replay:")
        else None
    )
    _check_backend_options(backend, emulate, hardware)
    check_recording(record, overwrite, replayed, wrench, calibration, ft_samples=ft_samples)
    if backend == "real" and not emulate:
        summary = _robot(
            scene,
            gui,
            master_spec,
            wrench,
            hardware,
            record,
            overwrite,
            duration,
            calibration,
            ft_samples,
            target,
        )
        if as_json:
            echo_json(summary.contract())
        else:
            _print_summary(summary, robot=True)
        if summary.fault:  # a device fault or Ctrl-C/SIGTERM ended it early
            sys.exit(1)
        return
    runner = None
    if backend == "real":
        runner = _real_runner(emulate, hardware)
        if gui:
            raise I2SnakeError("--backend real --emulate runs headless (no --gui)")
        gui = False
    if gui is None:
        from i2snake.sim.world import display_available

        gui = bool(os.environ.get("DISPLAY")) and display_available() and sys.stdin.isatty()
    if master_spec is None:
        master_spec = "keyboard" if gui else "demo"
    if master_spec.startswith("igtl://"):
        if runner is not None:  # (it ran the simulator, saying "simulated")
            raise I2SnakeError(
                "--master igtl:// with --backend real --emulate: the emulated platform plays "
                "its own master (a script, streamed over OpenIGTLink); a live PLUS master "
                "drives the simulator (no --backend) or the robot (--backend real --hardware)"
            )
        summary = _igtl(
            scene, master_spec, record, overwrite, duration, calibration, ft_samples, target
        )
        if as_json:
            echo_json(summary.contract())
        else:
            _print_summary(summary)
        if summary.fault:  # a device fault or Ctrl-C/SIGTERM ended it early
            sys.exit(1)
        return
    if gui:
        if target != "snake":
            raise I2SnakeError(
                "--target is not used with --gui: there the T key switches what the master "
                "drives (snake, left instrument, right instrument)"
            )
        if calibration is not None:
            raise I2SnakeError(
                "--calibration is not used with --gui: the keyboard master moves in the "
                "monitor's axes already (no registration), and the GUI has no tendon "
                "compensation yet; use --headless or --master igtl://"
            )
        from i2snake.runtime.gui_session import run_gui

        summary = run_gui(
            scene,
            master_spec,
            wrench,
            record,
            duration,
            overwrite_record=overwrite,
            record_ft_samples=ft_samples,
        )
    else:
        summary = _headless(
            scene,
            master_spec,
            wrench,
            record,
            overwrite,
            duration,
            runner,
            calibration,
            ft_samples,
            target,
        )
    if as_json:
        echo_json(summary.contract())
    else:
        _print_summary(summary, emulated=runner is not None)
    if summary.fault:  # a device fault or Ctrl-C/SIGTERM ended it early
        sys.exit(1)


def _robot(
    scene: str,
    gui: bool | None,
    master_spec: str | None,
    wrench: Path | None,
    hardware: Path | None,
    record: Path | None,
    overwrite: bool,
    duration: float | None,
    calibration: Path | None,
    ft_samples: bool = False,
    target: str = "snake",
):
    """``--backend real`` without ``--emulate``: the robot at the addresses of ``hardware``."""
    from i2snake.errors import I2SnakeError
    from i2snake.runtime.robot_session import TARE_SECONDS, StoppedBySignal, run_on_robot

    if hardware is None:
        raise I2SnakeError(
            "--backend real drives the robot at the addresses of its hardware file: give it "
            "with --hardware FILE (the shipped assets/config/hardware.yaml holds example "
            "addresses); --emulate runs the real drivers on emulated devices instead"
        )
    for given, why in (
        (gui, "--gui: the robot runs headless (the KUKA pendant and the monitor are its view)"),
        (master_spec, "--master: the robot's master is the EM master of the hardware file"),
        (wrench, "--wrench: the robot's wrench is its handle's F/T sensor"),
    ):
        if given:
            raise I2SnakeError(f"{why}; leave the option out with --backend real")

    def announce() -> None:  # once the files are read: a refused file is not "connecting"
        click.echo(
            f"{hardware}: connecting; then the F/T sensor is tared for {TARE_SECONDS:g} s, keep "
            "hands off the handle. Ctrl-C holds the robot and stops.",
            err=True,
        )

    prog, cb = _progress(duration, "robot") if duration is not None else (None, None)
    kw = dict(
        record=record,
        overwrite_record=overwrite,
        calibration=calibration,
        record_ft_samples=ft_samples,
        before_connect=announce,
        target=target,
    )
    try:
        if prog is not None:
            with prog:
                return run_on_robot(scene, hardware, duration, progress=cb, **kw)
        return run_on_robot(scene, hardware, duration, **kw)
    except StoppedBySignal as exc:  # before the run's loop: it never commanded the robot
        raise I2SnakeError(
            f"{exc} before the run started: the devices opened so far were closed (drives "
            "disabled, FRI session left)"
        ) from None


def _igtl(
    scene: str,
    spec: str,
    record: Path | None,
    overwrite: bool,
    duration: float | None,
    calibration: Path | None = None,
    ft_samples: bool = False,
    target: str = "snake",
):
    """The EM master through OpenIGTLink (PLUS Server): teleop pedal held, paced to real time."""
    import dataclasses
    from urllib.parse import urlsplit

    from i2snake.drivers.igtl.master import IgtlMaster

    from i2snake.config.hardware import load_hardware
    from i2snake.errors import I2SnakeError
    from i2snake.runtime.session import run_live_master

    try:
        u = urlsplit(spec)
        port = u.port  # parsed on access: ValueError for "abc" or 99999
    except ValueError as exc:
        raise I2SnakeError(f"--master {spec!r}: expected igtl://HOST:PORT ({exc})") from None
    if not u.hostname or port is None:
        raise I2SnakeError(f"--master {spec!r}: expected igtl://HOST:PORT")
    cfg = dataclasses.replace(load_hardware().master, host=u.hostname, port=port)
    master = IgtlMaster("OpenIGTLink master", cfg, connect_timeout=2.0)  # one line if unreachable
    return run_live_master(
        scene,
        master,
        duration if duration is not None else 10.0,
        record=record,
        overwrite_record=overwrite,
        record_ft_samples=ft_samples,
        calibration=calibration,
        target=target,
    )


def _headless(
    scene: str,
    master_spec: str,
    wrench: Path | None,
    record: Path | None,
    overwrite: bool,
    duration: float | None,
    runner=None,
    calibration: Path | None = None,
    ft_samples: bool = False,
    target: str = "snake",
):
    import dataclasses

    from i2snake.errors import I2SnakeError
    from i2snake.runtime.session import run_scenario
    from i2snake.teleop.config import load_scenario

    if runner is not None:  # --backend real --emulate
        run_scenario = runner
        if calibration is not None:
            raise I2SnakeError("--calibration is not wired into --backend real --emulate yet")

    sc = load_scenario(scenarios_dir() / f"{DEMO_SCENARIO}.yaml")  # the shipped one, never ./
    if Path(scene).suffix in (".yaml", ".yml") and not Path(scene).exists():
        raise click.ClickException(f"--scene {scene}: file not found")  # (not the demo's)
    sc = dataclasses.replace(sc, scene=scene, target=target)
    if master_spec == "keyboard":
        raise I2SnakeError("the keyboard master needs the GUI (--gui); headless, use replay:FILE")
    if master_spec != "demo":
        if not master_spec.startswith("replay:"):
            raise I2SnakeError(
                f"--master {master_spec!r}: expected keyboard, igtl://HOST:PORT or replay:FILE"
            )
        if not master_spec[len("replay:") :]:
            raise I2SnakeError("--master replay:FILE needs the master CSV's path after 'replay:'")
        sc = dataclasses.replace(
            sc, master=str(Path(master_spec[len("replay:") :]).resolve()), wrench=""
        )
    if wrench is not None:
        sc = dataclasses.replace(sc, wrench=str(wrench.resolve()))
    from i2snake.teleop.scripts import MasterScript

    if duration is not None:
        dur = duration
    elif master_spec.startswith("replay:"):  # the script's length, and half a second after
        dur = MasterScript.load(sc.path_of(sc.master)).duration + 0.5
    else:  # the demo scenario's own (7.8 s; the script's length + 0.5 s had made it 8.2 s)
        dur = sc.duration
    most = {f.name: f for f in dataclasses.fields(sc)}["duration"].metadata["le"]
    if dur > most:  # a scenario's own bound (replace() does not check it)
        raise I2SnakeError(f"--duration {dur:g}: at most {most:g} s in simulation")
    why = sc.duration_problem(dur)
    if why is not None:  # a scenario's own bound too: --duration 0.001 ran one tick and passed
        raise I2SnakeError(f"--duration: {why}")
    # the run's duration and calibration go into the scenario itself: the recording's metadata
    # is the scenario, and `i2snake replay` re-runs exactly that
    sc = dataclasses.replace(sc, duration=dur)
    sc = _with_ft_samples(sc, ft_samples)
    if calibration is not None:
        sc = dataclasses.replace(sc, calibration=str(calibration.resolve()))
    extra = {"record": record, "overwrite_record": overwrite}
    if calibration is not None:
        extra["calibration"] = calibration
    prog, cb = _progress(dur, "teleop")
    if prog is not None:
        with prog:
            summary, _ = run_scenario(sc, progress=cb, duration=dur, **extra)
    else:
        summary, _ = run_scenario(sc, duration=dur, **extra)
    return summary


@click.command()
@click.argument("recording", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--json", "as_json", is_flag=True, help="Print the comparison as JSON.")
@run_guarded
def replay(recording: Path, as_json: bool) -> None:
    """Re-run a recording in simulation and report how far the new run is from it.

    The recording carries its scenario, scripts, scene, platform and calibration; the re-run
    uses those copies, not the files as they are now: a note says when the scene, the platform
    or a script has changed on disk since, or a script is gone.  With the same seed and
    inputs, a deterministic simulator reproduces the run (deviation 0).
    Recordings from a live master or the GUI have no script to re-run: plot them.
    """
    from i2snake.runtime.replay import replay_recording

    report = replay_recording(recording)
    if as_json:
        echo_json(report)
        return
    click.echo(
        f"{report['recording']}: {report['samples']} tip samples compared; "
        f"largest deviation {report['tip_deviation_max_m'] * 1e3:.6f} mm, "
        f"mean {report['tip_deviation_mean_m'] * 1e3:.6f} mm"
        + (" (recording was cut off; compared what it holds)" if report["truncated"] else "")
        + _lost_stretches(report)
    )
    if "note" in report:
        click.echo(f"note: {report['note']}")


def _lost_stretches(report: dict) -> str:
    """What the replay left out where the recording lost data ("" if it lost none)."""
    n = len(report["losses"])
    if not n:
        return ""
    what = "1 stretch" if n == 1 else f"{n} stretches"
    if report["samples_lost"]:  # ('0 in the stretches it lost are not' read as a riddle)
        return f" ({report['samples_lost']} re-run samples in the {what} it lost are not compared)"
    return f" (it lost {what}, with no re-run sample in them)"


@click.command()
@click.argument("recording", type=click.Path(dir_okay=False, path_type=Path))
@click.option(
    "--out",
    "out_dir",
    required=True,
    type=click.Path(file_okay=False, path_type=Path),
    help="Directory for the PNG files.",
)
@click.option(
    "--no-timelapse",
    is_flag=True,
    help="Skip the time-lapse pictures (they render the platform: 1–2 s per recording).",
)
@click.option(
    "--instants",
    type=click.IntRange(2, 20),
    default=6,
    show_default=True,
    help="Poses laid over one another in each time-lapse picture.",
)
@run_guarded
def plot(recording: Path, out_dir: Path, no_timelapse: bool, instants: int) -> None:
    """PNG plots of a recording: master vs tip, RCM error, forces, modes over time.

    A run that held a hands-on pedal also gets the paper's Fig. 8 as the run did it, each
    episode from the moment the pedal went down: global.png (Fig. 8a: the handle's force and
    speed, beside the speed the admittance alone gives that force) for global positioning,
    nullspace.png (Fig. 8b-d: the measured iiwa joints, the tip's drift, the elbow's travel)
    for the null-space mode.

    Each pedal episode is also drawn as the paper's time-lapse photographs are, the platform
    at a few instants laid over one another (earlier ones fainter; parts hidden in the
    phantom show through): timelapse_teleop.png (Fig. 5, beside the master-slave position
    pairs), timelapse_global.png (Fig. 7: the tip from S to G), timelapse_nullspace.png
    (Figs. 8e-f: the elbow's path while the tip stays).  A simulated run is drawn from the
    simulator's true joints; a run on the robot from the measured iiwa joints and the
    commanded snake.

    \b
    Examples:
      i2snake simulate nullspace_elbow --record ns.mcap
      i2snake plot ns.mcap --out plots
      i2snake plot ns.mcap --out plots --no-timelapse
    """
    from i2snake.recording.mcap_log import RecordingError, read_recording
    from i2snake.recording.plots import plot_recording
    from i2snake.recording.timelapse import write_timelapse_figures

    rec = read_recording(recording)  # once: a damaged file's warning is said once
    for p in plot_recording(rec, out_dir):
        click.echo(str(p))
    if no_timelapse:
        return
    try:
        files = write_timelapse_figures(rec, out_dir, instants)
    except RecordingError as exc:  # the plots above are written: say why these are not
        click.echo(f"warning: no time-lapse pictures: {exc}", err=True)
        return
    for p in files:
        click.echo(str(p))
