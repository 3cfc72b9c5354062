"""Simulator scenes: ``scenes/*.yaml`` → typed, validated :class:`Scene` dataclasses.

A simulator scene file holds ``kind: simulator`` at its top level (other YAML files under
``scenes/``, e.g. scenario scripts, use another ``kind`` and are not listed as scenes).  Its
``placement:`` section is :class:`~i2snake.config.placement.Placement` (the operating-room
geometry shared with IK and teleoperation); the other sections describe the world the
simulator builds around it: floor, operating table, the patient's head, the phantom, the
transmission's ground truth, physics settings, the tip camera and light, and the devices.

Everything is SI.  Nothing here imports PyBullet: the scene is pure configuration, the
simulator (``i2snake.sim``) turns it into a world.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from i2snake.config.placement import Placement, scene_path
from i2snake.config.platform import Platform, Pose, load_platform
from i2snake.config.schema import from_dict, load_yaml, param
from i2snake.errors import ConfigError, NameNotFound
from i2snake.resources import scenes_dir

SCENE_KIND = "simulator"


#: the physics rate [Hz]: at least the iiwa link's 1 kHz (one physics step is one control tick,
#: and the arm is commanded every tick); at most 20 kHz, where a tick holds one admittance step
#: of the paper's 50 µs (the runtime needs a whole number of them per tick), 20 times the
#: default's cost per simulated second
PHYSICS_RATE_RANGE = (1000.0, 20000.0)


@dataclass(frozen=True, kw_only=True)
class Physics:
    """Engine settings.  The physics rate is 1–20 kHz (see :data:`PHYSICS_RATE_RANGE`)."""

    rate: float = param(
        1000.0,
        unit="Hz",
        doc="physics steps per second; one step is one tick of the control loop (at 1 kHz the "
        "iiwa link's period), so the teleop rates must fit it (master and snake periods a whole "
        "number of ticks, a whole number of IK iterations and admittance steps per tick)",
    )
    solver_iterations: int = param(10, ge=1, le=500)
    gravity: tuple[float, float, float] = param((0.0, 0.0, -9.81), unit="m/s²")
    contact_erp: float = param(0.2, gt=0.0, le=1.0, doc="contact error reduction")
    friction: float = param(0.3, ge=0.0, doc="snake/instrument–phantom friction coefficient")
    contact_distance: float = param(
        0.01,
        unit="m",
        gt=0.0,
        le=0.1,
        doc="distance below which contacts are tracked (Bullet's contact breaking threshold); "
        "in the wall-push test 1 cm keeps the penetration at 0.1 mm (Bullet's 2 cm: 0.3 mm) "
        "and at 2 mm the contact force no longer settles; the step's cost does not depend on "
        "it measurably",
    )
    snake_inertia_scale: float = param(
        30.0,
        ge=1.0,
        le=1000.0,
        doc="the snake links' rotational inertia in the simulation, as a multiple of the "
        "model's (masses and centres of mass unchanged, so gravity loads and statics are "
        "exact): numerical regularisation.  With the model's 1e-7 kg·m² links, saturated joint "
        "motors (1 N·m) pressing a section into the oesophagus wall blow up the contact: over "
        "36 presses (each section, six bends) 24 ended with sections spinning at PyBullet's "
        "100 rad/s cap and up to 8 mm inside the wall; ×10: 35 of 36 held, ×30 and ×100: all",
    )
    instrument_inertia_scale: float = param(
        30.0,
        ge=1.0,
        le=1000.0,
        doc="the same for the instruments' links (model: 1e-9 kg·m²)",
    )
    proximity_reach: float = param(
        0.001,
        unit="m",
        ge=0.0,
        le=0.05,
        doc="snake and instrument colliders farther than this (plus twice their motion between "
        "two checks) from the phantom skip its contact tests (i2snake.sim.proximity); 0: every "
        "collider is tested every step",
    )

    def _problems(self) -> list[tuple[str, str]]:
        lo, hi = PHYSICS_RATE_RANGE
        if not lo <= self.rate <= hi:
            return [
                (
                    "rate",
                    f"expected {lo:g} to {hi:g} Hz (from the iiwa link's 1 kHz to one 50 µs "
                    f"admittance step per tick), got {self.rate:g} Hz",
                )
            ]
        return []


@dataclass(frozen=True, kw_only=True)
class Floor:
    """The operating-room floor (z = 0)."""

    enabled: bool = True
    size: float = param(6.0, unit="m", gt=0.0, doc="side of the square floor")


@dataclass(frozen=True, kw_only=True)
class Table:
    """The operating table: a box whose top is at ``top_height``; the head end at ``head_end_x``."""

    enabled: bool = True
    top_height: float = param(0.75, unit="m", gt=0.0)
    size: tuple[float, float, float] = param(
        (2.0, 0.55, 0.08), unit="m", gt=0.0, doc="length, width, top thickness"
    )
    head_end_x: float = param(-0.05, unit="m", doc="x of the table's head end (world)")


@dataclass(frozen=True, kw_only=True)
class Head:
    """The patient's head and upper body, drawn (visual only) around the phantom."""

    enabled: bool = True
    semi_axes: tuple[float, float, float] = param(
        (0.10, 0.075, 0.09), unit="m", gt=0.0, doc="x, y, z"
    )
    centre: tuple[float, float, float] = param(
        (-0.03, 0.0, 0.0), unit="m", doc="offset from the RCM point (world axes)"
    )
    rgba: tuple[float, float, float, float] = param((0.93, 0.76, 0.65, 0.35), ge=0.0, le=1.0)


