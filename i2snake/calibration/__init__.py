"""Calibration: identify what the hardware really does, save it, and compensate it.

Pure core (numpy + pinocchio; no clocks, sockets or threads):

* :mod:`~i2snake.calibration.deadband` — backlash (deadband) + gain model of one tendon DOF,
  the triangle sweep, the fit with uncertainties, and the smoothed inverse used by teleoperation;
* :mod:`~i2snake.calibration.registration` — tracker → monitor registration (Kabsch/Horn),
  pivot calibration;
* :mod:`~i2snake.calibration.ft` — force/torque bias with a rest check, axis check with known loads;
* :mod:`~i2snake.calibration.homing` — motor zero by hard stop (current threshold) or index;
* :mod:`~i2snake.calibration.files` — the calibration YAML (atomic write, schema load, device check);
* :mod:`~i2snake.calibration.sensors` — the ``PoseSensor`` role (tip pose or joint angles);
* :mod:`~i2snake.calibration.procedures` — the procedures over the backend roles, and
  ``CalibrationRig``, what the CLI needs from a sim or real backend;
* :mod:`~i2snake.calibration.compensation` — ``load_motor_compensation``: a calibration file →
  the runtime's ``motor_compensation`` hook (refuses files made on other devices);
* :mod:`~i2snake.calibration.fakes` — in-memory devices (truth in ``ground_truth_*``) for tests.

:mod:`~i2snake.calibration.plots` (matplotlib, imported lazily) is a face, used by the CLI.
"""

from i2snake.calibration.errors import (
    CalibrationDidNotConverge,
    CalibrationError,
    DeviceMismatch,
    NotAtRest,
)

__all__ = ["CalibrationDidNotConverge", "CalibrationError", "DeviceMismatch", "NotAtRest"]
