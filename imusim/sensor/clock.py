"""The IMU's sample clock and the host's timestamps of the lines it receives.

Sample instants (simulator clock, seconds after the first physics row)::

    t_sample[k] = phase + k * T,   T = 1 / (rate_hz * (1 + clock_error_ppm * 1e-6))

``phase`` is 0, or uniform in [0, T) with ``random_phase``. ``k`` is computed, never accumulated,
so the instants do not depend on how the physics is chunked.

Host timestamps (what the Razor file's first column holds) model buffered serial delivery, as in
the real recordings (docs/conventions.md, "The real recordings": median dt 10 ms, std 1 ms, a long gap then a short one,
never backwards, no lost lines)::

    raw[k]  = start + t_sample[k] + U[0, delay_spread_s) + stall[k]
    host[k] = max(host[k-1] + min_gap_s, raw[k])          (so never backwards)

with ``stall[k]`` exponential of mean ``stall_mean_s`` on a fraction ``stall_rate`` of the lines
(the host reads late; the next line comes right after: a long gap, then a short one). The uniform
delay is the host reading the serial port at its own pace: with it, consecutive dt have the
triangular spread ``T +- delay_spread_s`` and the lag-1 correlation -0.5 seen in the files.
Timestamps are integer microseconds (the file has 6 decimals).

The host's own delay (:class:`HostDelay`, off unless its keys are set) adds two terms to
``raw[k]``, read off the real recordings (docs/timing.md)::

    [wander, rate][k] = F @ [wander, rate][k-1] + L @ e[k]        (e[k]: two N(0, 1) per line)
    saw[k]    = (saw[k-1] + r[k]) mod sawtooth_drop_s,   r[k] ~ Gamma(sawtooth_step_shape,
                                                          sawtooth_step_mean_s / shape)

``wander`` is a smooth stationary delay, the second-order Gauss-Markov process with the Matern 3/2
covariance ``wander_sigma_s^2 (1 + lam h) exp(-lam h)``, ``lam = sqrt(3) / wander_tau_s``: the
logging PC's clock rate drifts against the sensor's for seconds and is pulled back (the static
recording's residual is two straight pieces, +-5 ms, not a rough random walk). ``F = expm(A T)``
with ``A = [[0, 1], [-lam^2, -2 lam]]``, ``L L^T = P - F P F^T``, ``P = diag(sigma^2, lam^2
sigma^2)`` its stationary covariance (the exact discretisation; the state at k = -1 is drawn from
``P``). ``saw`` is the
buffered delivery falling behind by ``r[k]`` per line and catching up by ``sawtooth_drop_s`` at
once (most intervals a little longer than ``T``, every few lines a short one: the median dt
above the mean). The sample instants do not move.

Line faults, for testing readers: a line can be dropped (never written: the stream has no row
for it) or damaged in the file. Damage is signalled to the writer as a per-sample code in
:attr:`~imusim.core.types.ImuStream.line_faults` ((N,) uint8: ``LINE_OK``, ``LINE_BAD_CHECKSUM``,
``LINE_TRUNCATED`` of :mod:`imusim.core.types`); the Razor writer
(:func:`imusim.formats.razor.razor_bytes`) damages the formatted lines accordingly.
"""

from __future__ import annotations

import functools
import math

import numba
import numpy as np
from scipy import linalg

from imusim.core.types import LINE_BAD_CHECKSUM, LINE_TRUNCATED
from imusim.sensor.profile import ClockProfile


@numba.njit(cache=True)
def _wander_run(f, ell, state, e):  # pragma: no cover - compiled
    n = e.shape[0]
    out = np.empty(n)
    d, v = state[0], state[1]
    for k in range(n):
        d, v = (
            f[0, 0] * d + f[0, 1] * v + ell[0, 0] * e[k, 0] + ell[0, 1] * e[k, 1],
            f[1, 0] * d + f[1, 1] * v + ell[1, 0] * e[k, 0] + ell[1, 1] * e[k, 1],
        )
        out[k] = d
    state[0], state[1] = d, v
    return out


