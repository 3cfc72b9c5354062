"""Maxon EPOS2 drives over CANopen (canopen on python-can) and their emulator."""

from i2snake.drivers.epos2.driver import Epos2Axes, Epos2Stats
from i2snake.drivers.epos2.emulator import Epos2Emulator, MotorModel

__all__ = ["Epos2Axes", "Epos2Emulator", "Epos2Stats", "MotorModel"]
