"""Optional imports with a one-line remedy (``pip install 'i2snake[hw]'``)."""

from __future__ import annotations

import importlib
from types import ModuleType

from i2snake.errors import I2SnakeError

#: module → (distribution, extra)
_WHERE = {
    "can": ("python-can", "hw"),
    "canopen": ("canopen", "hw"),
    "pyigtl": ("pyigtl", "hw"),
    "evdev": ("evdev", "hw"),
    "nidaqmx": ("nidaqmx", "daq"),
}


class MissingDependency(I2SnakeError):
    """An optional library needed by a driver is not installed."""


def require(module: str) -> ModuleType:
    """Import ``module`` or raise :class:`MissingDependency` naming the extra to install."""
    try:
        return importlib.import_module(module)
    except ImportError:
        dist, extra = _WHERE.get(module, (module, "hw"))
        raise MissingDependency(
            f"the {dist!r} package is needed for this driver: pip install 'i2snake[{extra}]'"
        ) from None
