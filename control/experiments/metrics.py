"""Metrics of section 4: pure functions of recorded arrays.

Every function takes NumPy arrays sampled at a fixed period and returns plain floats,
so the same numbers come out of a simulated run, a recorded real session or a
synthetic signal in a test. Names of the quantities follow issue 5 (``rms_error_m``,
``position_lag_ms``, ``amplitude_ratio``...) so results compare across versions.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "amplitude_phase",
    "control_effort_v_s",
    "delay_s",
    "effective_stiffness",
    "force_tracking",
    "lag_and_noise",
    "map_agreement",
    "rms",
    "sine_fit",
    "window",
    "zero_crossing_error",
]


def rms(e: np.ndarray) -> float:
    """Root mean square of ``e`` over all its entries (rows of vectors: of their norms).

    A 2-D ``e`` of shape ``(n, k)`` is read as ``n`` error vectors; the result is
    ``sqrt(mean(|e_i|^2))``.
    """
    e = np.asarray(e, dtype=float)
    if e.size == 0:
        return float("nan")
    if e.ndim == 2:
        return float(math.sqrt(np.mean(np.sum(e * e, axis=1))))
    return float(math.sqrt(np.mean(e * e)))


def window(t_s: np.ndarray, start_s: float | None = None,
           stop_s: float | None = None) -> np.ndarray:
    """Boolean mask of samples with ``start_s <= t < stop_s`` (open ends when ``None``)."""
    t = np.asarray(t_s, dtype=float)
    m = np.ones(t.shape, dtype=bool)
    if start_s is not None:
        m &= t >= start_s
    if stop_s is not None:
        m &= t < stop_s
    return m


def control_effort_v_s(u_v: np.ndarray, dt_s: float) -> float:
    """Mean ``|du/dt|`` over time and over every valve, V/s (Fig. 11's effort).

    Parameters
    ----------
    u_v
        Valve voltages, shape ``(n, n_valves)``.
    dt_s
        Sample period, s.
    """
    u = np.asarray(u_v, dtype=float)
    if u.ndim == 1:
        u = u[:, None]
    if u.shape[0] < 2:
        return float("nan")
    return float(np.mean(np.abs(np.diff(u, axis=0))) / dt_s)


def _shift_error(y: np.ndarray, ref: np.ndarray, k: int) -> float:
    """Mean squared difference between ``y[t]`` and ``ref[t - k]`` over their overlap."""
    n = y.shape[0]
    d = y[k:] - ref[: n - k] if k >= 0 else y[: n + k] - ref[-k:]
    return float(np.mean(d * d))


def delay_s(y: np.ndarray, ref: np.ndarray, dt_s: float, max_delay_s: float = 0.1) -> float:
    """The delay of ``y`` behind ``ref``, s: the shift that best aligns them.

    Minimizes the mean squared difference ``y(t) - ref(t - d)`` over whole-sample
    shifts in ``[-max_delay_s, max_delay_s]`` (the same overlap length for every
    shift), then refines ``d`` to a fraction of a sample with a parabola through the
    minimum and its two neighbours. A positive result means ``y`` lags ``ref``.
    """
    y = np.asarray(y, dtype=float)
    ref = np.asarray(ref, dtype=float)
    kmax = max(1, min(round(max_delay_s / dt_s), y.shape[0] // 4))
    # trim both ends by kmax so every shift is compared on the same samples
    core = slice(kmax, y.shape[0] - kmax)
    ks = np.arange(-kmax, kmax + 1)
    errs = np.empty(ks.shape[0])
    yc = y[core]
    for i, k in enumerate(ks):
        errs[i] = float(np.mean((yc - ref[kmax - k : y.shape[0] - kmax - k]) ** 2))
    i = int(np.argmin(errs))
    frac = 0.0
    if 0 < i < ks.shape[0] - 1:
        e0, e1, e2 = errs[i - 1], errs[i], errs[i + 1]
        den = e0 - 2.0 * e1 + e2
        if den > 0:
            frac = 0.5 * (e0 - e2) / den
    return float((ks[i] + frac) * dt_s)


def lag_and_noise(y: np.ndarray, truth: np.ndarray, dt_s: float,
                  max_delay_s: float = 0.1) -> tuple[float, float]:
    """Lag (s) of an estimate behind the truth and its noise (RMS after the lag).

    The noise is the RMS of ``y(t) - truth(t - lag)`` with the lag rounded to a whole
    sample: what remains once the estimate's delay is accounted for. A delayed,
    noiseless copy has noise 0; white noise of standard deviation sigma added to it
    gives sigma.
    """
    d = delay_s(y, truth, dt_s, max_delay_s)
    k = round(d / dt_s)
    return d, math.sqrt(_shift_error(np.asarray(y, float), np.asarray(truth, float), k))


def sine_fit(t_s: np.ndarray, y: np.ndarray, frequency_hz: float) -> tuple[complex, float]:
    """Least-squares ``y ~ c + a cos(wt) + b sin(wt)``; returns ``(a - i b, c)``.

    The complex amplitude ``A = a - i b`` is the phasor of ``y``:
    ``y = c + Re(A exp(i w t))``, so ``|A|`` is the amplitude and ``angle(A)`` its phase.
    """
    w = 2.0 * math.pi * frequency_hz
    t = np.asarray(t_s, dtype=float)
    M = np.column_stack([np.ones_like(t), np.cos(w * t), np.sin(w * t)])
    coef, *_ = np.linalg.lstsq(M, np.asarray(y, dtype=float), rcond=None)
    return complex(coef[1], -coef[2]), float(coef[0])


def amplitude_phase(t_s: np.ndarray, y: np.ndarray, ref: np.ndarray,
                    frequency_hz: float) -> tuple[float, float]:
    """Amplitude ratio ``|Y|/|R|`` and phase lag (degrees, positive = ``y`` behind).

    Both from :func:`sine_fit` at the reference's known frequency; the lag is wrapped
    to ``(-180, 180]``.
    """
    Y, _ = sine_fit(t_s, y, frequency_hz)
    R, _ = sine_fit(t_s, ref, frequency_hz)
    if abs(R) == 0.0:
        return float("nan"), float("nan")
    ratio = abs(Y) / abs(R)
    lag = math.degrees(np.angle(R) - np.angle(Y))
    lag = (lag + 180.0) % 360.0 - 180.0
    if lag == -180.0:
        lag = 180.0
    return float(ratio), float(lag)


def zero_crossing_error(t_s: np.ndarray, f: np.ndarray, f_des: np.ndarray,
                        frequency_hz: float, half_width_frac: float = 0.05) -> float:
    """RMS force error near the zero crossings of the desired force, N (Fig. 12).

    Samples within ``half_width_frac`` of a period of a sign change of ``f_des``
    (default: 5 % of a period either side, 18 degrees) are kept; where the desired
    force changes sign is where eq. (26) switches chambers and eq. (13) smooths.
    """
    t = np.asarray(t_s, dtype=float)
    fd = np.asarray(f_des, dtype=float)
    s = np.signbit(fd)
    idx = np.nonzero(s[1:] != s[:-1])[0]
    if idx.size == 0:
        return float("nan")
    # crossing times by linear interpolation
    t0, t1 = t[idx], t[idx + 1]
    y0, y1 = fd[idx], fd[idx + 1]
    tz = t0 + (t1 - t0) * y0 / np.where(y0 != y1, y0 - y1, 1.0)
    h = half_width_frac / frequency_hz
    near = np.zeros(t.shape, dtype=bool)
    j = np.searchsorted(tz, t)
    for jj in (j - 1, j):
        ok = (jj >= 0) & (jj < tz.size)
        near[ok] |= np.abs(t[ok] - tz[jj[ok]]) <= h
    return rms(np.asarray(f, dtype=float)[near] - fd[near])


def force_tracking(t_s: np.ndarray, f: np.ndarray, f_des: np.ndarray,
                   frequency_hz: float) -> dict[str, float]:
    """``amplitude_ratio``, ``phase_lag_deg``, ``rms_force_error_n``, ``zero_crossing_error_n``."""
    ratio, lag = amplitude_phase(t_s, f, f_des, frequency_hz)
    return {
        "amplitude_ratio": ratio,
        "phase_lag_deg": lag,
        "rms_force_error_n": rms(np.asarray(f, float) - np.asarray(f_des, float)),
        "zero_crossing_error_n": zero_crossing_error(t_s, f, f_des, frequency_hz),
    }


def map_agreement(learned_n: np.ndarray, true_n: np.ndarray) -> tuple[float, float]:
    """Pearson correlation and RMS difference (N) of two force maps.

    Parameters
    ----------
    learned_n, true_n
        Forces at the same points, shape ``(n_points, 3)``; the correlation pools all
        components, the RMS is of the length of the difference at each point.
    """
    a = np.asarray(learned_n, dtype=float).ravel()
    b = np.asarray(true_n, dtype=float).ravel()
    if a.size < 2 or np.std(a) == 0 or np.std(b) == 0:
        corr = float("nan")
    else:
        corr = float(np.corrcoef(a, b)[0, 1])
    # the RMS is of the error vector's length at each point
    return corr, rms(a.reshape(-1, 3) - b.reshape(-1, 3))


def effective_stiffness(push_n: float, displacement_m: float) -> float:
    """Force over displacement, N/m (the paper's 109 N/m gives 37 cm for 40 N)."""
    if displacement_m <= 0:
        return float("inf")
    return float(push_n / displacement_m)
