"""Small helpers shared by the streaming drivers: UDP addresses and sequence counters (Net F/T,
FRI), and the times of samples a device takes at a known rate (Net F/T, NI-DAQ)."""

from __future__ import annotations

import logging
import math
import socket

from i2snake.backends.base import DeviceFault

log = logging.getLogger(__name__)


def resolve_udp(name: str, host: str, port: int) -> tuple[str, int]:
    """``(IPv4 address, port)`` of ``host``: what ``recvfrom`` reports as the sender.

    The drivers accept datagrams only from their device; a host name in the configuration
    (``localhost``, ``ft-sensor.lab``) must be compared as the address it resolves to.
    """
    try:
        info = socket.getaddrinfo(host, port, socket.AF_INET, socket.SOCK_DGRAM)
    except (OSError, UnicodeError) as exc:
        raise DeviceFault(f"{name}: cannot resolve host {host!r}: {exc}") from exc
    addr, p = info[0][4][:2]
    return str(addr), int(p)


class SequenceFollower:
    """The 32-bit sequence counter of a UDP stream (FRI monitoring, Net F/T RDT records).

    :meth:`accept` takes each received counter: the next one, or one further ahead by at most
    ``max_gap`` (the ones between were lost), is accepted; a repeated or older one (UDP may
    reorder) or a wilder jump is dropped — until ``resync_after`` in a row say the device's
    counter restarted, and the stream is followed from there.  One bogus counter far ahead
    must not make every real datagram after it look old.

    The counts go to ``stats`` (any object with ``lost``, ``out_of_order`` and ``resyncs``).
    """

    def __init__(self, stats: object, max_gap: int, resync_after: int) -> None:
        self.stats = stats
        self.max_gap = max_gap
        self.resync_after = resync_after
        self.last: int | None = None
        self._rejected = 0  # dropped in a row

    def accept(self, seq: int) -> int:
        """The gap to the last accepted counter (1: in order; for the first, 1), or 0: drop."""
        gap = 1
        if self.last is not None:
            gap = (seq - self.last) & 0xFFFFFFFF
            if gap == 0 or gap > self.max_gap:
                self._rejected += 1
                if self._rejected < self.resync_after:
                    self.stats.out_of_order += 1
                    return 0
                self.stats.resyncs += 1
                gap = 1
            self.stats.lost += gap - 1
        self._rejected = 0
        self.last = seq
        return gap


class StreamClock:
    """The times of a device's samples, which it takes on its own clock at a known rate but
    does not stamp (Net F/T RDT records, NI-DAQ sample blocks).

    Sample ``n`` of the stream was taken at ``offset + n/rate``; ``offset`` is the earliest any
    sample could have been taken: the lowest ``t_arrival − n/rate`` seen (the sample that met
    the least delay), allowed to creep later by ``drift`` [s/s] (the two clocks' drift).  So
    samples that arrive together, or late (a stalled thread or link), keep their times and
    spacing — late samples are old samples.  Only if every arrival for ``window`` [s] comes
    more than ``max_lag`` behind its time (``rate`` is not the device's) is the offset
    re-anchored on the arrivals (``stats.clock_resets``; logged once, naming ``setting``).
    Times never decrease: a sample the offset's fall would put before the previous one is
    put just after it.

    Args:
        name: Device name (messages).
        rate: The device's sample rate [Hz].
        max_lag: See above [s].
        stats: Any object with a ``clock_resets`` counter.
        setting: The configuration key of ``rate`` (messages).
    """

    def __init__(
        self,
        name: str,
        rate: float,
        max_lag: float,
        stats: object,
        setting: str,
        *,
        drift: float = 1e-3,
        window: float = 0.5,
    ) -> None:
        self.name, self.period, self.max_lag, self.stats = name, 1.0 / rate, max_lag, stats
        self.setting, self.rate, self.drift, self.window = setting, rate, drift, window
        self.offset: float | None = None  # None: a new stream, anchored by its first arrival
        self._n_last = 0  # the newest sample's n at the last arrival
        self._t_last = -math.inf  # the last time handed out [s]
        self._lag_since = -math.inf  # arrival time the current lag window began [s]
        self._lag_min = math.inf  # the least lag in it [s]
        self._warned = False

    def restart(self) -> None:
        """A new stream (the device restarted its counter): a new origin."""
        self.offset = None

    def arrival(self, n_newest: int, t_arrival: float) -> None:
        """Samples up to ``n_newest`` arrived at ``t_arrival`` [s] (host clock)."""
        T = self.period
        earliest = t_arrival - n_newest * T  # the offset if the newest met no delay
        if self.offset is None:
            self.offset = earliest
            self._lag_since, self._lag_min = t_arrival, math.inf
        else:  # the lowest seen, creeping by the clocks' drift since the last arrival
            creep = self.drift * max(n_newest - self._n_last, 0) * T
            self.offset = min(self.offset + creep, earliest)
            self._lag_min = min(self._lag_min, earliest - self.offset)
            if t_arrival - self._lag_since >= self.window:
                if self._lag_min > self.max_lag:  # every sample late: re-anchor
                    self.offset = earliest
                    self.stats.clock_resets += 1
                    if not self._warned:
                        self._warned = True
                        log.warning(
                            "%s: every sample for %g s came %.1f ms or more behind its time at "
                            "%g Hz: is %s the device's rate? (times re-anchored)",
                            self.name,
                            self.window,
                            self._lag_min * 1e3,
                            self.rate,
                            self.setting,
                        )
                self._lag_since, self._lag_min = t_arrival, math.inf
        self._n_last = n_newest

    def time(self, n: int) -> float:
        """The time of sample ``n`` [s] (after its :meth:`arrival`), increasing."""
        t = self.offset + n * self.period  # (≤ its arrival: the offset is at most `earliest`)
        if t <= self._t_last:
            t = math.nextafter(self._t_last, math.inf)
        self._t_last = t
        return t
