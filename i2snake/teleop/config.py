"""Teleoperation settings and headless scenarios (``scenarios/*.yaml``), typed and validated.

A scenario is a scene, the scripts that stand in for the surgeon (master CSV, handle-wrench
CSV), where the platform starts, how long it runs, and the pass criteria that
``i2snake simulate`` checks.  Script paths are relative to the scenario file.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from i2snake.config.schema import load_file, param
from i2snake.errors import ConfigError


@dataclass(frozen=True, kw_only=True)
class Rates:
    """Loop rates of the paper [Hz]; each period must be a whole number of physics ticks."""

    arm: float = param(
        1000.0,
        unit="Hz",
        gt=0.0,
        doc="iiwa link (FRI), the paper's, for the record: the loop ticks at its clock's rate, "
        "the scene's physics.rate in simulation, 1 / arm.send_period on the robot",
    )
    ik: float = param(
        1000.0,
        unit="Hz",
        gt=0.0,
        doc="dual-step IK iterations run (a whole number per tick); the paper's '> 1 kHz' is "
        "what it can compute (`i2snake bench rates`: dual_step_ik_hz)",
    )
    master: float = param(100.0, unit="Hz", gt=0.0)
    snake: float = param(100.0, unit="Hz", gt=0.0, doc="snake and instrument motors")
    ft: float = param(
        8000.0,
        unit="Hz",
        gt=0.0,
        doc="the F/T sample rate a block is sized for (paper: 8 kHz): in the hands-on modes each "
        "tick takes every sample since the last (8 per 1 ms tick), held over the admittance "
        "steps from its own time, and a block is bounded at 0.1 s of samples at this rate.  The "
        "samples come at the sensor's own rate: the scene's devices.force_sensor.rate, the "
        "hardware file's netft.rdt_rate or daq.rate",
    )
    admittance_dt: float = param(50e-6, unit="s", gt=0.0, doc="admittance integration step")


@dataclass(frozen=True, kw_only=True)
class Safety:
    """Limits that make the runtime hold still (and log an event) rather than move — but
    ``contact_force_max``, which only warns (the arm's own collision detection stops it)."""

    master_max_age: float = param(0.05, unit="s", gt=0.0, doc="older master data → hold")
    tip_speed_max: float = param(0.05, unit="m/s", gt=0.0, doc="largest commanded tip speed")
    rcm_error_max: float = param(0.002, unit="m", gt=0.0, doc="shaft farther from the RCM → hold")
    rcm_shift_max: float = param(
        0.01,
        unit="m",
        ge=0.0,
        doc="teleoperation pivots on the snake's axis if it passes this close to the scene's "
        "RCM (the mouth); farther, it does not start",
    )
    tip_error_max: float = param(
        0.002, unit="m", gt=0.0, doc="IK tip farther from its command (out of reach) → hold"
    )
    master_speed_max: float = param(
        1.5, unit="m/s", gt=0.0, doc="a faster master step is a tracker glitch → clutch out"
    )
    master_angular_speed_max: float = param(
        20.0,
        unit="rad/s",
        gt=0.0,
        doc="a master turning faster between two samples is a tracker glitch → clutch out "
        "(a hand's wrist turns at a few rad/s)",
    )
    contact_force_max: float = param(
        5.0,
        unit="N",
        gt=0.0,
        doc="an event warns above this contact force (simulator only: a scenario's "
        "criteria.contact_force_max fails the run)",
    )
    ft_force_range: tuple[float, float, float] = param(
        (80.0, 80.0, 240.0),
        unit="N",
        gt=0.0,
        doc="F/T sensing range (ATI Mini40 SI-80-4): a reading at or beyond it is saturated",
    )
    ft_torque_range: tuple[float, float, float] = param((4.0, 4.0, 4.0), unit="N·m", gt=0.0)
    arm_tracking_max: float = param(
        0.03,
        unit="rad",
        gt=0.0,
        doc="a measured arm joint this far from its command (blocked, or its controller not "
        "following) → hold, and the run goes on from where the arm stands",
    )


@dataclass(frozen=True, kw_only=True)
class TeleopSettings:
    """The master mapping and the mode gains."""

    scale: float = param(0.3, gt=0.0, le=10.0, doc="target translation per hand translation")
    rotation_scale: float = param(1.0, gt=0.0, le=10.0)
    R_monitor_tracker: tuple[tuple[float, float, float], ...] = param(
        ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)),
        doc="tracker axes in the monitor frame (from i2snake calibrate master)",
    )
    nullspace_gain: float = param(
        0.05,
        unit="rad/(s·N)",
        gt=0.0,
        doc="k of Eq. 16 (the paper gives none; 4 N at the handle turns joint 3 at about 0.2 rad/s; "
        "the nullspace_elbow scenario and bench nullspace take 0.3 for Fig. 8's travel)",
    )
    nullspace_deadband: float = param(
        0.1,
        unit="N",
        ge=0.0,
        le=5.0,
        doc="collision prevention: a handle force this small moves nothing, a larger one acts "
        "this much less (as the admittance's f_c: neither pedal moves the arm under 0.1 N). "
        "Eq. 16 has none (0): the 0.05 N an F/T bias drifts by then turned joint 3 0.043 rad "
        "in 5 s, hands off",
    )
    snake_lead: float = param(
        1.0,
        ge=0.0,
        le=1.0,
        doc="snake set-point sent this many 100 Hz cycles ahead (velocity feed-forward over "
        "the zero-order hold of the drives; 0: the IK's current solution)",
    )
    record_ft_samples: bool = param(
        False,
        doc="record every F/T sample the loop reads (/wrench_samples, one message per master "
        "period), not only the newest per period (/wrench): about 0.18 MB/s at 8 kHz with 0.03 N of noise",
    )
    rates: Rates = field(default_factory=Rates)
    safety: Safety = field(default_factory=Safety)

    def _problems(self) -> list[tuple[str, str]]:
        R = np.asarray(self.R_monitor_tracker, dtype=float)
        if R.shape != (3, 3) or np.abs(R.T @ R - np.eye(3)).max() > 1e-6 or np.linalg.det(R) < 0:
            return [("R_monitor_tracker", "expected a 3×3 rotation matrix")]
        return []


