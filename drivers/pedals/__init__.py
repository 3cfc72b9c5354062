"""USB foot pedals as evdev key events (optional python-evdev) with a key map."""

from i2snake.drivers.pedals.device import (
    DeviceLost,
    EvdevPedals,
    EvdevSource,
    InputEvent,
    QueueEventSource,
)
from i2snake.drivers.pedals.keys import EV_KEY, KEY_CODES, key_code

__all__ = [
    "EV_KEY",
    "KEY_CODES",
    "DeviceLost",
    "EvdevPedals",
    "EvdevSource",
    "InputEvent",
    "QueueEventSource",
    "key_code",
]
