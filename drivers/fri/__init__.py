"""The KUKA LBR iiwa over FRI (UDP) and a loopback emulator of its controller."""

from i2snake.drivers.fri.client import FriArm, FriStats
from i2snake.drivers.fri.emulator import FriControllerEmulator, controller_socket

__all__ = ["FriArm", "FriControllerEmulator", "FriStats", "controller_socket"]
