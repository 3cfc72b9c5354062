"""The pedals' key codes: :mod:`i2snake.config.keys` (a plain table, shared with the
hardware file's check)."""

from i2snake.config.keys import (  # noqa: F401
    EV_KEY,
    EV_MSC,
    EV_SYN,
    KEY_CODES,
    KEY_DOWN,
    KEY_HOLD,
    KEY_UP,
    find_key_code,
    key_code,
)
