"""The calibration file: YAML, validated by the project's schema loader, written atomically.

Layout (SI units; every section carries its own date and residuals)::

    calibration:
      version: 1
      date: "2026-12-13T09:30:00Z"          # last write
      devices: {snake: sim-snake, force_sensor: FT12288, master: trakstar-1}
      tendons:                              # i2snake calibrate tendons      (device: snake)
        date: ...
        smoothing_velocity: 0.02            # v₀ of the inverse [rad/s]
        dofs:
          - {name: roll, backlash_rad: 0.031, backlash_std_rad: 0.0002, gain: 0.95,
             gain_std: 0.0003, offset_rad: 0.0, rms_residual_rad: 0.001}
      ft:                                   # i2snake calibrate ft           (device: force_sensor)
        date: ...
        bias: [fx, fy, fz, tx, ty, tz]      # [N, N·m]
        bias_std: [...]
        noise_std: [...]
        cal_file: ""                        # the ATI .cal used, if any
        gain_error: [...]                   # known-load check (empty if not run)
        max_crosstalk: 0.004
      master:                               # i2snake calibrate master       (device: master)
        date: ...
        T_monitor_tracker: [[...], [...], [...], [0, 0, 0, 1]]
        rms_m: 0.0004
        max_m: 0.0012
        rms_rad: 0.002
        max_rad: 0.003
        scale: 0.3
        scale_limits: [0.05, 1.0]
      homing:                               # i2snake calibrate home         (device: snake)
        date: ...
        method: hard_stop
        offsets: {roll: 0.012, ...}         # q_true = q_measured − offset [rad]
      payload:                              # i2snake calibrate payload (device: force_sensor)
        date: ...
        mass: 1.4                           # what hangs on the F/T sensor [kg]
        com: [0.004, -0.003, 0.09]          # its centre of mass, sensing frame [m]
        mass_std: 0.002
        com_std: [...]
        rms_force: 0.01                     # the fit's residuals [N, N·m]
        rms_torque: 0.0005
        poses: 7

A run writes only its own section, merged into the existing file: the file is written to a
temporary file in the same directory, read back through the schema, and renamed over the old
one (``os.replace``), so a failing run leaves the previous file byte-identical.
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
import yaml

from i2snake.calibration.deadband import GAIN_RANGE, MAX_BACKLASH, MAX_OFFSET
from i2snake.calibration.errors import DeviceMismatch
from i2snake.config.schema import from_dict, load_file, param, to_dict

log = logging.getLogger(__name__)

#: the simulated master's name, its device id in a calibration file
SIM_MASTER_NAME = "sim master"
#: how every simulated device's id begins ("sim snake motors", "sim F/T sensor", "sim master"):
#: a section measured on one was made in the simulator
SIM_DEVICE_PREFIX = "sim "


def made_in_the_simulator(calibration: Calibration) -> list[tuple[str, str]]:
    """``(section, device id)`` of each section of ``calibration`` measured on a simulated
    device: none of them describes a robot (refused before any of its devices opens)."""
    return [
        (sec, calibration.devices.get(SECTION_DEVICE[sec], ""))
        for sec in calibration.sections()
        if calibration.devices.get(SECTION_DEVICE[sec], "").startswith(SIM_DEVICE_PREFIX)
    ]


ROOT_KEY = "calibration"
#: Which device each section was measured on, and the command that makes it.
SECTION_DEVICE: dict[str, str] = {
    "tendons": "snake",
    "ft": "force_sensor",
    "master": "master",
    "homing": "snake",
    "payload": "force_sensor",
}
SECTION_COMMAND: dict[str, str] = {
    "tendons": "tendons",
    "ft": "ft",
    "master": "master",
    "homing": "home",
    "payload": "payload",
}

Six = tuple[float, float, float, float, float, float]
Row4 = tuple[float, float, float, float]


@dataclass(frozen=True, kw_only=True)
class DofEntry:
    """Identified deadband and gain of one tendon DOF."""

    name: str
    backlash_rad: float = param(unit="rad", ge=0.0, le=MAX_BACKLASH, doc="total play b")
    backlash_std_rad: float = param(0.0, unit="rad", ge=0.0)
    gain: float = param(
        ge=GAIN_RANGE[0], le=GAIN_RANGE[1], doc="joint angle per commanded angle once engaged"
    )
    gain_std: float = param(0.0, ge=0.0)
    offset_rad: float = param(0.0, unit="rad", ge=-MAX_OFFSET, le=MAX_OFFSET)
    rms_residual_rad: float = param(0.0, unit="rad", ge=0.0)


@dataclass(frozen=True, kw_only=True)
class TendonSection:
    """Result of ``i2snake calibrate tendons``."""

    date: str
    smoothing_velocity: float = param(0.02, unit="rad/s", gt=0.0, doc="v0 of the inverse")
    dofs: list[DofEntry] = field(default_factory=list)

    def _problems(self) -> list[tuple[str, str]]:
        names = [d.name for d in self.dofs]
        if not names:
            return [("dofs", "expected at least one DOF")]
        dup = sorted({n for n in names if names.count(n) > 1})
        return [("dofs", f"each DOF once; {dup[0]!r} appears twice")] if dup else []

    def dof(self, name: str) -> DofEntry:
        """The entry of DOF ``name``."""
        for d in self.dofs:
            if d.name == name:
                return d
        from i2snake.errors import NameNotFound

        raise NameNotFound("calibrated DOF", name, [d.name for d in self.dofs])


@dataclass(frozen=True, kw_only=True)
class FTSection:
    """Result of ``i2snake calibrate ft``."""

    date: str
    bias: Six = param(unit="N, N·m")
    bias_std: Six = param((0.0,) * 6, unit="N, N·m", ge=0.0)
    noise_std: Six = param((0.0,) * 6, unit="N, N·m", ge=0.0)
    cal_file: str = ""
    gain_error: tuple[float, ...] = ()
    max_crosstalk: float | None = param(None, ge=0.0)

    def _problems(self) -> list[tuple[str, str]]:
        if self.gain_error and len(self.gain_error) != 6:
            return [("gain_error", f"expected 6 values or none, got {len(self.gain_error)}")]
        return []


@dataclass(frozen=True, kw_only=True)
class MasterSection:
    """Result of ``i2snake calibrate master``."""

    date: str
    T_monitor_tracker: tuple[Row4, Row4, Row4, Row4]
    rms_m: float = param(0.0, unit="m", ge=0.0)
    max_m: float = param(0.0, unit="m", ge=0.0)
    rms_rad: float = param(0.0, unit="rad", ge=0.0)
    max_rad: float = param(0.0, unit="rad", ge=0.0)
    scale: float = param(0.3, gt=0.0, le=10.0, doc="motion scaling hand → target")
    scale_limits: tuple[float, float] = param((0.05, 1.0), gt=0.0, le=10.0)

    def _problems(self) -> list[tuple[str, str]]:
        T = np.array(self.T_monitor_tracker)
        R = T[:3, :3]
        if np.abs(R.T @ R - np.eye(3)).max() > 1e-6 or np.linalg.det(R) < 0:
            return [("T_monitor_tracker", "expected a rigid transform (rotation part orthonormal)")]
        if np.abs(T[3] - [0, 0, 0, 1]).max() > 1e-12:
            return [("T_monitor_tracker", "expected last row [0, 0, 0, 1]")]
        lo, hi = self.scale_limits
        if lo > hi:
            return [("scale_limits", f"expected min ≤ max, got [{lo:g}, {hi:g}]")]
        if not lo <= self.scale <= hi:
            return [("scale", f"expected a scale within [{lo:g}, {hi:g}], got {self.scale:g}")]
        return []

    @property
    def T(self) -> np.ndarray:
        """``T_monitor_tracker`` as a 4×4 array."""
        return np.array(self.T_monitor_tracker, dtype=float)


@dataclass(frozen=True, kw_only=True)
class HomingSection:
    """Result of ``i2snake calibrate home``."""

    date: str
    method: Literal["hard_stop", "index"] = "hard_stop"
    offsets: dict[str, float] = param(default_factory=dict, unit="rad")


@dataclass(frozen=True, kw_only=True)
class PayloadSection:
    """Result of ``i2snake calibrate payload``: what hangs on the F/T sensor."""

    date: str
    mass: float = param(unit="kg", ge=0.0, le=20.0)
    com: tuple[float, float, float] = param(unit="m", doc="centre of mass, F/T sensing frame")
    mass_std: float = param(0.0, unit="kg", ge=0.0)
    com_std: tuple[float, float, float] = param((0.0, 0.0, 0.0), unit="m", ge=0.0)
    rms_force: float = param(0.0, unit="N", ge=0.0, doc="the fit's residual")
    rms_torque: float = param(0.0, unit="N·m", ge=0.0)
    poses: int = param(0, ge=0)

    def _problems(self) -> list[tuple[str, str]]:
        if max(abs(c) for c in self.com) > 2.0:
            return [("com", f"expected a centre of mass within 2 m of the sensor, got {self.com}")]
        return []


@dataclass(frozen=True, kw_only=True)
class Calibration:
    """A calibration file."""

    version: Literal[1] = 1
    date: str = ""
    devices: dict[str, str] = field(default_factory=dict)
    tendons: TendonSection | None = None
    ft: FTSection | None = None
    master: MasterSection | None = None
    homing: HomingSection | None = None
    payload: PayloadSection | None = None

    def _problems(self) -> list[tuple[str, str]]:
        for sec, role in SECTION_DEVICE.items():
            if getattr(self, sec) is not None and role not in self.devices:
                return [("devices", f"expected the id of the {role} that '{sec}' was measured on")]
        return []

    def sections(self) -> list[str]:
        """Names of the sections present."""
        return [s for s in SECTION_DEVICE if getattr(self, s) is not None]


# ---------------------------------------------------------------------------------------------


def load_calibration(path: str | Path) -> Calibration:
    """Load and validate a calibration file (one-line :class:`ConfigError` on any problem)."""
    return load_file(Calibration, path, root_key=ROOT_KEY)


def check_devices(
    calibration: Calibration,
    configured: Mapping[str, str],
    source: str = "calibration",
    sections: Sequence[str] | None = None,
) -> None:
    """Refuse a calibration made on other devices than the configured ones.

    Args:
        calibration: The loaded file.
        configured: Role → device id of the devices in use (e.g. from
            :func:`i2snake.calibration.procedures.device_ids`).
        source: Name of the file (for the message).
        sections: The sections the caller takes (default: every one in the file); one it
            does not take is not checked (teleoperation tares the F/T sensor itself: an
            ``ft`` section of another sensor is no reason to refuse the file's tendons).

    Raises:
        DeviceMismatch: one line naming the role, both ids and the command to re-run.
    """
    for sec in calibration.sections():
        if sections is not None and sec not in sections:
            continue
        role = SECTION_DEVICE[sec]
        have, want = calibration.devices.get(role), configured.get(role)
        if want is not None and have != want:
            raise DeviceMismatch(
                f"{source}: '{sec}' was calibrated on {role} {have!r}, but the configured "
                f"{role} is {want!r}; run `i2snake calibrate {SECTION_COMMAND[sec]}` for it"
            )


def load_for_devices(
    path: str | Path, configured: Mapping[str, str], sections: Sequence[str] | None = None
) -> Calibration:
    """Load a calibration file and refuse it unless it was made on the configured devices
    (``sections``: only those the caller takes, as for :func:`check_devices`).

    What teleoperation calls at start-up, e.g.
    ``load_for_devices(path, device_ids(snake=acts, force_sensor=ft, master=m))``; then
    ``DeadbandCompensator.from_tendons(calib.tendons, acts.joint_names)``.
    """
    calib = load_calibration(path)
    check_devices(calib, configured, str(path), sections)
    return calib


def merge(existing: Calibration | None, update: Calibration) -> Calibration:
    """``existing`` with the sections of ``update`` replacing its own.

    A section of ``existing`` whose device has a different id in ``update`` is dropped (it
    was measured on a device no longer in use).
    """
    if existing is None:
        return update
    devices = dict(existing.devices)
    kept = {}
    for sec in existing.sections():
        role = SECTION_DEVICE[sec]
        if role in update.devices and update.devices[role] != existing.devices.get(role):
            log.warning("dropping section %r: it was measured on another %s", sec, role)
            continue
        kept[sec] = getattr(existing, sec)
    devices.update(update.devices)
    for sec in update.sections():
        kept[sec] = getattr(update, sec)
    roles = {SECTION_DEVICE[s] for s in kept}
    devices = {r: i for r, i in devices.items() if r in roles or r in update.devices}
    return Calibration(
        date=update.date or existing.date,
        devices=devices,
        **{s: kept.get(s) for s in SECTION_DEVICE},
    )


def _plain(obj):
    if isinstance(obj, dict):
        return {k: _plain(v) for k, v in obj.items() if v is not None}
    if isinstance(obj, list | tuple):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.floating | float):
        return float(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    return obj


def dumps(calibration: Calibration) -> str:
    """The YAML text of a calibration."""
    body = _plain(to_dict(calibration))
    header = (
        "# i2snake calibration file (written by `i2snake calibrate`; SI units: rad, m, N, N·m).\n"
        "# q_true = q_measured - homing offset; teleop commands u = (x_d - offset)/gain\n"
        "#   + (backlash/2)·tanh(xdot_d/smoothing_velocity) per tendon DOF.\n"
    )
    return header + yaml.safe_dump({ROOT_KEY: body}, sort_keys=False, width=100)


def _mode_for(path: Path) -> int:
    try:
        return path.stat().st_mode & 0o7777
    except FileNotFoundError:
        umask = os.umask(0)
        os.umask(umask)
        return 0o666 & ~umask


def save_calibration(path: str | Path, calibration: Calibration) -> Path:
    """Write ``calibration`` to ``path`` atomically (temp file, read back, rename).

    If anything fails, the previous file at ``path`` is left untouched.
    """
    path = Path(path)
    # validate what we are about to write, through the same loader teleop will use
    from_dict(Calibration, yaml.safe_load(dumps(calibration))[ROOT_KEY], str(path), ROOT_KEY)
    text = dumps(calibration)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        # mkstemp makes the file 0600: give it the old file's mode, or a new file's (umask)
        os.chmod(tmp, _mode_for(path))
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        load_calibration(tmp)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    return path


def update_calibration(path: str | Path, update: Calibration) -> Calibration:
    """Merge ``update`` into the file at ``path`` (created if missing) and write it atomically.

    An existing file that does not load is an error (nothing is overwritten).
    """
    path = Path(path)
    existing = load_calibration(path) if path.exists() else None
    merged = merge(existing, update)
    save_calibration(path, merged)
    return merged


def finite(x: float, undetermined: float = 1e9) -> float:
    """``x`` as a float; an undetermined (∞/NaN) uncertainty is stored as ``undetermined``
    (YAML numbers of the schema must be finite)."""
    x = float(x)
    return x if math.isfinite(x) else undetermined