@dataclass(frozen=True, kw_only=True)
class Section:
    """One anatomical segment of the phantom's lumen, along its centre line."""

    length: float = param(unit="m", gt=0.0)
    width: float = param(unit="m", gt=0.0, doc="lateral lumen diameter")
    height: float = param(unit="m", gt=0.0, doc="antero-posterior lumen diameter")


@dataclass(frozen=True, kw_only=True)
class Obstacle:
    """A sphere on the lumen wall (a polyp, a tumour): collides with the snake."""

    s: float = param(unit="m", ge=0.0, doc="arc length from the mouth entry")
    angle: float = param(
        0.0, unit="rad", doc="around the lumen, from the patient's left (+x of the RCM frame)"
    )
    radius: float = param(unit="m", gt=0.0)
    rgba: tuple[float, float, float, float] = param((0.75, 0.25, 0.25, 1.0), ge=0.0, le=1.0)


@dataclass(frozen=True, kw_only=True)
class Target:
    """A visual target marker on the lumen wall (no collision)."""

    name: str
    s: float = param(unit="m", ge=0.0)
    angle: float = param(0.0, unit="rad")
    radius: float = param(0.002, unit="m", gt=0.0)
    rgba: tuple[float, float, float, float] = param((0.1, 0.8, 0.2, 1.0), ge=0.0, le=1.0)


@dataclass(frozen=True, kw_only=True)
class Phantom:
    """The mouth/oesophagus phantom: a concave static mesh generated from the sections.

    The centre line starts at the RCM point along the insertion direction; it bends by
    ``pharynx_bend`` over the oropharynx and hypopharynx (about the RCM x axis, positive =
    anterior) and then follows ``oesophagus_curvature``.  ``mesh`` replaces the generated mesh
    with a user OBJ given in the RCM frame.
    """

    enabled: bool = True
    oral_cavity: Section
    oropharynx: Section
    hypopharynx: Section
    oesophagus: Section
    pharynx_bend: float = param(0.0, unit="rad", ge=-math.pi / 2, le=math.pi / 2)
    oesophagus_curvature: float = param(0.0, unit="1/m", ge=-10.0, le=10.0)
    wall_thickness: float = param(0.004, unit="m", gt=0.0, doc="drawn wall thickness (visual)")
    segments_around: int = param(32, ge=8, le=256, doc="visual mesh: vertices per ring")
    ring_spacing: float = param(
        0.004, unit="m", ge=0.0005, doc="visual mesh: distance between rings"
    )
    collision_segments_around: int = param(
        16, ge=8, le=256, doc="collision mesh (coarser: faster contacts)"
    )
    collision_ring_spacing: float = param(
        0.08,
        unit="m",
        ge=0.001,
        doc="collision mesh: the longest distance between rings, where the lumen is straight "
        "and of constant section (denser at section changes and bends, see "
        "i2snake.sim.phantom.collision_rings)",
    )
    rgba: tuple[float, float, float, float] = param((0.86, 0.50, 0.48, 1.0), ge=0.0, le=1.0)
    obstacles: list[Obstacle] = field(default_factory=list)
    targets: list[Target] = field(default_factory=list)
    mesh: str = param("", doc="a user OBJ (RCM frame) instead of the generated phantom")

    @property
    def sections(self) -> tuple[Section, Section, Section, Section]:
        """The four sections, mouth to oesophagus."""
        return (self.oral_cavity, self.oropharynx, self.hypopharynx, self.oesophagus)

    @property
    def length(self) -> float:
        """Total centre-line length [m]."""
        return sum(s.length for s in self.sections)

    def _problems(self) -> list[tuple[str, str]]:
        out = []
        for i, o in enumerate(self.obstacles):
            if o.s > self.length:
                out.append((f"obstacles[{i}].s", f"expected s <= phantom length {self.length:g} m"))
        for i, t in enumerate(self.targets):
            if t.s > self.length:
                out.append((f"targets[{i}].s", f"expected s <= phantom length {self.length:g} m"))
        names = [t.name for t in self.targets]
        if len(set(names)) != len(names):
            out.append(("targets", f"expected unique target names, got {names}"))
        return out


