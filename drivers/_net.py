"""Small helpers shared by the streaming drivers: UDP addresses and sequence counters (Net F/T,
FRI), and the times of samples a device takes at a known rate (Net F/T, NI-DAQ)."""

from __future__ import annotations

import itertools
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
    spacing — late samples are old samples, however long the stall.

    The rate is checked, not trusted: in each ``window`` [s] of arrivals the least-delayed one
    is noted.  At the device's rate those points lie level, give or take the jitter of the
    least delay; at another rate they climb (the device is slower) or fall (faster) by the
    same fraction of the time in every window.  When ``checks`` window-to-window slopes in a
    row exceed ``tolerance`` [s/s], in one direction and within a factor of 1.5 of each other
    (a stall moves one point and the next slope back, a drift in the rate moves them all
    alike), :attr:`fault` says so, with the rate measured and ``setting``: the drivers raise it
    as a ``DeviceFault`` (the times are wrong, and a slower device's samples look ever older).
    (Between ``drift`` and ``tolerance`` — 0.1–0.2 % off, ten times a quartz clock's error —
    a slower device's samples age by up to 1 ms per second without a fault: ``max_age`` stops
    them.)
    Times never decrease: a sample the offset's fall would put before the previous one is put
    just after it.

    Args:
        name: Device name (messages).
        rate: The device's sample rate [Hz].
        setting: The configuration key of ``rate`` (messages).
        drift, window, tolerance, checks: See above.
    """

    def __init__(
        self,
        name: str,
        rate: float,
        setting: str,
        *,
        drift: float = 1e-3,
        window: float = 0.5,
        tolerance: float = 2e-3,
        checks: int = 3,
    ) -> None:
        self.name, self.period, self.setting, self.rate = name, 1.0 / rate, setting, rate
        self.drift, self.window, self.tolerance, self.checks = drift, window, tolerance, checks
        self.offset: float | None = None  # None: a new stream, anchored by its first arrival
        self.fault: str | None = None  #: set once the samples prove another rate (see above)
        self._n_last = 0  # the newest sample's n at the last arrival
        self._t_last = -math.inf  # the last time handed out [s]
        self._restart_window(-math.inf)

    def _restart_window(self, t_arrival: float) -> None:
        self._win_since = t_arrival  # arrival time the current window began [s]
        self._win_best: tuple[float, int, float] | None = None  # its least-delayed (a, n, t)
        self._points: list[tuple[float, int, float]] = []  # the windows' least-delayed (a, n, t)

    def restart(self) -> None:
        """A new stream (the device restarted its counter): a new origin."""
        self.offset = None
        self._restart_window(-math.inf)

    def arrival(self, n_newest: int, t_arrival: float) -> None:
        """Samples up to ``n_newest`` arrived at ``t_arrival`` [s] (host clock)."""
        T = self.period
        earliest = t_arrival - n_newest * T  # the offset if the newest met no delay
        if self.offset is None:
            self.offset = earliest
            self._win_since = t_arrival
        else:  # the lowest seen, creeping by the clocks' drift since the last arrival
            creep = self.drift * max(n_newest - self._n_last, 0) * T
            self.offset = min(self.offset + creep, earliest)
        self._n_last = n_newest
        best = self._win_best
        if best is None or earliest < best[0]:
            self._win_best = best = (earliest, n_newest, t_arrival)
        if t_arrival - self._win_since >= self.window:
            self._win_since, self._win_best = t_arrival, None
            self._points.append(best)
            del self._points[: -(self.checks + 1)]
            if self.fault is None and len(self._points) == self.checks + 1:
                self._check_rate()

    def _check_rate(self) -> None:
        p = self._points
        slopes = [
            (b[0] - a[0]) / ((b[1] - a[1]) * self.period) if b[1] > a[1] else 0.0
            for a, b in itertools.pairwise(p)
        ]
        mags = [abs(x) for x in slopes]
        one_way = all(x > 0 for x in slopes) or all(x < 0 for x in slopes)
        if one_way and min(mags) > self.tolerance and max(mags) <= 1.5 * min(mags):
            span = p[-1][2] - p[0][2]  # [s] of arrivals
            measured = (p[-1][1] - p[0][1]) / span
            behind = (p[-1][0] - p[0][0]) / span  # [s/s] the times fall behind real time
            self.fault = (
                f"{self.name}: samples arrive at {measured:.6g} Hz, not the {self.rate:g} Hz "
                f"of {self.setting} (timed at that rate they would "
                f"{'fall behind' if behind > 0 else 'run ahead'} by {abs(behind) * 1e3:.3g} ms "
                f"per second): set {self.setting} to the device's rate"
            )
            log.error("%s", self.fault)

    def time(self, n: int) -> float:
        """The time of sample ``n`` [s] (after its :meth:`arrival`), increasing."""
        t = self.offset + n * self.period  # (≤ its arrival: the offset is at most `earliest`)
        if t <= self._t_last:
            t = math.nextafter(self._t_last, math.inf)
        self._t_last = t
        return t
