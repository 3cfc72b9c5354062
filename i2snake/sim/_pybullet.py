"""PyBullet, imported once, with its native console chatter kept off stdout.

PyBullet's C++ core prints to the process' stdout (URDF importer warnings on load, and the
like).  ``--json`` commands must print JSON alone on stdout, so those native
writes are redirected (file descriptor level): to stderr around connect and load, where a
warning may matter.  The import's one line ("pybullet build time: …", which PyBullet writes
to stderr) said nothing a user acts on but came with every command: it goes nowhere (``-vv``
logs the build's API version instead).
"""

from __future__ import annotations

import contextlib
import ctypes
import functools
import logging
import os
import struct
import sys
from collections.abc import Iterator

log = logging.getLogger(__name__)


def _flush_c_stdio() -> None:
    """Flush the C library's stdout buffer (PyBullet prints with printf)."""
    with contextlib.suppress(Exception):
        ctypes.CDLL(None).fflush(None)


@contextlib.contextmanager
def _redirect(fds: tuple[int, ...], to: int | None) -> Iterator[None]:
    """Send writes to the file descriptors ``fds`` (including from C code) to ``to``
    (None: nowhere)."""
    try:
        sys.stdout.flush()
        sys.stderr.flush()
        saved = [os.dup(fd) for fd in fds]
    except (OSError, ValueError):  # no real stdout (e.g. under a test runner capture)
        yield
        return
    sink = os.open(os.devnull, os.O_WRONLY) if to is None else to
    try:
        for fd in fds:
            os.dup2(sink, fd)
        yield
    finally:
        with contextlib.suppress(OSError, ValueError):
            sys.stdout.flush()
            sys.stderr.flush()
        _flush_c_stdio()
        for fd, copy in zip(fds, saved, strict=True):
            os.dup2(copy, fd)
            os.close(copy)
        if to is None:
            os.close(sink)


def stdout_to_stderr() -> contextlib.AbstractContextManager[None]:
    """Send writes to file descriptor 1 (including from C code) to file descriptor 2."""
    return _redirect((1,), 2)


with _redirect((1, 2), None):  # the build-time line, on stderr
    import pybullet as pb

log.debug("PyBullet API version %s", pb.getAPIVersion())


BULLET_BROADPHASE_MARGIN = 0.05
"""[m] Bullet's own slack around each box of its dynamic AABB tree (``gDbvtMargin``)."""


_ELF_SYMBOL = [
    ("name", "<u4"),
    ("info", "u1"),
    ("other", "u1"),
    ("shndx", "<u2"),
    ("value", "<u8"),
    ("size", "<u8"),
]


def _elf_symbols(path: str, names: set[str]) -> dict[str, tuple[int, int, int]]:
    """``{name: (value, size, type)}`` of the named symbols of a 64-bit little-endian ELF file
    (its ``.symtab`` and ``.dynsym``); empty for anything else."""
    import numpy as np

    with open(path, "rb") as f:
        data = f.read()
    if data[:4] != b"\x7fELF" or data[4] != 2 or data[5] != 1:
        return {}
    (shoff,) = struct.unpack_from("<Q", data, 0x28)
    shentsize, shnum = struct.unpack_from("<HH", data, 0x3A)
    sections = [
        struct.unpack_from("<IIQQQQIIQQ", data, shoff + i * shentsize) for i in range(shnum)
    ]
    out: dict[str, tuple[int, int, int]] = {}
    for sec in sections:
        if sec[1] not in (2, 11) or sec[9] != 24:  # SHT_SYMTAB, SHT_DYNSYM of Elf64_Sym
            continue
        str_off, str_size = sections[sec[6]][4], sections[sec[6]][5]
        table = np.frombuffer(data, dtype=_ELF_SYMBOL, count=sec[5] // 24, offset=sec[4])
        strings = data[str_off : str_off + str_size]
        for name in names - out.keys():
            at = strings.find(b"\0" + name.encode() + b"\0")
            hits = table[(table["name"] == at + 1) & (table["value"] != 0)] if at >= 0 else []
            if len(hits):
                out[name] = (
                    int(hits[0]["value"]),
                    int(hits[0]["size"]),
                    int(hits[0]["info"]) & 0xF,
                )
    return out


def _writable_mapping(path: str, address: int, size: int) -> bool:
    """Whether ``[address, address + size)`` lies in a writable mapping of ``path`` (Linux)."""
    real = os.path.realpath(path)
    try:
        with open("/proc/self/maps", encoding="utf-8") as f:
            for line in f:
                parts = line.split(maxsplit=5)
                if len(parts) < 6 or parts[5].strip() != real or "w" not in parts[1]:
                    continue
                lo, hi = (int(x, 16) for x in parts[0].split("-"))
                if lo <= address and address + size <= hi:
                    return True
    except OSError:
        pass
    return False


@functools.cache
def _broadphase_margin() -> ctypes.c_double | ctypes.c_float | None:
    """Bullet's ``gDbvtMargin`` inside PyBullet's module, or None where it cannot be found
    safely: its address is the module's load address (from an exported function) plus the
    symbol's offset, and must fall in a writable mapping of that same file."""
    path = pb.__file__
    try:
        sym = _elf_symbols(path, {"gDbvtMargin", "PyInit_pybullet"})
        value, size, kind = sym["gDbvtMargin"]
        init_value, _, init_kind = sym["PyInit_pybullet"]
        if kind != 1 or size not in (4, 8) or init_kind != 2:  # STT_OBJECT, STT_FUNC
            return None
        init = ctypes.cast(ctypes.CDLL(path).PyInit_pybullet, ctypes.c_void_p).value
        if init is None:
            return None
        address = init - init_value + value
        if not _writable_mapping(path, address, size):
            return None
        return (ctypes.c_double if size == 8 else ctypes.c_float).from_address(address)
    except (OSError, KeyError, ValueError, struct.error, AttributeError) as exc:
        log.debug("Bullet's broadphase margin is not reachable: %s", exc)
        return None


def broadphase_margin() -> float | None:
    """Bullet's broadphase margin [m] now (None where it cannot be read)."""
    var = _broadphase_margin()
    return None if var is None else float(var.value)


def set_broadphase_margin(value: float = BULLET_BROADPHASE_MARGIN) -> bool:
    """Set Bullet's broadphase margin [m]; returns whether it could be.

    PyBullet sets it to 0 whenever it creates a world (``createEmptyDynamicsWorld``), so a link
    that moves by any amount — the servo's rounding is enough — is re-inserted in the AABB tree
    and re-tested against every box in it, every step: about 50 µs of the platform's 1 kHz step.
    With Bullet's default 5 cm slack a box is re-inserted only after it has moved that far.
    The margin only decides which far-apart pairs the broad phase keeps; contacts come from the
    narrow phase, within the contact distance that the boxes already include, so the physics is
    the same (tested bit for bit).  The value is global to the process (one Bullet library).
    """
    var = _broadphase_margin()
    if var is None:
        return False
    var.value = float(value)
    return True


__all__ = [
    "BULLET_BROADPHASE_MARGIN",
    "broadphase_margin",
    "pb",
    "set_broadphase_margin",
    "stdout_to_stderr",
]
