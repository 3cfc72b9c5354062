"""USB foot pedals as an input device (evdev key events) implementing ``Pedals``.

Keyboard-emulating foot switches (and HID "joystick" pedals) report ``EV_KEY`` events: value
1 pressed, 0 released, 2 auto-repeat (``research/hardware_protocols.md`` §5).  The key map of
the configuration (``pedals.keys``: pedal → key name) says which key is which pedal.  A pedal is
held from its press to its release; a lost device (read error) releases all pedals: the pedals
are dead-man switches, the modes only run while one is held.

The events come from an *event source* with ``poll() -> list[InputEvent]`` (non-blocking):
:class:`EvdevSource` reads a ``/dev/input/event*`` device through python-evdev (``hw`` extra,
Linux); :class:`QueueEventSource` is fed by code (tests, the emulated platform, a keyboard
bridge).  The keyboard stays the fallback: the simulator's keyboard pedals need no device.
"""

from __future__ import annotations

import collections
import logging
import threading
import time
from dataclasses import dataclass

from i2snake.drivers._optional import require
from i2snake.drivers.pedals.keys import EV_KEY, KEY_DOWN, KEY_HOLD, KEY_UP, key_code

from i2snake.backends.base import DeviceFault, Pedal, Pedals, PedalState
from i2snake.config.hardware import PedalsConfig

log = logging.getLogger(__name__)

PEDAL_OF_NAME = {p.value: p for p in Pedal}


@dataclass(frozen=True)
class InputEvent:
    """One input event (the fields of ``struct input_event``); ``t`` on time.monotonic [s]."""

    t: float
    type: int
    code: int
    value: int


class DeviceLost(Exception):
    """The input device went away (unplugged, permission lost)."""


class QueueEventSource:
    """An event source fed by code: :meth:`press`, :meth:`release`, :meth:`push`."""

    def __init__(self) -> None:
        self._q: collections.deque[InputEvent] = collections.deque()
        self._lock = threading.Lock()
        self.lost = False

    def push(self, event: InputEvent) -> None:
        """Queue any event."""
        with self._lock:
            self._q.append(event)

    def press(self, code: int) -> None:
        """Key ``code`` goes down."""
        self.push(InputEvent(time.monotonic(), EV_KEY, code, KEY_DOWN))

    def release(self, code: int) -> None:
        """Key ``code`` goes up."""
        self.push(InputEvent(time.monotonic(), EV_KEY, code, KEY_UP))

    def poll(self) -> list[InputEvent]:
        """Every queued event (raises :class:`DeviceLost` once :attr:`lost` is set)."""
        if self.lost:
            raise DeviceLost("event source marked lost")
        with self._lock:
            out = list(self._q)
            self._q.clear()
        return out

    def close(self) -> None:
        """Nothing to release."""


class EvdevSource:
    """Events of a Linux input device through python-evdev (needs ``pip install 'i2snake[hw]'``).

    Args:
        device: ``/dev/input/eventN``, or the device name to look for (e.g.
            ``"PCsensor FootSwitch Keyboard"``).
        grab: Take the device exclusively (its keys are not typed into other windows).
    """

    def __init__(self, device: str, grab: bool = True) -> None:
        evdev = require("evdev")
        path = device
        if not device.startswith("/dev/"):
            found = [p for p in evdev.list_devices() if evdev.InputDevice(p).name == device]
            if not found:
                raise DeviceFault(
                    f"no input device named {device!r} (check permissions on /dev/input)"
                )
            path = found[0]
        try:
            self._dev = evdev.InputDevice(path)
            if grab:
                self._dev.grab()
        except OSError as exc:
            raise DeviceFault(f"cannot open input device {path}: {exc.strerror}") from None
        self._offset = time.monotonic() - time.time()

    def poll(self) -> list[InputEvent]:
        """Events read since the last poll."""
        out = []
        try:
            while True:
                e = self._dev.read_one()
                if e is None:
                    return out
                out.append(InputEvent(e.timestamp() + self._offset, e.type, e.code, e.value))
        except OSError as exc:
            raise DeviceLost(str(exc)) from None

    def close(self) -> None:
        """Ungrab and close."""
        try:
            self._dev.close()
        except OSError:
            pass


class EvdevPedals(Pedals):
    """The three foot pedals from key events.

    Args:
        name: Device name.
        cfg: Key map (and device for the default source).
        source: The event source (default: :class:`EvdevSource` on ``cfg.device``).
    """

    def __init__(self, name: str, cfg: PedalsConfig, source: object | None = None) -> None:
        super().__init__(name)
        self.codes = {key_code(k, key=f"keys.{p}"): PEDAL_OF_NAME[p] for p, k in cfg.keys.items()}
        if source is None:
            if not cfg.device:
                raise DeviceFault(f"{name}: no pedal device configured (pedals.device)")
            source = EvdevSource(cfg.device, cfg.grab)
        self.source = source
        self._held: set[Pedal] = set()
        self._t = time.monotonic()
        self.lost = False
        self.ignored = 0  #: events of other types or keys

    def now(self) -> float:
        """Monotonic host time [s]."""
        return time.monotonic()

    def _read(self) -> PedalState:
        try:
            events = self.source.poll()
        except DeviceLost as exc:
            if not self.lost:
                log.error("%s: pedal device lost (%s): all pedals released", self.name, exc)
            self.lost = True
            self._held.clear()
            events = []
        for e in events:
            pedal = self.codes.get(e.code) if e.type == EV_KEY else None
            if pedal is None:
                self.ignored += 1
                continue
            if e.value in (KEY_DOWN, KEY_HOLD):
                self._held.add(pedal)
            elif e.value == KEY_UP:
                self._held.discard(pedal)
            else:
                self.ignored += 1
        # the state is current as of this poll (no event = nothing changed)
        self._t = time.monotonic()
        return PedalState(self._t, frozenset(self._held))

    def _close(self) -> None:
        self._held.clear()
        self.source.close()
