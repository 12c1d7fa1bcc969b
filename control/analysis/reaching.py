"""Metrics of one reach from its samples (docs/service.md; reference/clinical.md).

Pure NumPy, no clock, no I/O. A reach is the stretch from a target being shown to it
being reached (or replaced). Onset and offset are where the hand speed first rises above,
and last falls below, a threshold of 10 % of the reach's peak speed (the threshold is
returned with the metrics, so old reaches can be re-scored with another one).

Smoothness follows Balasubramanian et al. 2015 (SPARC, LDLJ in its speed form), applied
to the speed between onset and offset.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

__all__ = ["ReachMetrics", "ldlj", "reach_metrics", "sparc"]


@dataclass(frozen=True, slots=True)
class ReachMetrics:
    """Metrics of one reach; None where the samples do not allow a value."""

    speed_threshold_m_s: float | None
    onset_s: float | None
    offset_s: float | None
    reaction_time_s: float | None
    movement_time_s: float | None
    path_length_ratio: float | None
    peak_speed_m_s: float | None
    speed_metric: float | None
    n_speed_peaks: int | None
    initial_direction_error_deg: float | None
    sparc: float | None
    ldlj: float | None
    mean_robot_force_n: float | None
    robot_work_share: float | None

    def as_dict(self) -> dict[str, float | int | None]:
        """The metrics as a plain dict."""
        return asdict(self)


def sparc(
    speed: np.ndarray, fs_hz: float, padlevel: int = 4, fc_hz: float = 10.0, amp_th: float = 0.05
) -> float:
    """Spectral arc length (SPARC) of a speed profile sampled at ``fs_hz``.

    The magnitude spectrum of the speed, zero-padded to ``2^(ceil(log2 N) + padlevel)``
    points and normalised by its maximum, is kept up to ``fc_hz``, then cut to the band
    from the first to the last frequency whose magnitude is at least ``amp_th``; SPARC is
    minus the arc length of that curve with frequency normalised by the band's end.
    A smooth single bell (exp(-5 t^2), t in [-1, 1), 100 Hz) gives -1.41403.

    Parameters
    ----------
    speed
        Speed samples, shape (N,), uniformly spaced.
    fs_hz
        Sampling rate, Hz.
    """
    v = np.asarray(speed, dtype=float)
    nfft = int(2 ** (math.ceil(math.log2(v.size)) + padlevel))
    f = np.arange(nfft) * (fs_hz / nfft)
    M = np.abs(np.fft.fft(v, nfft))
    M = M / M.max()
    keep = f <= fc_hz
    f, M = f[keep], M[keep]
    above = np.flatnonzero(M >= amp_th)
    band = slice(above[0], above[-1] + 1)
    f, M = f[band], M[band]
    df = np.diff(f) / f[-1]
    dM = np.diff(M)
    return -float(np.sum(np.sqrt(df**2 + dM**2)))


def ldlj(speed: np.ndarray, fs_hz: float) -> float:
    """Log dimensionless jerk, speed form: -ln((T^3 / v_peak^2) * int (d^2 v / dt^2)^2 dt).

    A minimum-jerk reach gives -ln(204.8) = -5.322 whatever its distance and duration.

    Parameters
    ----------
    speed
        Speed samples, shape (N,), uniformly spaced, covering the movement.
    fs_hz
        Sampling rate, Hz.
    """
    v = np.asarray(speed, dtype=float)
    dt = 1.0 / fs_hz
    T = (v.size - 1) * dt
    v_peak = float(np.max(np.abs(v)))
    # Second-order differences at the edges too: a first-order edge doubles the error.
    a = np.gradient(v, dt, edge_order=2)
    j = np.gradient(a, dt, edge_order=2)
    integral = float(np.trapezoid(j**2, dx=dt))
    dimless = (T**3 / v_peak**2) * integral if v_peak > 0.0 else 0.0
    if not dimless > 0.0:
        raise ValueError("LDLJ is undefined for a profile without jerk or speed")
    return -math.log(dimless)


def _crossing_time(t: np.ndarray, v: np.ndarray, i0: int, i1: int, thr: float) -> float:
    """Time where v crosses thr between samples i0 and i1 (linear interpolation)."""
    if v[i1] == v[i0]:
        return float(t[i1])
    frac = (thr - v[i0]) / (v[i1] - v[i0])
    return float(t[i0] + min(max(frac, 0.0), 1.0) * (t[i1] - t[i0]))


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float | None:
    na, nb = np.linalg.norm(a), np.linalg.norm(b)
    if na == 0.0 or nb == 0.0:
        return None
    c = float(np.dot(a, b) / (na * nb))
    return math.degrees(math.acos(min(1.0, max(-1.0, c))))


def reach_metrics(
    t_s: np.ndarray,
    x_m: np.ndarray,
    target_m: np.ndarray,
    start_m: np.ndarray,
    f_robot_n: np.ndarray | None = None,
    *,
    shown_at_s: float | None = None,
    f_patient_n: np.ndarray | None = None,
    threshold_frac: float = 0.10,
    min_peak_speed_m_s: float = 1e-3,
) -> ReachMetrics:
    """Metrics of one reach.

    Parameters
    ----------
    t_s
        Sample times, s, shape (n,), increasing.
    x_m
        Hand positions, m, shape (n, 3).
    target_m, start_m
        Target and start positions, m, shape (3,).
    f_robot_n
        Force the robot applies to the hand, N, shape (n, 3); None leaves the robot
        metrics empty.
    shown_at_s
        When the target appeared (default ``t_s[0]``).
    f_patient_n
        Force the patient applies, N, shape (n, 3), for the robot work share
        W_r / (W_r + W_p), W = int F . v dt. The rig cannot measure it, so the share is
        None unless a caller has an estimate.
    threshold_frac
        Onset/offset threshold as a fraction of the peak speed.
    min_peak_speed_m_s
        Below this peak speed the hand is taken as still (sensor noise, not a reach): the
        movement metrics are None and the peak speed is reported as 0.
    """
    t = np.asarray(t_s, dtype=float)
    x = np.asarray(x_m, dtype=float).reshape(-1, 3)
    target = np.asarray(target_m, dtype=float)
    start = np.asarray(start_m, dtype=float)
    shown = float(t[0]) if shown_at_s is None else float(shown_at_s)
    empty = dict.fromkeys(ReachMetrics.__slots__)
    if t.size < 4 or np.any(np.diff(t) <= 0):
        return ReachMetrics(**empty)

    vel = np.gradient(x, t, axis=0)
    speed = np.linalg.norm(vel, axis=1)
    i_peak = int(np.argmax(speed))
    v_peak = float(speed[i_peak])

    robot_force = None
    work_share = None
    if f_robot_n is not None:
        F = np.asarray(f_robot_n, dtype=float).reshape(-1, 3)
        robot_force = float(np.mean(np.linalg.norm(F, axis=1)))
        if f_patient_n is not None:
            Fp = np.asarray(f_patient_n, dtype=float).reshape(-1, 3)
            W_r = float(np.trapezoid(np.sum(F * vel, axis=1), t))
            W_p = float(np.trapezoid(np.sum(Fp * vel, axis=1), t))
            work_share = W_r / (W_r + W_p) if (W_r + W_p) != 0.0 else None

    distance = float(np.linalg.norm(target - start))
    path = float(np.sum(np.linalg.norm(np.diff(x, axis=0), axis=1)))
    path_ratio = path / distance if distance > 0.0 else None

    if v_peak < min_peak_speed_m_s:
        out = {**empty, "path_length_ratio": path_ratio, "peak_speed_m_s": 0.0}
        return ReachMetrics(**{**out, "mean_robot_force_n": robot_force})

    thr = threshold_frac * v_peak
    above = np.flatnonzero(speed >= thr)
    i_on, i_off = int(above[0]), int(above[-1])
    onset = float(t[0]) if i_on == 0 else _crossing_time(t, speed, i_on - 1, i_on, thr)
    offset = (
        float(t[-1]) if i_off == t.size - 1 else _crossing_time(t, speed, i_off, i_off + 1, thr)
    )

    seg = speed[i_on : i_off + 1]
    t_seg = t[i_on : i_off + 1]
    mean_speed = (
        float(np.trapezoid(seg, t_seg) / (t_seg[-1] - t_seg[0])) if seg.size > 1 else float(seg[0])
    )

    # Speed peaks: interior local maxima of the movement's speed above the threshold.
    inner = seg[1:-1]
    is_peak = (inner > seg[:-2]) & (inner >= seg[2:]) & (inner >= thr)
    n_peaks = max(1, int(np.count_nonzero(is_peak)))

    # End of the first submovement: the first speed minimum after the first peak
    # (the offset if the speed never dips).
    peaks = np.flatnonzero(is_peak) + 1 + i_on
    first_peak = int(peaks[0]) if peaks.size else i_peak
    i_end = i_off
    for i in range(first_peak + 1, i_off):
        if speed[i] < speed[i - 1] and speed[i] <= speed[i + 1]:
            i_end = i
            break
    ide = _angle_deg(target - start, x[i_end] - start)

    # Smoothness on a uniform grid over the movement (the samples may jitter).
    fs = 1.0 / float(np.median(np.diff(t_seg))) if seg.size > 1 else 0.0
    sp = lj = None
    if seg.size >= 8:
        tu = np.arange(t_seg[0], t_seg[-1] + 0.5 / fs, 1.0 / fs)
        vu = np.interp(tu, t_seg, seg)
        sp = sparc(vu, fs)
        try:
            lj = ldlj(vu, fs)
        except ValueError:
            lj = None

    return ReachMetrics(
        speed_threshold_m_s=thr,
        onset_s=onset,
        offset_s=offset,
        reaction_time_s=onset - shown,
        movement_time_s=offset - onset,
        path_length_ratio=path_ratio,
        peak_speed_m_s=v_peak,
        speed_metric=mean_speed / v_peak,
        n_speed_peaks=n_peaks,
        initial_direction_error_deg=ide,
        sparc=sp,
        ldlj=lj,
        mean_robot_force_n=robot_force,
        robot_work_share=work_share,
    )
