"""Errors of the calibration procedures (part of the one :class:`I2SnakeError` tree)."""

from __future__ import annotations

from i2snake.errors import I2SnakeError


class CalibrationError(I2SnakeError):
    """A calibration could not be identified or a calibration file does not apply.

    The message is one line that names what failed (the DOF, the axis, the device) and what to
    do about it.
    """


class CalibrationDidNotConverge(CalibrationError):
    """A fit failed for one degree of freedom (no motion measured, stuck, implausible values).

    Attributes:
        dof: Name of the DOF (or axis) whose fit failed.
    """

    def __init__(self, dof: str, why: str) -> None:
        self.dof = dof
        self.why = why
        super().__init__(f"DOF {dof!r}: {why}")


class NotAtRest(CalibrationError):
    """The force/torque samples taken for the bias show that the handle moved or was touched."""


class DeviceMismatch(CalibrationError):
    """A calibration file was made for other devices than the ones configured."""
