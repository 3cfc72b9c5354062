"""The Net F/T emulator in a process of its own, as the real box is a device of its own.

Net F/T records carry no time stamp: the driver times record ``n`` ``t₀ + n/rdt_rate``, so a
record sent late *is* old to it, as it should be for a real box.  An emulator thread in the
driver's own process shares its interpreter lock with some thirty others (the whole emulated
platform) and can be held off for tens of milliseconds; its records then come late, and stale,
for a reason no real box has.  :class:`NetFtEmulatorProcess` runs the same
:class:`~i2snake.drivers.ati.emulator.NetFtEmulator` in a child process (``python -m`` this
module: no fork of a threaded parent, and unlike ``multiprocessing``'s spawn no re-run of the
parent's main script), so only the operating system's scheduler stands between it and its
1 kHz of datagrams.

The load crosses as six doubles in a shared memory-mapped file under a sequence lock
(``set_wrench`` is called every control tick; a pipe round trip there would cost the loop more
than the lock does), the faults (:meth:`~NetFtEmulatorProcess.set_status`, ``drop``,
``stall``, ``send_raw``) and the counters as JSON lines over the child's stdin and stdout.  The
child exits when the parent closes it or its stdin (the parent died).
"""

from __future__ import annotations

import json
import mmap
import os
import select
import signal
import struct
import subprocess
import sys
import tempfile
import threading
import time
from typing import Any

import numpy as np

from i2snake.backends.base import DeviceFault

START_TIMEOUT = 30.0  #: [s] for the child to import and bind (a loaded CI machine: seconds)
_LAYOUT = struct.Struct("<q6d")  # version (odd while the parent writes), fx fy fz tx ty tz
COUNTERS = ("sent", "datagrams", "skipped", "requests", "malformed")


def _child(path: str) -> None:
    """The child: the emulator (its arguments on stdin's first line), its load from the file
    ``path``, commands on stdin, answers on stdout."""
    from i2snake.drivers.ati.emulator import NetFtEmulator

    with open(path, "r+b") as f:
        shared = mmap.mmap(f.fileno(), _LAYOUT.size)
    try:  # both ends have it mapped: nothing need stay on disk, whoever ends first or how
        os.unlink(path)
    except OSError:
        pass

    class _Synced(NetFtEmulator):
        _version = 0

        def _records(self, n: int) -> bytes:
            v, *w = _LAYOUT.unpack_from(shared)
            if v != self._version and not v & 1 and _LAYOUT.unpack_from(shared)[0] == v:
                self._version = v  # (the version read again: nothing rewritten meanwhile)
                self.set_wrench(w[:3], w[3:])
            return super()._records(n)

    def answer(kind: str, value: Any) -> None:
        try:
            sys.stdout.write(json.dumps([kind, value]) + "\n")
            sys.stdout.flush()
        except (BrokenPipeError, OSError):  # the parent is gone: nobody to tell
            pass

    try:
        emu = _Synced(**json.loads(sys.stdin.readline()))
    except Exception as exc:  # (a port in use, bad arguments): the parent raises it
        answer("error", f"{type(exc).__name__}: {exc}")
        return
    answer("address", list(emu.address))
    try:
        for line in sys.stdin:  # (EOF: the parent closed it or is gone)
            cmd, arg = json.loads(line)
            if cmd == "close":
                break
            if cmd == "get":
                answer("value", {k: getattr(emu, k) for k in COUNTERS})
            elif cmd == "send_raw":
                emu.send_raw(bytes.fromhex(arg))
            elif cmd in ("set_status", "drop", "stall"):
                getattr(emu, cmd)(arg)
    finally:
        emu.close()
        answer("closed", None)


