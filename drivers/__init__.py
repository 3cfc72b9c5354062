"""Real-hardware backends and their device emulators (installed as ``i2snake.drivers``).

Each driver is a pure codec (bytes ↔ dataclasses, unit conversion at the edge with named
constants) plus an injected transport (a python-can bus, a UDP/TCP socket), and implements a
role of :mod:`i2snake.backends.base`:

=====================  ==========================================  =============================
role                   driver                                      emulator
=====================  ==========================================  =============================
``JointActuators``     :class:`~i2snake.drivers.epos2.Epos2Axes`   :class:`~i2snake.drivers.epos2.Epos2Emulator`
``Arm``                :class:`~i2snake.drivers.fri.FriArm`        :class:`~i2snake.drivers.fri.FriControllerEmulator`
``ForceSensor``        :class:`~i2snake.drivers.ati.NetFtSensor`,  :class:`~i2snake.drivers.ati.NetFtEmulator`
                       :class:`~i2snake.drivers.ati.DaqForceSensor`
``Master``             :class:`~i2snake.drivers.igtl.IgtlMaster`   :class:`~i2snake.drivers.igtl.IgtlMasterEmulator`
``Pedals``             :class:`~i2snake.drivers.pedals.EvdevPedals` :class:`~i2snake.drivers.pedals.QueueEventSource`
=====================  ==========================================  =============================

:func:`i2snake.drivers.emulated.start_emulated_platform` starts every emulator and returns a
:class:`~i2snake.backends.base.BackendSet` of real drivers pointed at them.

Optional libraries (python-can, canopen, pyigtl, evdev, nidaqmx) are imported when a driver is
built; a missing one is a one-line :class:`MissingDependency` saying what to install.
"""

from i2snake.drivers._optional import MissingDependency, require

__all__ = ["MissingDependency", "require"]
