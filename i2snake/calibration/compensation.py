"""The tendon calibration in teleoperation: a calibration file → the motor-command hook.

The runtime computes the motor angles it wants, ``φ_d = M(q_d)`` through its motor map ``M``
(section angles → capstan angles), and hands them to ``motor_compensation(φ_d, dt)``
(:class:`~i2snake.runtime.teleop.TeleopRuntime`).  The calibration was identified with the
snake presented to the procedure as section-angle set-points through the same map
(``u`` → ``M(u)``), so its model is ``θ = g·p(u) + c`` in section angles.  The hook therefore
goes back to section angles, applies the smoothed inverse deadband there and maps forward::

    φ_command = M( (q_d − c)/g + (b/2)·tanh(q̇_d / v₀) ),   q_d = M⁻¹(φ_d).

For the diagonal capstan map ``φ = k·q`` this is the same inverse in motor units with
``b_φ = k·b`` (the sim's play ``P/R_c`` [rad of capstan]), ``c_φ = k·c`` and ``v₀,φ = k·v₀``.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from i2snake.calibration.deadband import DeadbandCompensator
from i2snake.calibration.errors import CalibrationError
from i2snake.calibration.files import SIM_MASTER_NAME, load_for_devices
from i2snake.calibration.procedures import device_ids
from i2snake.model.snake import ACTUATED

log = logging.getLogger(__name__)

MotorCompensation = Callable[[np.ndarray, float], np.ndarray]


def _configured(devices: Any) -> dict[str, str]:
    if isinstance(devices, Mapping):
        return {str(k): str(v) for k, v in devices.items()}
    return device_ids(
        snake=getattr(devices, "snake", None),
        force_sensor=getattr(devices, "force_sensor", None),
        master=getattr(devices, "master", None),
    )


def load_master_registration(
    path: str | Path | None, devices: Any
) -> tuple[np.ndarray, float] | None:
    """``(R_monitor_tracker, scale)`` of a calibration file's ``master`` section — the 3×3
    rotation and the motion scale stored with it (``calibrate master --scale``) — or ``None``
    without a file or without that section (the mapping then keeps its own).

    ``devices`` as for :func:`load_motor_compensation`; a file made on other devices is
    refused with :class:`DeviceMismatch` (one line, names the command to re-run).  One made on
    the simulator's master (:data:`~i2snake.calibration.files.SIM_MASTER_NAME`) registers the
    hidden tracker of its ``calibrate master`` rig, which no run's master (a script, the
    keyboard) looks through: ``None``, with a warning (taken, it turned the demo's insertion
    into the wall, tip 23 mm off, 2.4 N).  Only the rotation of the registration is used: the
    mapping is incremental (clutched), so the translation cancels.
    """
    if path is None or str(path) == "":
        return None
    calib = load_for_devices(path, _configured(devices), ("master",))
    if calib.master is None:
        return None
    if calib.devices.get("master") == SIM_MASTER_NAME:
        log.warning(
            "%s: its master registration was made on the simulator's master (its hidden "
            "tracker of `calibrate master`), which no run's master looks through: not applied",
            path,
        )
        return None
    return calib.master.T[:3, :3].copy(), float(calib.master.scale)


def load_payload(path: str | Path | None, devices: Any) -> tuple[float, np.ndarray] | None:
    """``(mass, com)`` of a calibration file's ``payload`` section (``i2snake calibrate
    payload``: what hangs on the F/T sensor, its centre of mass in the sensing frame), or
    ``None`` without a file or without that section (the runtime then takes the platform's
    ``mount.payload``).  A file made on another F/T sensor is refused (:class:`DeviceMismatch`,
    as for :func:`load_motor_compensation`)."""
    if path is None or str(path) == "":
        return None
    calib = load_for_devices(path, _configured(devices), ("payload",))
    if calib.payload is None:
        return None
    return float(calib.payload.mass), np.array(calib.payload.com, dtype=float)


def hardware_with_homing(hardware: Any, section: Any, source: str) -> Any:
    """``hardware`` with the snake axes' zero that ``i2snake calibrate home`` found: each
    named axis's ``offset`` (the joint angle at 0 qc) less the section's offset, so that the
    driver reads ``q_true = q_measured − offset``.

    An incremental encoder's count starts anew when its drive powers up: the offsets hold
    while the drives have stayed powered since ``calibrate home`` (the caller says so).

    Raises:
        CalibrationError: an offset for an axis the snake group does not have.
    """
    import dataclasses

    g = hardware.snake
    names = [a.name for a in g.axes]
    unknown = sorted(set(section.offsets) - set(names))
    if unknown:
        raise CalibrationError(
            f"{source}: homing has an offset for {unknown[0]!r}, which is no axis of the "
            f"hardware file's snake ({', '.join(names)})"
        )
    axes = [
        dataclasses.replace(a, offset=a.offset - float(section.offsets[a.name]))
        if a.name in section.offsets
        else a
        for a in g.axes
    ]
    return dataclasses.replace(hardware, snake=dataclasses.replace(g, axes=axes))


def load_motor_compensation(
    path: str | Path | None, devices: Any, motor_map: Any
) -> MotorCompensation | None:
    """The ``motor_compensation`` hook of a calibration file, or ``None`` without a file.

    Args:
        path: Calibration YAML (``i2snake calibrate tendons``); ``None`` or ``""``: none.
        devices: The configured devices: a :class:`~i2snake.backends.base.BackendSet` (its
            snake, force sensor and master ids are checked) or a role → device id mapping.
        motor_map: The runtime's section ↔ motor map (``motors_from_sections`` and
            ``sections_from_motors``), the one the calibration was made through.

    Raises:
        DeviceMismatch: the file was made on other devices (one line, names the command to
            re-run).
        CalibrationError: the file has no ``tendons`` section, or not every snake DOF.
        ConfigError: the file is not a valid calibration file.
    """
    if path is None or str(path) == "":
        return None
    calib = load_for_devices(path, _configured(devices), ("tendons",))
    if calib.tendons is None:
        raise CalibrationError(
            f"{path}: no 'tendons' section; run `i2snake calibrate tendons` to make one"
        )
    missing = [n for n in ACTUATED if n not in {d.name for d in calib.tendons.dofs}]
    if missing:
        raise CalibrationError(
            f"{path}: 'tendons' has no entry for DOF {missing[0]!r}; run "
            "`i2snake calibrate tendons` over all DOFs"
        )
    comp = DeadbandCompensator.from_tendons(calib.tendons, ACTUATED)

    def compensate(phi_desired: np.ndarray, dt: float) -> np.ndarray:
        q_d = motor_map.sections_from_motors(np.asarray(phi_desired, dtype=float))
        return np.asarray(motor_map.motors_from_sections(comp.step(q_d, dt)), dtype=float)

    compensate.compensator = comp  # type: ignore[attr-defined]
    return compensate