@dataclass(frozen=True, kw_only=True)
class MasterNoise:
    """The EM tracker's noise on the scripted master: zero-mean and Gaussian, drawn anew for
    each master sample (at ``teleop.rates.master``) from the scenario's seed and the sample's
    index, so that a run and its replay see the same noise."""

    position: float = param(
        0.0,
        unit="m",
        ge=0.0,
        le=0.01,
        doc="σ on each tracker axis (paper: the trakSTAR's precision is 1.4 mm)",
    )
    rotation: float = param(
        0.0, unit="rad", ge=0.0, le=0.1, doc="σ of each component of a rotation vector"
    )

    @property
    def any(self) -> bool:
        return self.position > 0.0 or self.rotation > 0.0


@dataclass(frozen=True, kw_only=True)
class Start:
    """Where the platform starts: the snake base on the insertion axis, the snake's shape."""

    insertion: float = param(-0.03, unit="m", doc="snake base along the RCM normal (− = outside)")
    snake: tuple[float, ...] = param((0.0,) * 7, unit="rad")

    def _problems(self) -> list[tuple[str, str]]:
        if len(self.snake) != 7:
            return [("snake", f"expected 7 snake coordinates, got {len(self.snake)}")]
        return []


@dataclass(frozen=True, kw_only=True)
class ReachTarget:
    """Pass if the snake tip comes within ``tolerance`` of a phantom target marker."""

    name: str
    tolerance: float = param(0.005, unit="m", gt=0.0)


@dataclass(frozen=True, kw_only=True)
class Criteria:
    """Pass criteria; a criterion left out is not checked — but ``no_limit_violations``,
    which is on unless set to false (the README's table says what each one measures)."""

    tip_tracking_error_max: float | None = param(None, unit="m", gt=0.0)
    rcm_error_max: float | None = param(None, unit="m", gt=0.0)
    contact_force_max: float | None = param(None, unit="N", gt=0.0)
    ee_drift_nullspace_max: float | None = param(None, unit="m", gt=0.0)
    elbow_travel_min: float | None = param(None, unit="m", gt=0.0)
    tip_bend_min: float | None = param(None, unit="rad", gt=0.0, doc="e.g. π/2 for a look back")
    arm_travel_min: float | None = param(None, unit="m", gt=0.0, doc="global positioning moved")
    no_limit_violations: bool = True
    reach_target: ReachTarget | None = None


