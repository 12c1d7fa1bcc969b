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
    "control_effort_by_valve_v_s",
    "control_effort_v_s",
    "delay_s",
    "effective_stiffness",
    "force_tracking",
    "lag_and_noise",
    "map_agreement",
    "map_agreement_vertical",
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


def control_effort_by_valve_v_s(u_v: np.ndarray, dt_s: float) -> list[float]:
    """Mean ``|du/dt|`` over time for each valve, V/s.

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
        return [float("nan")] * u.shape[1]
    return [float(v) for v in np.mean(np.abs(np.diff(u, axis=0)), axis=0) / dt_s]


def control_effort_v_s(u_v: np.ndarray, dt_s: float) -> float:
    """Mean ``|du/dt|`` over time and over every valve, V/s (Fig. 11's effort).

    Parameters
    ----------
    u_v
        Valve voltages, shape ``(n, n_valves)``.
    dt_s
        Sample period, s.
    """
    return float(np.mean(control_effort_by_valve_v_s(u_v, dt_s)))


def delay_s(y: np.ndarray, ref: np.ndarray, dt_s: float, max_delay_s: float = 0.1) -> float:
    """The delay of ``y`` behind ``ref``, s: the shift that best aligns them.

    Maximizes the correlation coefficient of ``y(t)`` and ``ref(t - d)`` over
    whole-sample shifts in ``[-max_delay_s, max_delay_s]`` (the same samples of ``y``
    for every shift), then refines ``d`` to a fraction of a sample with a parabola
    through the peak and its two neighbours. The correlation ignores an offset and a
    scale error between the two, so sensor calibration does not bias the lag. A
    positive result means ``y`` lags ``ref``.
    """
    y = np.asarray(y, dtype=float)
    ref = np.asarray(ref, dtype=float)
    n = y.shape[0]
    kmax = max(1, min(round(max_delay_s / dt_s), n // 4))
    yc = y[kmax : n - kmax]
    yc = yc - yc.mean()
    ny = float(np.sqrt(yc @ yc))
    ks = np.arange(-kmax, kmax + 1)
    score = np.empty(ks.shape[0])
    for i, k in enumerate(ks):
        r = ref[kmax - k : n - kmax - k]
        r = r - r.mean()
        den = ny * float(np.sqrt(r @ r))
        score[i] = float(yc @ r) / den if den > 0 else 0.0
    i = int(np.argmax(score))
    frac = 0.0
    if 0 < i < ks.shape[0] - 1:
        s0, s1, s2 = score[i - 1], score[i], score[i + 1]
        den = s0 - 2.0 * s1 + s2
        if den < 0:
            frac = 0.5 * (s0 - s2) / den
    return float((ks[i] + frac) * dt_s)


def lag_and_noise(y: np.ndarray, truth: np.ndarray, dt_s: float,
                  max_delay_s: float = 0.1, slow_s: float = 0.1) -> tuple[float, float]:
    """Lag (s) of an estimate behind the truth and its noise.

    The residual is ``y(t) - truth(t - lag)`` with the lag rounded to a whole sample.
    Its slow part, the centred moving average over ``slow_s`` (calibration offsets and
    scale errors of the sensors, which move with the motion itself), is taken out; the
    noise is the RMS of what is left. A delayed, noiseless copy, offset or not, has
    noise 0; white noise of standard deviation sigma added to it gives about sigma
    (``sigma sqrt(1 - dt/slow_s)``).
    """
    y = np.asarray(y, dtype=float)
    truth = np.asarray(truth, dtype=float)
    d = delay_s(y, truth, dt_s, max_delay_s)
    k = round(d / dt_s)
    n = y.shape[0]
    r = y[k:] - truth[: n - k] if k >= 0 else y[: n + k] - truth[-k:]
    w = max(1, round(slow_s / dt_s))
    if r.shape[0] <= 2 * w:
        return d, rms(r - r.mean())
    slow = np.convolve(r, np.ones(w) / w, mode="valid")  # centred where it is complete
    h = (w - 1) // 2
    fast = r[h : h + slow.shape[0]] - slow
    return d, rms(fast)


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


def map_agreement_vertical(learned_n: np.ndarray,
                           true_n: np.ndarray) -> tuple[float, float, float]:
    """Correlation, RMS difference after a constant offset (N), and that offset (N).

    For one force component at a set of points: ``offset = mean(learned - true)``;
    the RMS is of ``learned - true - offset``. Used where the learned map also holds a
    nearly constant load besides the quantity compared (the orthosis's own weight).
    """
    a = np.asarray(learned_n, dtype=float).ravel()
    b = np.asarray(true_n, dtype=float).ravel()
    if a.size < 2 or np.std(a) == 0 or np.std(b) == 0:
        corr = float("nan")
    else:
        corr = float(np.corrcoef(a, b)[0, 1])
    d = a - b
    offset = float(np.mean(d)) if d.size else float("nan")
    return corr, rms(d - offset), offset


def effective_stiffness(push_n: float, displacement_m: float) -> float:
    """Force over displacement, N/m (the paper's 109 N/m gives 37 cm for 40 N)."""
    if displacement_m <= 0:
        return float("inf")
    return float(push_n / displacement_m)