@dataclass(frozen=True, kw_only=True)
class Transmission:
    """Snake actuation: motors → capstans → tendons → joints.

    The ``ground_truth_*`` values are the simulated transmission's true parameters.  They
    exist only in the simulator; controllers never read them (they know only the nominal
    capstan ratios of the platform configuration).  A scalar-per-motor list has 7 values in
    motor order ``(roll, proximal_A, proximal_B, middle_A, middle_B, distal_A, distal_B)``.
    """

    routing: Literal["decoupled", "tendons"] = param(
        "decoupled",
        doc="motor ↔ section map of the simulated snake and of its controller: 'decoupled' = "
        "each motor turns its own section DOF by the capstan ratio (as the real drives' "
        "per-axis counts_per_rad assume); 'tendons' = the routed-tendon model of "
        "i2snake.model.tendons, whose distal tendons cross the proximal joints (simulator only)",
    )
    ground_truth_backlash: tuple[float, ...] = param(
        (0.0,) * 7, unit="m", ge=0.0, doc="tendon play per antagonistic pair (total deadband)"
    )
    ground_truth_elongation: tuple[float, ...] = param(
        (0.0,) * 7, unit="m", ge=0.0, doc="permanent stretch of each pair: adds to the play"
    )
    ground_truth_compliance: tuple[float, ...] = param(
        (0.0,) * 7,
        unit="m/N",
        ge=0.0,
        doc="elastic tendon stretch per newton of tension (the world refuses more than its "
        "stretch loop holds: about 1.7e-5 for the shipped snake, see sim.world."
        "STRETCH_LOOP_GAIN_MAX)",
    )
    tension_filter: float = param(
        0.005, unit="s", gt=0.0, doc="time constant of the tension estimate"
    )
    joint_max_torque: float = param(
        1.0, unit="N·m", gt=0.0, doc="force cap of each half-joint motor"
    )
    roll_max_torque: float = param(2.0, unit="N·m", gt=0.0)
    joint_damping: float = param(
        0.02,
        unit="N·m·s/rad",
        ge=0.0,
        doc="viscous friction of each snake joint and its tendons, acting also while its motor "
        "is saturated (implicit, like the servo's gains).  A section pressed into the wall by "
        "saturated motors has no other damping: over 36 presses (each section, six bends) "
        "with 0 the body kept swinging 175 mrad peak to peak (median; up to 785), with 0.02 "
        "it settles within 13 mrad (median; up to 73).  In free space it costs a tracking lag "
        "of damping × speed / stiffness: 0.2 mrad at 1 rad/s",
    )
    motor_torque_constant: float = param(
        0.0036, unit="N·m/A", gt=0.0, doc="capstan torque per ampere (EC 13 class motor + gearhead)"
    )
    instrument_max_torque: float = param(0.05, unit="N·m", gt=0.0)
    instrument_damping: float = param(
        0.002,
        unit="N·m·s/rad",
        ge=0.0,
        doc="the same as joint_damping, for each instrument joint (lag in free space: 4 mrad "
        "at 1 rad/s against the instrument servo's 0.5 N·m/rad)",
    )

    def _problems(self) -> list[tuple[str, str]]:
        out = []
        for name in ("ground_truth_backlash", "ground_truth_elongation", "ground_truth_compliance"):
            if len(getattr(self, name)) != 7:
                out.append(
                    (name, f"expected 7 values (one per motor), got {len(getattr(self, name))}")
                )
        return out


@dataclass(frozen=True, kw_only=True)
class Light:
    """The light source on the camera axis: irradiance ∝ cos(incidence) / distance²."""

    reference_distance: float = param(0.02, unit="m", gt=0.0, doc="distance of full brightness")
    ambient: float = param(0.04, ge=0.0, le=1.0)
    gain: float = param(1.0, gt=0.0)


