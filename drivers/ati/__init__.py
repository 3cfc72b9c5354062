"""ATI force/torque sensing: Net F/T (RDT over UDP) with an emulator, and the DAQ path with the
ATI ``.cal`` calibration matrix."""

from i2snake.drivers.ati.cal import Calibration, load_calibration
from i2snake.drivers.ati.daq import DaqForceSensor, NiDaqVoltageSource
from i2snake.drivers.ati.emulator import NetFtEmulator
from i2snake.drivers.ati.netft import NetFtSensor, NetFtStats

__all__ = [
    "Calibration",
    "DaqForceSensor",
    "NetFtEmulator",
    "NetFtSensor",
    "NetFtStats",
    "NiDaqVoltageSource",
    "load_calibration",
]
