"""Real-hardware backends and their device emulators (installed as ``i2snake.drivers``).

Each driver is a pure codec (bytes ↔ dataclasses, unit conversion at the edge with named
constants) plus an injected transport (a python-can bus, a UDP/TCP socket), and implements a
role of :mod:`i2snake.backends.base`:

==================  ===================================  ===============================
role                driver                               emulator
==================  ===================================  ===============================
``JointActuators``  ``epos2.Epos2Axes``                  ``epos2.Epos2Emulator``
``Arm``             ``fri.FriArm``                       ``fri.FriControllerEmulator``
``ForceSensor``     ``ati.NetFtSensor``,                 ``ati.NetFtEmulator``
                    ``ati.DaqForceSensor``               (synthetic voltage sources)
``Master``          ``igtl.IgtlMaster``                  ``igtl.IgtlMasterEmulator``
``Pedals``          ``pedals.EvdevPedals``               ``pedals.QueueEventSource``
==================  ===================================  ===============================

:func:`i2snake.drivers.emulated.start_emulated_platform` starts every emulator and returns a
:class:`~i2snake.backends.base.BackendSet` of real drivers pointed at them.

Optional libraries (python-can, canopen, pyigtl, evdev, nidaqmx) are imported when a driver is
built; a missing one is a one-line :class:`MissingDependency` saying what to install.
"""

from i2snake.drivers._optional import MissingDependency, require

__all__ = ["MissingDependency", "require"]
