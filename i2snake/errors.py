"""One exception tree for the whole package.

Every error carries the numbers that explain it, and its message is one line that a user can
act on. Only the CLI turns these into exit codes (see ``i2snake/cli``).
"""

from __future__ import annotations

from collections.abc import Iterable


class I2SnakeError(Exception):
    """Base class of every error raised on purpose by i2snake."""


class ConfigError(I2SnakeError):
    """A configuration file (YAML) is malformed or holds a value that is not allowed.

    Attributes:
        source: The file (or other origin) of the configuration.
        key: Dotted path of the offending key, e.g. ``snake.rolling_radius``.
        expected: What was expected there, in words.
    """

    def __init__(self, source: str, key: str, expected: str) -> None:
        self.source = source
        self.key = key
        self.expected = expected
        where = f"{source}: {key}" if key else source
        super().__init__(f"{where}: {expected}")


class NotWithinLimits(I2SnakeError):
    """A joint value lies outside its limits."""

    def __init__(self, joint: str, value: float, lower: float, upper: float) -> None:
        self.joint, self.value, self.lower, self.upper = joint, value, lower, upper
        super().__init__(
            f"joint {joint!r} = {value:.6g} is outside its limits [{lower:.6g}, {upper:.6g}]"
        )


class NameNotFound(I2SnakeError):
    """A frame, joint, scene or device name does not exist; the message lists the valid ones."""

    def __init__(self, kind: str, name: str, available: Iterable[str], hint: str = "") -> None:
        self.kind, self.name = kind, name
        self.available = sorted(available)
        more = f" ({hint})" if hint else ""
        super().__init__(f"unknown {kind} {name!r}; valid: {', '.join(self.available)}{more}")


class InvalidInput(I2SnakeError):
    """A value given to a function (not from a file) is malformed: wrong shape, NaN, etc."""
