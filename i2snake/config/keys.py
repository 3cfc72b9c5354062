"""Linux input event codes used by the pedals (plain ints from linux/input-event-codes.h).

``evdev.ecodes`` has them all; this table lets the pedals work (and be tested) without evdev,
and the hardware file's key names be checked when it loads (:mod:`i2snake.config.hardware`).
A plain table: the pedal driver (:mod:`i2snake.drivers.pedals`) uses it from here.
"""

from __future__ import annotations

from i2snake.errors import ConfigError

EV_SYN = 0x00
EV_KEY = 0x01
EV_MSC = 0x04

KEY_UP = 0  #: event value: released
KEY_DOWN = 1  #: pressed
KEY_HOLD = 2  #: auto-repeat while held

_LETTERS = {
    "Q": 16,
    "W": 17,
    "E": 18,
    "R": 19,
    "T": 20,
    "Y": 21,
    "U": 22,
    "I": 23,
    "O": 24,
    "P": 25,
    "A": 30,
    "S": 31,
    "D": 32,
    "F": 33,
    "G": 34,
    "H": 35,
    "J": 36,
    "K": 37,
    "L": 38,
    "Z": 44,
    "X": 45,
    "C": 46,
    "V": 47,
    "B": 48,
    "N": 49,
    "M": 50,
}
KEY_CODES: dict[str, int] = {f"KEY_{k}": v for k, v in _LETTERS.items()}
KEY_CODES.update({f"KEY_{i}": 1 + i for i in range(1, 10)})  # KEY_1 = 2 … KEY_9 = 10
KEY_CODES.update(
    {
        "KEY_0": 11,
        "KEY_ESC": 1,
        "KEY_ENTER": 28,
        "KEY_SPACE": 57,
        "KEY_TAB": 15,
        "KEY_LEFTCTRL": 29,
        "KEY_LEFTSHIFT": 42,
        "KEY_LEFTALT": 56,
        "KEY_RIGHTCTRL": 97,
        "KEY_UP": 103,
        "KEY_LEFT": 105,
        "KEY_RIGHT": 106,
        "KEY_DOWN": 108,
        "KEY_PAGEUP": 104,
        "KEY_PAGEDOWN": 109,
    }
)
KEY_CODES.update({f"KEY_F{i}": 58 + i for i in range(1, 11)})  # F1 = 59 … F10 = 68
KEY_CODES.update({"KEY_F11": 87, "KEY_F12": 88})
KEY_CODES.update({f"KEY_F{i}": 183 + i - 13 for i in range(13, 25)})  # F13 = 183 … F24 = 194
KEY_CODES.update({f"BTN_{i}": 0x100 + i for i in range(10)})  # BTN_0 = 256 (HID "joystick" pedals)
KEY_CODES.update({"BTN_LEFT": 0x110, "BTN_RIGHT": 0x111, "BTN_MIDDLE": 0x112})


def find_key_code(name: str) -> int | None:
    """The code of key ``name`` (``KEY_B``, ``BTN_0``, or a number such as ``"48"``/``"0x100"``),
    or ``None`` if it names no key."""
    if name in KEY_CODES:
        return KEY_CODES[name]
    try:
        return int(name, 0)
    except ValueError:
        pass
    try:
        import evdev  # optional: knows every name (a table of names; no device is opened)

        code = evdev.ecodes.ecodes.get(name)
        if isinstance(code, int):
            return code
    except ImportError:
        pass
    return None


UNKNOWN_KEY = "unknown key name {!r} (use KEY_*, BTN_* or a number)"


def key_code(name: str, source: str = "<pedals>", key: str = "keys") -> int:
    """:func:`find_key_code`, or a :class:`ConfigError` naming ``source`` and ``key``."""
    code = find_key_code(name)
    if code is None:
        raise ConfigError(source, key, UNKNOWN_KEY.format(name))
    return code
