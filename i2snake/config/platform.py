"""The platform's parameters: snake, tendons, channels, camera, instruments, arm and mount.

All values are SI (m, rad, s, N).  Where the paper (Berthet-Rayne et al., Ann. Biomed. Eng.
46(10), 2018) gives a number, the default is that number; where it gives none, the default is a
plausible choice whose reasoning is in ``assets/config/platform.yaml`` next to the value.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from i2snake.config.schema import from_dict, load_yaml, param
from i2snake.resources import default_platform_config, iiwa_urdf

SECTION_NAMES = ("proximal", "middle", "distal")
PLANES = ("A", "B")


@dataclass(frozen=True, kw_only=True)
class Pose:
    """A rigid transform given as a translation and roll-pitch-yaw angles.

    The rotation is ``Rz(yaw) · Ry(pitch) · Rx(roll)`` (the URDF convention).
    """

    xyz: tuple[float, float, float] = param((0.0, 0.0, 0.0), unit="m")
    rpy: tuple[float, float, float] = param((0.0, 0.0, 0.0), unit="rad")


@dataclass(frozen=True, kw_only=True)
class Channel:
    """A working channel running along the snake, exiting at the tip face."""

    name: str
    angle: float = param(unit="rad", doc="angular position around the snake axis, from +x")
    radius: float = param(
        unit="m", ge=0.0, le=0.05, doc="distance of the channel centre from the axis"
    )
    diameter: float = param(unit="m", gt=0.0, le=0.05)
    use: Literal["camera", "instrument", "suction"] = "instrument"


@dataclass(frozen=True, kw_only=True)
class Camera:
    """The tip camera; it sits in the channel whose ``use`` is ``camera``."""

    width: int = param(640, gt=0)
    height: int = param(480, gt=0)
    fov_y: float = param(math.radians(70.0), unit="rad", gt=0.0, lt=math.pi)
    near: float = param(0.001, unit="m", gt=0.0)
    far: float = param(0.15, unit="m", gt=0.0)

    def _problems(self) -> list[tuple[str, str]]:
        if self.far <= self.near:
            return [("far", f"expected far > near ({self.near:g} m), got {self.far:g} m")]
        return []


@dataclass(frozen=True, kw_only=True)
class Tendons:
    """Tendon routing and the capstan transmission.

    Each section has an antagonistic actuation pair per bending plane (4 tendons, anchored on
    the section's last vertebra and driven by that plane's motor) and 4 passive coupling
    tendons that tie its two same-plane rolling joints together: 8 per section.  The base roll
    has 2 tendons on a pulley: 26 in all.
    """

    actuation_radius: float = param(unit="m", gt=0.0, le=0.05)
    coupling_radius: float = param(unit="m", gt=0.0, le=0.05)
    hole_depth: float = param(
        unit="m",
        ge=0.0,
        doc="hole exit depth below the rolling apex; < vertebra_pitch / 2 (the holes of a "
        "vertebra's two faces meet there)",
    )
    section_angle_offsets: tuple[float, float, float] = param(unit="rad")
    capstan_radius: float = param(unit="m", gt=0.0, le=0.1)
    roll_pulley_radius: float = param(unit="m", gt=0.0, le=0.1)


@dataclass(frozen=True, kw_only=True)
class Snake:
    """The i²Snake body: base roll joint, 13 vertebrae, 12 rolling joints, 3 sections."""

    vertebrae: int = param(13, ge=2)
    # metres: a 16 (mm) slipped in was taken as a 16 m body
    outer_diameter: float = param(0.016, unit="m", gt=0.0, le=0.1)
    base_length: float = param(
        unit="m", gt=0.0, le=1.0, doc="roll axis origin → 1st rolling centre"
    )
    vertebra_pitch: float = param(
        unit="m", gt=0.0, le=0.1, doc="distance between rolling joints (i²Snake: millimetres)"
    )
    rolling_radius: float = param(unit="m", gt=0.0, le=0.05)
    tip_length: float = param(unit="m", ge=0.0, le=0.2, doc="last rolling centre → tip face")
    roll_limits: tuple[float, float] = param(unit="rad")
    section_limits: tuple[float, float] = param(unit="rad", doc="total bend of a section per plane")
    roll_velocity_limit: float = param(unit="rad/s", gt=0.0)
    section_velocity_limit: float = param(unit="rad/s", gt=0.0)
    vertebra_mass: float = param(0.01, unit="kg", gt=0.0)
    tendons: Tendons = param(doc="tendon routing and capstans")
    channels: tuple[Channel, ...] = param(doc="the four working channels")
    camera: Camera = field(default_factory=Camera)

    @property
    def rolling_joints(self) -> int:
        """Number of rolling joints (one between each pair of vertebrae)."""
        return self.vertebrae - 1

    @property
    def straight_length(self) -> float:
        """Length of the straight snake from the roll joint to the tip face [m]."""
        n = self.rolling_joints
        return (
            self.base_length
            + (n - 1) * self.vertebra_pitch
            + 2 * self.rolling_radius
            + self.tip_length
        )

    def channel(self, use: str) -> list[Channel]:
        """The channels used for ``use`` (``camera``, ``instrument`` or ``suction``)."""
        return [c for c in self.channels if c.use == use]

    def _problems(self) -> list[tuple[str, str]]:
        out: list[tuple[str, str]] = []
        n = self.rolling_joints
        if n != 4 * len(SECTION_NAMES):
            out.append(
                (
                    "vertebrae",
                    f"expected 13 vertebrae (12 rolling joints, 4 per section), got {self.vertebrae}",
                )
            )
        if self.vertebra_pitch <= 2 * self.rolling_radius:
            out.append(
                (
                    "vertebra_pitch",
                    f"expected a pitch > 2 × rolling_radius ({2 * self.rolling_radius:g} m), "
                    f"got {self.vertebra_pitch:g} m",
                )
            )
        for name in ("roll_limits", "section_limits"):
            lo, hi = getattr(self, name)
            if lo >= hi:
                out.append((name, f"expected lower < upper, got lower={lo:g} upper={hi:g} rad"))
        lo, hi = self.section_limits
        if max(abs(lo), abs(hi)) >= 2 * math.pi / 2:
            out.append(("section_limits", "expected |limit| < π rad (a rolling joint turns < 90°)"))
        names = [c.name for c in self.channels]
        if len(set(names)) != len(names):
            out.append(("channels", f"expected unique channel names, got {names}"))
        if len(self.channel("camera")) != 1:
            out.append(("channels", "expected exactly one channel with use: camera"))
        r_out = self.outer_diameter / 2
        for i, c in enumerate(self.channels):
            if c.radius + c.diameter / 2 > r_out:
                out.append(
                    (
                        f"channels[{i}].radius",
                        f"expected the channel inside the {self.outer_diameter:g} m body",
                    )
                )
        t = self.tendons
        # a tendon leaves a vertebra through a hole e below each of its two rolling apexes
        # (i2snake.model.tendons): the holes of one vertebra meet at e = pitch / 2; the base
        # vertebra (from the roll joint) and the last one (to the tip face) have one hole each
        r = self.rolling_radius
        e_max, what = min(
            (
                self.vertebra_pitch / 2,
                "half the vertebra pitch: the holes of a vertebra's two faces would meet",
            ),
            (self.base_length + r, "the base vertebra's length, base_length + rolling_radius"),
            (self.tip_length + r, "the last vertebra's length, rolling_radius + tip_length"),
        )
        if t.hole_depth >= e_max:
            out.append(
                (
                    "tendons.hole_depth",
                    f"expected a hole depth < {e_max:g} m ({what}), got {t.hole_depth:g} m",
                )
            )
        # the holes of a tendon at lever arm ρ meet (the vertebra faces collide there) when
        # the chord 2[r − (r−e)cos(θ/2) − ρ sin(θ/2)] reaches 0: keep it open at the limit
        half = max(abs(lo), abs(hi)) / 4.0  # θ/2 of a rolling joint at the section limit
        rho = max(t.actuation_radius, t.coupling_radius)
        chord = 2 * (r - (r - t.hole_depth) * math.cos(half) - rho * math.sin(half))
        if chord <= 0:
            out.append(
                (
                    "tendons.hole_depth",
                    f"expected a hole depth that keeps the vertebra faces apart up to the section "
                    f"limit (the chord at the limit is {chord * 1e3:.3f} mm)",
                )
            )
        for k in ("actuation_radius", "coupling_radius"):
            if getattr(t, k) >= r_out:
                out.append((f"tendons.{k}", f"expected a radius < outer radius {r_out:g} m"))
        return out


@dataclass(frozen=True, kw_only=True)
class Instrument:
    """A 5-DOF tendon-driven instrument (alternating orthogonal hinges) with a grasper."""

    count: int = param(2, ge=0)
    diameter: float = param(0.0038, unit="m", gt=0.0, le=0.02)
    hinges: int = param(5, ge=1)
    hinge_spacing: float = param(unit="m", gt=0.0, le=0.1)
    hinge_limits: tuple[float, float] = param(unit="rad")
    jaw_length: float = param(unit="m", gt=0.0, le=0.1)
    grasper_limits: tuple[float, float] = param(unit="rad")
    deployed_length: float = param(unit="m", ge=0.0, doc="straight length out of the channel")
    max_deployed_length: float = param(unit="m", gt=0.0)
    velocity_limit: float = param(unit="rad/s", gt=0.0)

    def _problems(self) -> list[tuple[str, str]]:
        out = []
        if self.hinges != 5:  # the kinematics and the simulator are built for the paper's 5
            out.append(("hinges", f"only 5 hinges are supported, got {self.hinges}"))
        for name in ("hinge_limits", "grasper_limits"):
            lo, hi = getattr(self, name)
            if lo >= hi:
                out.append((name, f"expected lower < upper, got lower={lo:g} upper={hi:g} rad"))
        if self.deployed_length > self.max_deployed_length:
            out.append(
                (
                    "deployed_length",
                    f"expected <= max_deployed_length ({self.max_deployed_length:g} m)",
                )
            )
        return out


@dataclass(frozen=True, kw_only=True)
class Arm:
    """The KUKA LBR iiwa 14 R820 that carries the snake."""

    model: str = "KUKA LBR iiwa 14 R820"
    urdf: str = param(
        "",
        doc="path of the URDF, relative to the platform file; empty = the vendored "
        "assets/iiwa14/model.urdf",
    )
    joint_limits: tuple[tuple[float, float], ...] = param(unit="rad")
    velocity_limits: tuple[float, ...] = param(unit="rad/s", gt=0.0)
    torque_limits: tuple[float, ...] = param(unit="N·m", gt=0.0)
    collision_torque: tuple[float, ...] | None = param(
        (30.0,) * 7,
        unit="N·m",
        gt=0.0,
        doc="external torque per joint above which the controller stops the arm (KUKA "
        "Sunrise's collision detection: set it as the robot's safety configuration does); "
        "the simulator's arm stops there; null: no such stop",
    )
    flange: Pose = field(default_factory=Pose)

    @property
    def urdf_path(self) -> Path:
        """The URDF file actually used."""
        return Path(self.urdf) if self.urdf else iiwa_urdf()

    def _problems(self) -> list[tuple[str, str]]:
        out = []
        for name in ("joint_limits", "velocity_limits", "torque_limits", "collision_torque"):
            if getattr(self, name) is not None and len(getattr(self, name)) != 7:
                out.append(
                    (name, f"expected 7 values (one per joint), got {len(getattr(self, name))}")
                )
        for i, (lo, hi) in enumerate(self.joint_limits):
            if lo >= hi:
                out.append(
                    (
                        f"joint_limits[{i}]",
                        f"expected lower < upper, got lower={lo:g} upper={hi:g} rad",
                    )
                )
        if self.urdf and not Path(self.urdf).is_file():
            out.append(("urdf", f"file not found: {self.urdf}"))
        return out


@dataclass(frozen=True, kw_only=True)
class Payload:
    """What hangs on the F/T sensor (the paper's placement: the handle alone, the snake's weight
    does not reach it): the weight its readings carry.

    The simulator's sensor reads this weight; teleoperation subtracts it at the sensor's
    current orientation unless the calibration file has a ``payload`` section (``i2snake
    calibrate payload``), which replaces it.  Zero: no weight (the shipped default — the
    paper gives no masses; identify yours with ``i2snake calibrate payload``).
    """

    mass: float = param(0.0, unit="kg", ge=0.0, le=20.0, doc="the iiwa 14 carries 14 kg")
    com: tuple[float, float, float] = param(
        (0.0, 0.0, 0.0), unit="m", doc="centre of mass in the F/T sensing frame"
    )

    def _problems(self) -> list[tuple[str, str]]:
        if max(abs(c) for c in self.com) > 2.0:
            return [("com", f"expected a centre of mass within 2 m of the sensor, got {self.com}")]
        return []


@dataclass(frozen=True, kw_only=True)
class Mount:
    """The chain flange → force/torque sensor → handle → snake base."""

    ft_sensor: Pose = field(default_factory=Pose)
    ft_sensor_size: tuple[float, float] = param(
        (0.040, 0.0122), unit="m", gt=0.0, doc="diameter, thickness"
    )
    handle: Pose = field(default_factory=Pose)
    handle_size: tuple[float, float] = param(
        (0.035, 0.12), unit="m", gt=0.0, doc="diameter, length"
    )
    snake_base: Pose = field(default_factory=Pose)
    payload: Payload = field(default_factory=Payload)


@dataclass(frozen=True, kw_only=True)
class Platform:
    """The whole platform configuration (``assets/config/platform.yaml``)."""

    snake: Snake
    instrument: Instrument
    arm: Arm
    mount: Mount = field(default_factory=Mount)
    source: str = field(default="<defaults>", compare=False, metadata={"internal": True})


def load_platform(path: str | Path | None = None) -> Platform:
    """Load and validate a platform YAML; ``None`` loads the shipped default.

    Raises:
        ConfigError: naming the file, the key and what was expected.
    """
    path = Path(path) if path is not None else default_platform_config()
    data = load_yaml(path)
    arm = data.get("arm") if isinstance(data, dict) else None
    urdf = arm.get("urdf") if isinstance(arm, dict) else None
    if isinstance(urdf, str) and urdf and not Path(urdf).is_absolute():
        # relative to the platform file, as every path in a scene or scenario is to its file
        arm["urdf"] = str(path.parent / urdf)
    cfg = from_dict(_PlatformFile, data, source=str(path))
    return Platform(
        snake=cfg.snake, instrument=cfg.instrument, arm=cfg.arm, mount=cfg.mount, source=str(path)
    )


def platform_from_dict(data: dict, source: str = "<dict>") -> Platform:
    """Build a platform from a mapping shaped like the YAML file."""
    cfg = from_dict(_PlatformFile, data, source=source)
    return Platform(
        snake=cfg.snake, instrument=cfg.instrument, arm=cfg.arm, mount=cfg.mount, source=source
    )


@dataclass(frozen=True, kw_only=True)
class _PlatformFile:
    snake: Snake
    instrument: Instrument
    arm: Arm
    mount: Mount = field(default_factory=Mount)

    def _problems(self) -> list[tuple[str, str]]:
        channels = len(self.snake.channel("instrument"))
        if self.instrument.count > channels:
            return [
                (
                    "instrument.count",
                    f"expected at most {channels} (the snake's instrument channels), "
                    f"got {self.instrument.count}",
                )
            ]
        return []