def wander_discretisation(sigma_s: float, tau_s: float, period_s: float):
    """Exact per-line transition ``F`` (2, 2) and noise factor ``L`` (2, 2) of the Matern 3/2
    wander, and its stationary covariance ``P`` (2, 2) (state: delay [s], its rate [1])."""
    # cached: Monte-Carlo clock draws of one profile repeat the same matrix exponential
    return tuple(m.copy() for m in _wander_discretisation(float(sigma_s), float(tau_s), float(period_s)))


@functools.lru_cache(maxsize=64)
def _wander_discretisation(sigma_s: float, tau_s: float, period_s: float):
    lam = math.sqrt(3.0) / tau_s
    a = np.array([[0.0, 1.0], [-lam * lam, -2.0 * lam]])
    f = linalg.expm(a * period_s)
    p = np.diag([sigma_s**2, (lam * sigma_s) ** 2])
    q = p - f @ p @ f.T
    q = 0.5 * (q + q.T)
    return f, linalg.cholesky(q, lower=True), p


class HostDelay:
    """The host's correlated delay: smooth wander plus the buffered-delivery sawtooth.

    Parameters
    ----------
    clock : ClockProfile
        ``wander_sigma_s``, ``wander_tau_s`` (Matern 3/2 length), ``sawtooth_step_mean_s``, ``sawtooth_step_shape``,
        ``sawtooth_drop_s`` (see the module doc); a term is off when its size is 0.
    period_s : float
        Sample period T [s] (the wander's step).
    rng_wander, rng_sawtooth : numpy.random.Generator
        Their own streams: each term draws its initial state first, then one value per line.
    """

    def __init__(self, clock: ClockProfile, period_s: float, rng_wander, rng_sawtooth) -> None:
        self.wander_on = clock.wander_sigma_s > 0
        self.sawtooth_on = clock.sawtooth_drop_s > 0 and clock.sawtooth_step_mean_s > 0
        self._rng_w, self._rng_s = rng_wander, rng_sawtooth
        if self.wander_on:
            self._f, self._ell, p = wander_discretisation(clock.wander_sigma_s, clock.wander_tau_s, period_s)
            self._state = np.sqrt(np.diag(p)) * rng_wander.standard_normal(2)
        if self.sawtooth_on:
            self._shape = clock.sawtooth_step_shape
            self._scale_ns = clock.sawtooth_step_mean_s * 1e9 / clock.sawtooth_step_shape
            # integer nanoseconds: the running sum and its modulo are exact, so the output does
            # not depend on how the lines are batched
            self._drop_ns = int(round(clock.sawtooth_drop_s * 1e9))
            self._saw_ns = int(rng_sawtooth.integers(0, self._drop_ns))

    @property
    def active(self) -> bool:
        return self.wander_on or self.sawtooth_on

    def delays_s(self, n: int) -> np.ndarray:
        """(n,) host delay [s] of the next ``n`` lines (state carried to the next call)."""
        out = np.zeros(n)
        if n == 0:
            return out
        if self.wander_on:
            out += _wander_run(self._f, self._ell, self._state, self._rng_w.standard_normal((n, 2)))
        if self.sawtooth_on:
            r_ns = np.rint(self._rng_s.gamma(self._shape, self._scale_ns, n)).astype(np.int64)
            saw = (self._saw_ns + np.cumsum(r_ns)) % self._drop_ns
            self._saw_ns = int(saw[-1])
            out += saw * 1e-9
        return out


