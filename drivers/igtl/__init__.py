"""The EM-tracked master over OpenIGTLink (PLUS Server, pyigtl) and a loopback emulator."""

from i2snake.drivers.igtl.emulator import IgtlMasterEmulator, IgtlTransformEmulator
from i2snake.drivers.igtl.master import IgtlMaster, IgtlStats, rotation_angle
from i2snake.drivers.igtl.tip import IgtlTipSensor

__all__ = [
    "IgtlMaster",
    "IgtlMasterEmulator",
    "IgtlStats",
    "IgtlTipSensor",
    "IgtlTransformEmulator",
    "rotation_angle",
]
