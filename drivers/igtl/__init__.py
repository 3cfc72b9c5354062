"""The EM-tracked master over OpenIGTLink (PLUS Server, pyigtl) and a loopback emulator."""

from i2snake.drivers.igtl.emulator import IgtlMasterEmulator
from i2snake.drivers.igtl.master import IgtlMaster, IgtlStats, rotation_angle

__all__ = ["IgtlMaster", "IgtlMasterEmulator", "IgtlStats", "rotation_angle"]