class SampleClock:
    """Sample instants and host timestamps, stateful across chunks.

    Parameters
    ----------
    clock : ClockProfile
    start_unix_s : float
        Host time [Unix s] of the first physics row (before delays).
    rngs : dict of numpy.random.Generator
        Independent streams ``"clock_error"``, ``"phase"``, ``"delay"``, ``"stall"``, ``"drop"``,
        ``"corrupt"``, ``"host_wander"``, ``"host_sawtooth"``; each is used by its effect only.
    """

    def __init__(self, clock: ClockProfile, start_unix_s: float, rngs: dict) -> None:
        self.profile = clock
        ppm = clock.clock_error_ppm
        if clock.clock_error_ppm_sigma > 0:
            ppm += clock.clock_error_ppm_sigma * float(rngs["clock_error"].standard_normal())
        #: actual clock error of this run [ppm]
        self.clock_error_ppm = ppm
        #: actual sample period [s]
        self.period_s = 1.0 / (clock.rate_hz * (1.0 + ppm * 1e-6))
        #: first sample instant after the first physics row [s]
        self.phase_s = float(rngs["phase"].uniform(0.0, self.period_s)) if clock.random_phase else 0.0
        self._rngs = rngs
        #: the host's correlated delay (off: draws nothing)
        self.host_delay = HostDelay(clock, self.period_s, rngs.get("host_wander"), rngs.get("host_sawtooth"))
        self._start_us = int(round(start_unix_s * 1e6))
        self._gap_us = int(round(clock.min_gap_s * 1e6))
        self._next_k = 0
        self._last_shifted_us: int | None = None  # host[k-1] - gap * (k-1)

    def instants(self, t_end_rel_s: float) -> tuple[np.ndarray, np.ndarray]:
        """All not yet returned sample instants before ``t_end_rel_s``.

        Parameters
        ----------
        t_end_rel_s : float
            Exclusive end [s after the first physics row].

        Returns
        -------
        k : (n,) int64
            Sample indices (consecutive, continuing from the previous call).
        t_rel_s : (n,) float64
            Sample instants [s after the first physics row].
        """
        k_stop = max(self._next_k, math.ceil((t_end_rel_s - self.phase_s) / self.period_s))
        # guard the float ceil at both ends
        while k_stop > self._next_k and self.phase_s + (k_stop - 1) * self.period_s >= t_end_rel_s:
            k_stop -= 1
        while self.phase_s + k_stop * self.period_s < t_end_rel_s:
            k_stop += 1
        k = np.arange(self._next_k, k_stop, dtype=np.int64)
        self._next_k = k_stop
        return k, self.phase_s + k * self.period_s

    def host_us(self, k: np.ndarray, t_rel_s: np.ndarray) -> np.ndarray:
        """Host timestamps [integer microseconds, Unix] of samples ``k`` at ``t_rel_s``.

        Must be called once per batch, in order (it draws the delays and keeps the last time).
        """
        n = len(k)
        c = self.profile
        delay_s = np.zeros(n)
        if c.delay_spread_s > 0:
            delay_s += c.delay_spread_s * self._rngs["delay"].random(n)
        if c.stall_rate > 0 and c.stall_mean_s > 0:
            u = self._rngs["stall"].random((n, 2))  # per line: (hit?, size) in one draw
            extra = -c.stall_mean_s * np.log1p(-u[:, 1])  # exponential, mean stall_mean_s
            delay_s += np.where(u[:, 0] < c.stall_rate, extra, 0.0)
        if self.host_delay.active:
            delay_s += self.host_delay.delays_s(n)
        raw_us = self._start_us + np.round((t_rel_s + delay_s) * 1e6).astype(np.int64)
        if n == 0:
            return raw_us
        shifted = raw_us - self._gap_us * k
        if self._last_shifted_us is not None:
            shifted[0] = max(shifted[0], self._last_shifted_us)
        shifted = np.maximum.accumulate(shifted)
        self._last_shifted_us = int(shifted[-1])
        return shifted + self._gap_us * k

    def line_faults(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """Per-sample faults of the next ``n`` lines.

        Returns
        -------
        dropped : (n,) bool
            Lines that never reach the file.
        codes : (n,) uint8
            ``LINE_OK``, ``LINE_BAD_CHECKSUM`` or ``LINE_TRUNCATED`` (:mod:`imusim.core.types`).
        """
        c = self.profile
        dropped = np.zeros(n, dtype=bool)
        codes = np.zeros(n, dtype=np.uint8)
        if c.drop_line_rate > 0:
            dropped = self._rngs["drop"].random(n) < c.drop_line_rate
        if c.corrupt_line_rate > 0:
            u = self._rngs["corrupt"].random((n, 2))
            hit = u[:, 0] < c.corrupt_line_rate
            codes[hit] = np.where(u[hit, 1] < c.truncate_fraction, LINE_TRUNCATED, LINE_BAD_CHECKSUM)
        return dropped, codes


__all__ = ["HostDelay", "SampleClock"]
