"""The simulated F/T sensor's sampling, compiled with numba (``cache=True``): one call makes a
physics step's 8 samples (the applied wrench at each sample time, plus the noise drawn for
them) instead of a dozen small numpy operations (each a few µs at this size)."""

from __future__ import annotations

from numba import njit

#: a key point counts from this much before its time [s] (key times and sample times meet
#: exactly in theory: 0.0105 and 84/8000 differ in floating point)
KEY_TOLERANCE = 1e-12


@njit(cache=True)
def sample_keys(times, key_t, key_w, interpolate, out):  # pragma: no cover - compiled
    """The wrench at each of the increasing ``times`` (n) from key points ``key_t`` (m,
    increasing) and ``key_w`` (m×6) into ``out`` (n×6): held from each key point on (zero
    before the first), or, ``interpolate``, linear between them (the first held before it,
    the last after it — a wrench CSV)."""
    m = key_t.shape[0]
    i = -1  # the last key point at or before the time
    for r in range(times.shape[0]):
        t = times[r]
        while i + 1 < m and key_t[i + 1] <= t + KEY_TOLERANCE:
            i += 1
        if m == 0 or (i < 0 and not interpolate):
            for c in range(6):
                out[r, c] = 0.0
        elif i < 0:
            for c in range(6):
                out[r, c] = key_w[0, c]
        elif interpolate and i + 1 < m:
            a = (t - key_t[i]) / (key_t[i + 1] - key_t[i])
            if a < 0.0:
                a = 0.0
            for c in range(6):
                out[r, c] = key_w[i, c] + a * (key_w[i + 1, c] - key_w[i, c])
        else:
            for c in range(6):
                out[r, c] = key_w[i, c]


@njit(cache=True)
def make_samples(
    k0, rate, manual_on, manual, key_t, key_w, interpolate, noise, buf_t, buf_w
):  # pragma: no cover - compiled
    """Samples ``k0 … k0 + n − 1`` (times ``k/rate``) into ``buf_t`` (n) and ``buf_w`` (n×6):
    the ``manual`` wrench if ``manual_on``, else :func:`sample_keys`; plus ``noise`` (n×6,
    or 0×6 for none)."""
    n = buf_t.shape[0]
    for r in range(n):
        buf_t[r] = (k0 + r) / rate
    if manual_on:
        for r in range(n):
            for c in range(6):
                buf_w[r, c] = manual[c]
    else:
        sample_keys(buf_t, key_t, key_w, interpolate, buf_w)
    if noise.shape[0] == n:
        for r in range(n):
            for c in range(6):
                buf_w[r, c] += noise[r, c]