@dataclass(frozen=True, kw_only=True)
class OverviewCamera:
    """The room camera used by ``scene show --camera overview`` and the GUI's start view."""

    eye: tuple[float, float, float] = param((0.6, -1.4, 1.6), unit="m")
    target: tuple[float, float, float] = param((-0.35, 0.0, 0.85), unit="m")
    fov_y: float = param(math.radians(45.0), unit="rad", gt=0.0, lt=math.pi)
    width: int = param(640, gt=0, le=4096)
    height: int = param(480, gt=0, le=4096)


@dataclass(frozen=True, kw_only=True)
class CameraSettings:
    """Tip camera streaming and light (resolution, field of view and clip planes come from the
    platform configuration's ``snake.camera``)."""

    fps: float = param(15.0, unit="Hz", gt=0.0)
    render_scale: float = param(
        0.5, gt=0.0, le=1.0, doc="render at this fraction of the resolution, then upsample (speed)"
    )
    light: Light = field(default_factory=Light)
    overview: OverviewCamera = field(default_factory=OverviewCamera)


@dataclass(frozen=True, kw_only=True)
class WrenchPoint:
    """A key point of a scripted handle wrench (sensor frame), held until the next one."""

    t: float = param(unit="s", ge=0.0)
    force: tuple[float, float, float] = param((0.0, 0.0, 0.0), unit="N")
    torque: tuple[float, float, float] = param((0.0, 0.0, 0.0), unit="N·m")


@dataclass(frozen=True, kw_only=True)
class MasterPoint:
    """A key point of a scripted master motion (linear in between)."""

    t: float = param(unit="s", ge=0.0)
    xyz: tuple[float, float, float] = param((0.0, 0.0, 0.0), unit="m", doc="tracker frame")
    rpy: tuple[float, float, float] = param((0.0, 0.0, 0.0), unit="rad")
    grip: float = param(0.0, unit="rad", ge=0.0)


@dataclass(frozen=True, kw_only=True)
class PedalPoint:
    """From time ``t`` on, exactly these pedals are held."""

    t: float = param(unit="s", ge=0.0)
    held: list[Literal["global", "teleop", "nullspace"]] = field(default_factory=list)


def _sorted_problem(points: list, key: str) -> list[tuple[str, str]]:
    ts = [p.t for p in points]
    if ts != sorted(ts):
        return [(key, f"expected key points in time order, got t = {ts}")]
    return []


@dataclass(frozen=True, kw_only=True)
class ForceSensorDevice:
    backend: Literal["sim"] = "sim"
    rate: float = param(8000.0, unit="Hz", gt=0.0, doc="sample rate (paper: 8 kHz)")
    noise: float = param(
        0.0, unit="N", ge=0.0, doc="standard deviation of the force noise (torque: ×0.01 m)"
    )
    script: list[WrenchPoint] = field(default_factory=list)

    def _problems(self) -> list[tuple[str, str]]:
        return _sorted_problem(self.script, "script")


@dataclass(frozen=True, kw_only=True)
class MasterDevice:
    backend: Literal["sim"] = "sim"
    rate: float = param(100.0, unit="Hz", gt=0.0, doc="sample rate (paper: 100 Hz)")
    script: list[MasterPoint] = field(default_factory=list)
    replay: str = param("", doc="a YAML file with a list of master key points (overrides script)")

    def _problems(self) -> list[tuple[str, str]]:
        out = _sorted_problem(self.script, "script")
        if self.replay and not Path(self.replay).is_file():
            out.append(("replay", f"file not found: {self.replay}"))
        return out


@dataclass(frozen=True, kw_only=True)
class PedalsDevice:
    backend: Literal["sim"] = "sim"
    script: list[PedalPoint] = field(default_factory=list)

    def _problems(self) -> list[tuple[str, str]]:
        return _sorted_problem(self.script, "script")


@dataclass(frozen=True, kw_only=True)
class MotorDevice:
    backend: Literal["sim"] = "sim"
    command_rate: float = param(
        100.0, unit="Hz", gt=0.0, doc="expected command rate (paper: 100 Hz)"
    )


@dataclass(frozen=True, kw_only=True)
class ArmDevice:
    backend: Literal["sim"] = "sim"
    command_rate: float = param(1000.0, unit="Hz", gt=0.0, doc="FRI rate (paper: 1 kHz)")


@dataclass(frozen=True, kw_only=True)
class CameraDevice:
    backend: Literal["sim"] = "sim"


