"""Pedals from evdev-style key events (synthetic events: no /dev/input needed)."""

from __future__ import annotations

import pytest
from i2snake.drivers.pedals import EV_KEY, EvdevPedals, InputEvent, QueueEventSource, key_code
from i2snake.drivers.pedals.keys import EV_MSC, EV_SYN, KEY_HOLD

from i2snake.backends.base import DeviceFault, Pedal
from i2snake.config.hardware import PedalsConfig
from i2snake.errors import ConfigError
from i2snake.testing import check_backend

# codes from linux/input-event-codes.h
KEY_A, KEY_B, KEY_C, BTN_0, BTN_2 = 30, 48, 46, 0x100, 0x102


@pytest.fixture
def src() -> QueueEventSource:
    return QueueEventSource()


@pytest.fixture
def pedals(src) -> EvdevPedals:
    return EvdevPedals("pedals", PedalsConfig(), src)


def test_key_codes_match_the_kernel_header():
    assert [
        key_code(k) for k in ("KEY_A", "KEY_B", "KEY_C", "BTN_0", "BTN_2", "KEY_F13", "KEY_SPACE")
    ] == [KEY_A, KEY_B, KEY_C, BTN_0, BTN_2, 183, 57]
    assert key_code("0x101") == 0x101 and key_code("48") == 48
    with pytest.raises(ConfigError, match="unknown key name"):
        key_code("KEY_NOPE")


def test_passes_the_backend_contract(pedals, src):
    src.press(KEY_B)
    check_backend(pedals)
    assert pedals.closed


def test_press_hold_release(pedals, src):
    assert pedals.read().held == frozenset()
    src.press(KEY_A)
    src.press(KEY_C)
    assert pedals.read().held == {Pedal.GLOBAL, Pedal.NULLSPACE}
    src.push(InputEvent(0.0, EV_KEY, KEY_A, KEY_HOLD))  # auto-repeat keeps it held
    src.release(KEY_C)
    assert pedals.read().held == {Pedal.GLOBAL}
    assert pedals.read().held == {Pedal.GLOBAL}  # no event: nothing changes
    src.release(KEY_A)
    assert pedals.read().held == frozenset()


def test_other_events_and_keys_are_ignored(pedals, src):
    for e in (
        InputEvent(0.0, EV_SYN, 0, 0),
        InputEvent(0.0, EV_MSC, 4, 0x90001),
        InputEvent(0.0, EV_KEY, 99, 1),
        InputEvent(0.0, EV_KEY, KEY_B, 7),
    ):
        src.push(e)
    assert pedals.read().held == frozenset()
    assert pedals.ignored == 4


def test_lost_device_releases_every_pedal(pedals, src):
    src.press(KEY_B)
    assert pedals.read().held == {Pedal.TELEOP}
    src.lost = True
    assert pedals.read().held == frozenset()
    assert pedals.lost


def test_key_map_from_configuration(src):
    cfg = PedalsConfig(keys={"global": "BTN_0", "teleop": "BTN_1", "nullspace": "BTN_2"})
    p = EvdevPedals("pedals", cfg, src)
    src.press(BTN_2)
    src.press(KEY_A)  # a keyboard key: not a pedal in this map
    assert p.read().held == {Pedal.NULLSPACE}


def test_bad_key_maps_are_config_errors():
    from i2snake.config.schema import from_dict

    with pytest.raises(ConfigError, match="keys"):
        from_dict(
            PedalsConfig,
            {"keys": {"global": "KEY_A", "teleop": "KEY_A", "nullspace": "KEY_C"}},
            "hw.yaml",
        )
    with pytest.raises(ConfigError, match="keys"):
        from_dict(PedalsConfig, {"keys": {"global": "KEY_A", "teleop": "KEY_B"}}, "hw.yaml")


def test_no_device_configured_is_a_one_line_fault():
    with pytest.raises(DeviceFault, match="no pedal device configured"):
        EvdevPedals("pedals", PedalsConfig(device=""))
