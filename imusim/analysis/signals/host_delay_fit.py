"""Fit the host's correlated delay (:class:`imusim.sensor.clock.HostDelay`) to a recording's timestamps.

Two parts, each from what it shows most directly (docs/timing.md):

* **wander** (Matern 3/2 Gauss-Markov delay, ``wander_sigma_s``, ``wander_tau_s``): the
  timestamps' residuals about the best straight line, averaged over blocks of
  :data:`WANDER_BLOCK` lines (the fast sawtooth averages out), are the sampled wander plus white
  block noise, seen through the straight-line fit. Its parameters maximise the restricted
  (REML) Gaussian likelihood, which accounts for the line being fitted to the same data (a plain
  autoregressive fit on the detrended residuals would shorten ``tau``); 1-sigma from the inverse
  Hessian of that likelihood in log-parameters (delta method). On the static recording
  an Ornstein-Uhlenbeck delay (a rough random walk at short lags) runs to its boundary
  (``tau`` -> infinity); the smooth Matern 3/2 law does not. ``tau`` is the REML value;
  ``sigma`` is then set by the method of moments so that the model's expected variance of the
  line residual over the recording's length equals the recording's (less the fast part, the
  variance within blocks): ``sigma^2 = (var(res) - var_within) / (tr(P R P) / n)`` with ``R``
  the blocks' Matern correlation and ``P`` the straight-line projection. REML's own ``sigma``
  (the most likely value, not the mean) gives twins whose seed-averaged residual std is 25 %
  below the recording's; its relative uncertainty is kept for the moment value.
* **sawtooth** and uniform jitter (``sawtooth_step_mean_s``, ``sawtooth_step_shape``,
  ``sawtooth_drop_s``, ``delay_spread_s``): the interval distribution. The model's intervals
  ``T + saw[k] - saw[k-1] + jitter + wander step`` are simulated with fixed random numbers and the
  four parameters chosen so that its quantiles :data:`DT_QUANTILES` (5 % to 95 %; the outer
  tails hold the stalls and the second interval regime the model lacks) match the recording's
  (least squares; Nelder-Mead from two shapes, then restarted). 1-sigma by the minimum-distance
  sandwich ``(J'J)^-1 J' S J (J'J)^-1``:
  ``J`` the model quantiles' Jacobian, ``S`` the covariance of the recording's quantiles from a
  moving-block bootstrap (:data:`BOOTSTRAP_REPS` resamples, blocks of :data:`BOOTSTRAP_BLOCK`
  lines, which keeps the intervals' short-range correlation; fixed seed), its variance times
  ``1 + n_data / n_sim`` for the simulated quantiles' own noise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import linalg, optimize, special

#: lines per block for the wander fit (about 0.5 s at 101.5 Hz)
WANDER_BLOCK = 50
#: quantile levels of the interval distribution the sawtooth fit matches
DT_QUANTILES = np.round(np.arange(0.05, 0.951, 0.05), 2)
BOOTSTRAP_REPS = 400
BOOTSTRAP_BLOCK = 200
_SIM_LINES = 20000
_START_SHAPES = (1.5, 5.0)
_SEED = 20150316  # fixed: the fit is deterministic (the shipped profile is its output)


@dataclass
class HostDelayFit:
    """Fitted host-delay parameters (value, 1-sigma) [s, or 1 for the shape]."""

    wander_sigma_s: tuple[float, float]
    wander_tau_s: tuple[float, float]
    block_noise_s: float  # white part of the block means (nuisance of the REML fit)
    rate_rel_sigma: float  # 1-sigma of the mean rate, relative, that the wander causes
    sawtooth_step_mean_s: tuple[float, float]
    sawtooth_step_shape: tuple[float, float]
    sawtooth_drop_s: tuple[float, float]
    delay_spread_s: tuple[float, float]
    dt_quantiles_real_s: np.ndarray  # (Q,) at DT_QUANTILES
    dt_quantiles_model_s: np.ndarray  # (Q,) the fitted model's


def line_residual_s(t_s: np.ndarray) -> np.ndarray:
    """(N,) timestamps minus the least-squares straight line through them (index -> time) [s]."""
    t = np.asarray(t_s, dtype=np.float64)
    k = np.arange(len(t), dtype=np.float64)
    t0 = t - t[0]
    slope, icpt = np.polyfit(k, t0, 1)
    return t0 - (slope * k + icpt)


# ----------------------------------------------------------------------------- wander (REML)


def _reml_nll(logp, y, x, lag):
    sig, tau, nug = np.exp(logp)
    lh = math.sqrt(3.0) * lag / tau
    cov = sig * sig * (1.0 + lh) * np.exp(-lh) + nug * nug * np.eye(len(y))
    try:
        c = np.linalg.cholesky(cov)
    except np.linalg.LinAlgError:
        return 1e300
    ci_y = linalg.solve_triangular(c, y, lower=True)
    ci_x = linalg.solve_triangular(c, x, lower=True)
    xtx = ci_x.T @ ci_x
    beta = np.linalg.solve(xtx, ci_x.T @ ci_y)
    res = ci_y - ci_x @ beta
    logdet = 2.0 * np.sum(np.log(np.diag(c)))
    return 0.5 * (logdet + np.linalg.slogdet(xtx)[1] + res @ res)


def fit_wander(t_s: np.ndarray, period_s: float) -> tuple[tuple, tuple, float]:
    """REML fit of the Matern 3/2 wander; returns ``(sigma, sigma_err), (tau, tau_err), block_noise``."""
    res = line_residual_s(t_s)
    nb = len(res) // WANDER_BLOCK
    if nb < 8:
        raise ValueError(f"too short for the wander fit ({len(res)} lines, need {8 * WANDER_BLOCK})")
    y = res[: nb * WANDER_BLOCK].reshape(nb, WANDER_BLOCK).mean(axis=1)
    tc = (np.arange(nb) + 0.5) * WANDER_BLOCK * period_s
    x = np.column_stack([np.ones(nb), tc - tc.mean()])
    lag = np.abs(tc[:, None] - tc[None, :])
    s0 = max(float(np.std(y)), 1e-6)
    start = np.log([s0, 0.2 * tc[-1], 0.1 * s0])
    opt = optimize.minimize(
        _reml_nll,
        start,
        args=(y, x, lag),
        method="Nelder-Mead",
        options={"xatol": 1e-3, "fatol": 1e-6, "maxiter": 2000},
    )
    p = opt.x
    hess = _num_hessian(lambda q: _reml_nll(q, y, x, lag), p)
    try:
        cov = np.linalg.inv(hess)
        err = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    except np.linalg.LinAlgError:
        err = np.full(3, np.inf)
    sig_reml, tau, nug = np.exp(p)
    lh = math.sqrt(3.0) * lag / tau
    corr = (1.0 + lh) * np.exp(-lh)
    proj = np.eye(nb) - x @ np.linalg.solve(x.T @ x, x.T)
    gain = float(np.trace(proj @ corr @ proj)) / nb
    blocks = res[: nb * WANDER_BLOCK].reshape(nb, WANDER_BLOCK)
    var_within = float(np.mean(np.var(blocks, axis=1)))
    var_wander = float(np.var(res)) - var_within
    sig = math.sqrt(var_wander / gain) if var_wander > 0 else float(sig_reml)
    return (sig, float(sig * err[0])), (float(tau), float(tau * err[1])), float(nug)


def _num_hessian(f, p, h=1e-2):
    n = len(p)
    hess = np.empty((n, n))
    for i in range(n):
        for j in range(i, n):
            ei, ej = np.eye(n)[i] * h, np.eye(n)[j] * h
            v = (f(p + ei + ej) - f(p + ei - ej) - f(p - ei + ej) + f(p - ei - ej)) / (4 * h * h)
            hess[i, j] = hess[j, i] = v
    return hess


def wander_slope_sigma(sigma_s: float, tau_s: float, span_s: float, n_blocks: int = 200) -> float:
    """Std of the least-squares slope [s/s] of a Matern 3/2 wander (``sigma_s``, ``tau_s``)
    seen over ``span_s``: the relative error of a mean rate taken from such a record."""
    tc = np.linspace(0.0, span_s, n_blocks)
    lh = math.sqrt(3.0) * np.abs(tc[:, None] - tc[None, :]) / tau_s
    cov = sigma_s**2 * (1.0 + lh) * np.exp(-lh)
    x = tc - tc.mean()
    return float(math.sqrt(x @ cov @ x) / (x @ x))


# ----------------------------------------------------------------------------- sawtooth


class _DtSimulator:
    """Model intervals with fixed uniforms (common random numbers across parameter values)."""

    def __init__(self, period_s, wander_step_s, rng):
        self.period_s = period_s
        # the Gamma quantile function is evaluated on a normal-score grid and interpolated
        # (gammaincinv on every draw would dominate the fit's time)
        self.z_step = special.ndtri(rng.random(_SIM_LINES))
        self._z_grid = np.linspace(-7.0, 7.0, 2801)
        self._u_grid = special.ndtr(self._z_grid)
        self.u_jit = rng.random(_SIM_LINES + 1)
        self.u_start = float(rng.random())
        self.wander_dt = wander_step_s * rng.standard_normal(_SIM_LINES)

    def quantiles(self, mean_s, shape, drop_s, spread_s):
        g = special.gammaincinv(shape, self._u_grid)
        step = np.interp(self.z_step, self._z_grid, g) * (mean_s / shape)
        saw = np.mod(self.u_start * drop_s + np.cumsum(step), drop_s)
        saw = np.concatenate([[self.u_start * drop_s], saw])
        delay = saw + spread_s * self.u_jit
        dt = self.period_s + np.diff(delay) + self.wander_dt
        return np.quantile(dt, DT_QUANTILES)


def _fit_sawtooth_to(q_real, sim, start):
    def unpack(z):
        return math.exp(z[0]), math.exp(z[1]), math.exp(z[2]), math.exp(z[3])

    def cost(z):
        mean_s, shape, drop_s, spread_s = unpack(z)
        if not (0.05 < shape < 50 and drop_s > mean_s):
            return 1e3
        diff = sim.quantiles(mean_s, shape, drop_s, spread_s) - q_real
        return float(np.sum(diff * diff)) * 1e6

    # the cost is continuous but not smooth (quantiles): Nelder-Mead from several shapes, then
    # restarted from the best (a collapsed simplex stops short of the minimum)
    def simplex(z):  # steps of 0.2 in each log-parameter (the default scales with |z|)
        return np.vstack([z, z + 0.2 * np.eye(len(z))])

    best = None
    for shape in _START_SHAPES:
        z0 = np.log([start[0], shape, start[2], start[3]])
        opt = optimize.minimize(
            cost,
            z0,
            method="Nelder-Mead",
            options={"xatol": 2e-3, "fatol": 1e-7, "maxiter": 600, "initial_simplex": simplex(z0)},
        )
        if best is None or opt.fun < best.fun:
            best = opt
    best = optimize.minimize(
        cost,
        best.x,
        method="Nelder-Mead",
        options={"xatol": 1e-3, "fatol": 1e-8, "maxiter": 600, "initial_simplex": simplex(best.x)},
    )
    return np.array(unpack(best.x))


def _sandwich_sigma(sim, best, q_boot_cov, n_data):
    """1-sigma of the four parameters (minimum-distance sandwich, see the module doc), with the
    simulated quantiles' own noise: covariance times ``1 + n_data / n_sim`` (indirect
    inference, Gourieroux, Monfort and Renault 1993)."""
    jac = np.empty((len(DT_QUANTILES), len(best)))
    for i in range(len(best)):
        h = 0.02 * best[i]
        up, dn = best.copy(), best.copy()
        up[i] += h
        dn[i] -= h
        jac[:, i] = (sim.quantiles(*up) - sim.quantiles(*dn)) / (2.0 * h)
    bread = np.linalg.pinv(jac.T @ jac)
    cov = bread @ jac.T @ q_boot_cov @ jac @ bread * (1.0 + n_data / _SIM_LINES)
    return np.sqrt(np.clip(np.diag(cov), 0.0, None))


def fit_host_delay(t_s: np.ndarray, *, exclude: np.ndarray | None = None) -> HostDelayFit:
    """Fit wander and sawtooth to timestamps ``t_s`` (N,) [s].

    Parameters
    ----------
    t_s : (N,) float
        Host timestamps of consecutive lines (no lost lines).
    exclude : (N - 1,) bool, optional
        Intervals left out of the sawtooth fit (the host stalls and the short gap after each,
        fitted by the stall model).
    """
    t = np.asarray(t_s, dtype=np.float64)
    dt = np.diff(t)
    period = float(t[-1] - t[0]) / (len(t) - 1)
    wander_sigma, wander_tau, nug = fit_wander(t, period)
    rate_rel_sigma = wander_slope_sigma(wander_sigma[0], wander_tau[0], float(t[-1] - t[0]))
    # the wander's change over one line (std): 2 sigma^2 (1 - rho(T)), rho the Matern 3/2 law
    lt = math.sqrt(3.0) * period / wander_tau[0]
    wander_step = wander_sigma[0] * math.sqrt(2.0 * (1.0 - (1.0 + lt) * math.exp(-lt)))
    keep = np.ones(len(dt), bool) if exclude is None else ~np.asarray(exclude, bool)
    core = dt[keep]
    q_real = np.quantile(core, DT_QUANTILES)
    rng = np.random.default_rng(_SEED)
    sim = _DtSimulator(period, wander_step, rng)
    # start: the mean step from the intervals above T, the drop from those below it
    up, down = core[core >= period] - period, core[core < period] - period
    start = (float(up.mean()), 2.0, float(up.mean() - down.mean()), 1e-4)
    best = _fit_sawtooth_to(q_real, sim, start)
    # moving-block bootstrap of the recording's quantiles
    block = min(BOOTSTRAP_BLOCK, len(core))
    n_blocks = max(1, len(core) // block)
    starts = rng.integers(0, len(core) - block + 1, (BOOTSTRAP_REPS, n_blocks))
    idx = (starts[:, :, None] + np.arange(block)).reshape(BOOTSTRAP_REPS, -1)
    q_boot = np.quantile(core[idx], DT_QUANTILES, axis=1).T
    err = _sandwich_sigma(sim, best, np.cov(q_boot, rowvar=False), len(core))
    return HostDelayFit(
        wander_sigma_s=wander_sigma,
        wander_tau_s=wander_tau,
        block_noise_s=nug,
        rate_rel_sigma=rate_rel_sigma,
        sawtooth_step_mean_s=(float(best[0]), float(err[0])),
        sawtooth_step_shape=(float(best[1]), float(err[1])),
        sawtooth_drop_s=(float(best[2]), float(err[2])),
        delay_spread_s=(float(best[3]), float(err[3])),
        dt_quantiles_real_s=q_real,
        dt_quantiles_model_s=sim.quantiles(*best),
    )


__all__ = [
    "BOOTSTRAP_BLOCK",
    "BOOTSTRAP_REPS",
    "DT_QUANTILES",
    "HostDelayFit",
    "WANDER_BLOCK",
    "fit_host_delay",
    "fit_wander",
    "line_residual_s",
    "wander_slope_sigma",
]