@dataclass(frozen=True, kw_only=True)
class Devices:
    """Which backend plays each device role (only ``sim`` exists in a simulator scene)."""

    snake: MotorDevice = field(default_factory=MotorDevice)
    instruments: MotorDevice = field(default_factory=MotorDevice)
    arm: ArmDevice = field(default_factory=ArmDevice)
    force_sensor: ForceSensorDevice = field(default_factory=ForceSensorDevice)
    master: MasterDevice = field(default_factory=MasterDevice)
    pedals: PedalsDevice = field(default_factory=PedalsDevice)
    camera: CameraDevice = field(default_factory=CameraDevice)


@dataclass(frozen=True, kw_only=True)
class Scene:
    """A simulator scene (one ``scenes/*.yaml`` file with ``kind: simulator``)."""

    kind: Literal["simulator"]
    description: str = ""
    seed: int = param(0, ge=0)
    platform: str = param("", doc="platform YAML; empty = the shipped assets/config/platform.yaml")
    placement: Placement
    physics: Physics = field(default_factory=Physics)
    floor: Floor = field(default_factory=Floor)
    table: Table = field(default_factory=Table)
    head: Head = field(default_factory=Head)
    phantom: Phantom
    transmission: Transmission = field(default_factory=Transmission)
    camera: CameraSettings = field(default_factory=CameraSettings)
    devices: Devices = field(default_factory=Devices)
    name: str = field(default="", compare=False, metadata={"internal": True})
    source: str = field(default="<dict>", compare=False, metadata={"internal": True})

    def load_platform(self) -> Platform:
        """The platform configuration this scene names (validated)."""
        return load_platform(self.platform or None)

    def _problems(self) -> list[tuple[str, str]]:
        if self.platform and not Path(self.platform).is_file():
            return [("platform", f"file not found: {self.platform}")]
        if self.phantom.mesh and not Path(self.phantom.mesh).is_file():
            return [("phantom.mesh", f"file not found: {self.phantom.mesh}")]
        return []


def _resolve_relative(data: dict, base: Path) -> dict:
    """Paths in a scene file are relative to the file's directory."""
    if isinstance(data.get("platform"), str) and data["platform"]:
        data["platform"] = str((base / data["platform"]).resolve())
    ph = data.get("phantom")
    if isinstance(ph, dict) and isinstance(ph.get("mesh"), str) and ph["mesh"]:
        ph["mesh"] = str((base / ph["mesh"]).resolve())
    dev = data.get("devices")
    if isinstance(dev, dict) and isinstance(dev.get("master"), dict):
        rp = dev["master"].get("replay")
        if isinstance(rp, str) and rp:
            dev["master"]["replay"] = str((base / rp).resolve())
    return data


def scene_from_dict(
    data: object, source: str = "<dict>", name: str = "", base: Path | None = None
) -> Scene:
    """Build and validate a scene from a mapping shaped like the YAML file."""
    if not isinstance(data, dict):
        raise ConfigError(source, "", "expected a mapping at the top level")
    if data.get("kind") != SCENE_KIND:
        raise ConfigError(
            source, "kind", f"expected kind: {SCENE_KIND} (this file is not a simulator scene)"
        )
    data = _resolve_relative(dict(data), base or Path.cwd())
    scene = from_dict(Scene, data, source=source)
    object.__setattr__(scene, "name", name)
    object.__setattr__(scene, "source", source)
    return scene


def load_scene(name_or_path: str | Path = "ent") -> Scene:
    """Load a scene by name (``ent`` → ``scenes/ent.yaml``) or path.

    Raises:
        ConfigError: one line naming the file, the key and what was expected.
        NameNotFound: an unknown scene name (the message lists the shipped scenes).
    """
    path = scene_path(name_or_path)
    if not path.is_file() and path.parent == scenes_dir() and str(name_or_path) == path.stem:
        raise NameNotFound(
            "scene",
            str(name_or_path),
            list_scenes(),
            hint=f"or a {name_or_path}.yaml in the working folder {Path.cwd()}",
        )
    data = load_yaml(path)
    return scene_from_dict(data, source=str(path), name=path.stem, base=path.parent)


def list_scenes(directory: Path | None = None) -> list[str]:
    """Names of the simulator scenes (``kind: simulator``) shipped in ``scenes/``."""
    directory = directory or scenes_dir()
    out = []
    for p in sorted(directory.glob("*.yaml")):
        try:
            data = load_yaml(p)
        except ConfigError:
            out.append(p.stem)  # a broken scene is still a scene: loading it says what is wrong
            continue
        if isinstance(data, dict) and data.get("kind") == SCENE_KIND:
            out.append(p.stem)
    return out


def arm_base_pose(scene: Scene) -> Pose:
    """The arm base pose of the scene (from its placement)."""
    return scene.placement.arm_base