@dataclass(frozen=True, kw_only=True)
class Scenario:
    """A headless run with pass criteria."""

    name: str
    description: str = ""
    scene: str = param("ent", doc="scene name, or a scene YAML relative to the scenario file")
    master: str = param(doc="master CSV, relative to the scenario file")
    wrench: str = param("", doc="handle-wrench CSV (empty: no force on the handle)")
    duration: float = param(
        unit="s", gt=0.0, le=3600.0, doc="at least one master period (min_duration)"
    )
    seed: int = param(0, ge=0)
    target: Literal["snake", "instrument_left", "instrument_right"] = param(
        "snake", doc="what the master drives in teleoperation"
    )
    ideal_transmission: bool = param(False, doc="no backlash, elongation or compliance")
    phantom: bool = param(True, doc="false: free space (no anatomy)")
    calibration: str = param(
        "", doc="calibration YAML (i2snake calibrate), relative to the scenario file; empty: none"
    )
    start: Start = field(default_factory=Start)
    master_noise: MasterNoise = field(default_factory=MasterNoise)
    teleop: TeleopSettings = field(default_factory=TeleopSettings)
    criteria: Criteria = field(default_factory=Criteria)
    source: str = field(default="", metadata={"internal": True})

    @property
    def min_duration(self) -> float:
        """The shortest run [s]: one master period.  The master script is read once per
        period and the snake commanded once per snake period (as often); a shorter run read
        the master once or not at all (0 ticks) and passed every criterion."""
        return 1.0 / self.teleop.rates.master

    def duration_problem(self, duration: float) -> str | None:
        """Why ``duration`` [s] is too short for this scenario, or None."""
        if duration < self.min_duration * (1 - 1e-9):
            return (
                f"expected at least one master period ({self.min_duration:g} s at "
                f"teleop.rates.master = {self.teleop.rates.master:g} Hz), got {duration:g} s"
            )
        return None

    def _problems(self) -> list[tuple[str, str]]:
        if not self.name.strip():  # a report's suite, a recording's label: named by it
            return [("name", "expected a name, got an empty one")]
        why = self.duration_problem(self.duration)
        return [("duration", why)] if why else []

    def path_of(self, rel: str) -> Path:
        """A script path, resolved against the scenario file's folder."""
        p = Path(rel)
        return p if p.is_absolute() else Path(self.source).parent / p


def scenario_path(name_or_path: str | Path) -> Path:
    """The scenario file a name or path means (the rule ``i2snake simulate`` states): an
    argument with a ``/`` or a ``.yaml``/``.yml`` suffix is a file (relative to the working
    folder); a bare NAME is the shipped ``scenarios/NAME.yaml``, else ``NAME.yaml``
    (``.yml``, or a file called NAME) in the working folder — never a folder that happens to
    share the name.

    Raises:
        I2SnakeError: a bare name that is neither shipped nor a file here (the message lists
            the shipped scenarios).
    """
    import os

    from i2snake.errors import I2SnakeError
    from i2snake.resources import scenarios_dir

    text = str(name_or_path)
    p = Path(name_or_path)
    seps = {"/", os.sep} | ({os.altsep} if os.altsep else set())
    if p.suffix in (".yaml", ".yml") or any(c in text for c in seps):
        return p
    shipped = scenarios_dir() / f"{text}.yaml"
    if shipped.is_file():
        return shipped
    for local in (Path(f"{text}.yaml"), Path(f"{text}.yml"), p):
        if local.is_file():
            return local
    names = ", ".join(sorted(f.stem for f in scenarios_dir().glob("*.yaml")))
    raise I2SnakeError(
        f"unknown scenario {text!r}: not a shipped one ({names}), and no "
        f"{text}.yaml in the working folder {Path.cwd()}"
    )


def load_scenario(path: str | Path) -> Scenario:
    """Load and validate a scenario, by file or by name (:func:`scenario_path`:
    ``load_scenario("nullspace_elbow")`` is the shipped one); script files must exist."""
    path = scenario_path(path)
    out = dataclasses.replace(load_file(Scenario, path, root_key="scenario"), source=str(path))
    scene = Path(out.scene)
    if scene.suffix in (".yaml", ".yml") and not scene.is_absolute():
        # a scene file, like the scripts, is relative to the scenario file
        out = dataclasses.replace(out, scene=str(out.path_of(out.scene)))
    elif scene.suffix not in (".yaml", ".yml"):
        from i2snake.config.scene import list_scenes, scene_path

        if not scene_path(out.scene).is_file():  # said now, naming this file and its key
            shipped = ", ".join(list_scenes())
            raise ConfigError(
                str(path), "scenario.scene", f"unknown scene {out.scene!r}; shipped: {shipped}"
            )
    for key in ("master", "wrench", "calibration"):
        rel = getattr(out, key)
        if rel and not out.path_of(rel).is_file():
            raise ConfigError(str(path), f"scenario.{key}", f"file not found: {out.path_of(rel)}")
    return out