class NetFtEmulatorProcess:
    """A :class:`~i2snake.drivers.ati.emulator.NetFtEmulator` in a child process.

    Takes the emulator's (keyword) arguments.  Its :attr:`address`, :meth:`set_wrench`,
    :meth:`set_status`, :meth:`drop`, :meth:`stall`, :meth:`send_raw` and :meth:`close` are
    the emulator's; the counters are read with :meth:`counters`.

    Raises:
        DeviceFault: The child did not start (its error, or nothing within
            :data:`START_TIMEOUT`).
    """

    def __init__(self, **kwargs: Any) -> None:
        fd, self._path = tempfile.mkstemp(prefix="i2snake-netft-", suffix=".load")
        try:
            os.write(fd, bytes(_LAYOUT.size))
            self._shared = mmap.mmap(fd, _LAYOUT.size)
        finally:
            os.close(fd)
        self._version = 0
        self._lock = threading.Lock()  # one exchange with the child at a time
        self._closed = False
        self._proc = subprocess.Popen(
            [sys.executable, "-m", __name__, self._path],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
            bufsize=1,
            # (not the caller's directory: a source checkout there would shadow the package)
            cwd=tempfile.gettempdir(),
        )
        try:
            self._proc.stdin.write(json.dumps(kwargs) + "\n")
            self._proc.stdin.flush()
            reply = self._answer(START_TIMEOUT)
        except BaseException:  # (Ctrl-C while it starts: no child and no load file left)
            self._end()
            raise
        if reply is None or reply[0] != "address":
            why = reply[1] if reply else f"no answer within {START_TIMEOUT:g} s"
            self._end()
            raise DeviceFault(f"Net F/T emulator process did not start: {why}")
        self.address: tuple[str, int] = (str(reply[1][0]), int(reply[1][1]))  #: (host, port)

    def _answer(self, timeout: float) -> list | None:
        """The child's next answer, or None (none within ``timeout``, or the child ended)."""
        out = self._proc.stdout
        ready, _, _ = select.select([out], [], [], timeout)
        line = out.readline() if ready else ""
        return json.loads(line) if line else None

    def set_wrench(self, force: Any, torque: Any) -> None:
        """The load on the sensor [N], [N·m] (records the child makes after it carry it; after
        :meth:`close`, none: a load on a box that is off goes nowhere)."""
        if self._closed:
            return
        w = np.concatenate([np.asarray(force, float).ravel(), np.asarray(torque, float).ravel()])
        if w.shape != (6,):
            raise ValueError(f"force and torque need 3 components each, got {w.size} in all")
        v = self._version
        try:
            struct.pack_into("<q", self._shared, 0, v + 1)  # odd: writing
            _LAYOUT.pack_into(self._shared, 0, v + 1, *w.tolist())
            struct.pack_into("<q", self._shared, 0, v + 2)
        except (ValueError, TypeError):  # closed meanwhile (another thread)
            if not self._closed:
                raise
            return
        self._version = v + 2

    def _send(self, cmd: str, arg: Any) -> None:
        if self._closed:
            raise DeviceFault("Net F/T emulator process is closed")
        try:
            self._proc.stdin.write(json.dumps([cmd, arg]) + "\n")
            self._proc.stdin.flush()
        except (BrokenPipeError, OSError) as exc:
            raise DeviceFault(f"Net F/T emulator process ended: {exc}") from exc

    def set_status(self, status: int) -> None:
        """The status word the box reports (0 = healthy)."""
        with self._lock:
            self._send("set_status", int(status))

    def drop(self, n: int) -> None:
        """Lose the next ``n`` records on the wire."""
        with self._lock:
            self._send("drop", int(n))

    def stall(self, seconds: float) -> None:
        """Send nothing for ``seconds``, then the backlog at once."""
        with self._lock:
            self._send("stall", float(seconds))

    def send_raw(self, data: bytes) -> None:
        """Send arbitrary bytes to the streaming client."""
        with self._lock:
            self._send("send_raw", bytes(data).hex())

    def counters(self) -> dict[str, int]:
        """The emulator's counters: records ``sent``, ``datagrams``, records ``skipped`` (it fell
        behind), RDT ``requests``, ``malformed`` requests."""
        with self._lock:
            self._send("get", None)
            reply = self._answer(5.0)
        if reply is None or reply[0] != "value":
            raise DeviceFault("Net F/T emulator process: no answer within 5 s")
        return {k: int(v) for k, v in reply[1].items()}

    def close(self) -> None:
        """Stop the emulator and its process.  Idempotent."""
        with self._lock:
            if self._closed:
                return
            try:
                self._send("close", None)
                deadline = time.monotonic() + 5.0
                while (r := self._answer(max(deadline - time.monotonic(), 0.0))) is not None:
                    if r[0] == "closed":
                        break
            except (DeviceFault, ValueError):
                pass
            self._closed = True
            self._end()

    def _end(self) -> None:
        try:
            self._proc.stdin.close()
        except OSError:
            pass
        try:
            self._proc.wait(timeout=5.0)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            self._proc.wait(timeout=5.0)
        self._proc.stdout.close()
        self._shared.close()
        try:
            os.unlink(self._path)
        except OSError:
            pass

    def __enter__(self) -> NetFtEmulatorProcess:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


if __name__ == "__main__":
    # Ctrl-C at a terminal reaches the whole foreground group: the parent stops the child (or
    # the child ends when its stdin closes); a KeyboardInterrupt here printed a traceback
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _child(sys.argv[1])
