"""Desired trajectories: minimum jerk, back and forth, sine with a gradual start, force sine.

Each trajectory is a pure function of time returning position, velocity and
acceleration (the position law needs x_d, x_d_dot and, through w_dot, x_d_ddot).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = [
    "ForceSine",
    "MinJerk",
    "MinJerkBackForth",
    "Sine",
    "min_jerk_duration",
    "min_jerk_profile",
]

#: Peak speed of a minimum-jerk move is 1.875 D / T.
MIN_JERK_PEAK_FACTOR = 1.875


def min_jerk_profile(tau: float) -> tuple[float, float, float]:
    """Normalized minimum-jerk blend s(tau), s', s'' for tau in [0, 1] (clamped outside)."""
    if tau <= 0.0:
        return 0.0, 0.0, 0.0
    if tau >= 1.0:
        return 1.0, 0.0, 0.0
    t2 = tau * tau
    t3 = t2 * tau
    s = t3 * (10.0 - 15.0 * tau + 6.0 * t2)
    ds = 30.0 * t2 * (1.0 - tau) ** 2
    dds = 60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau)
    return s, ds, dds


def min_jerk_duration(distance_m: float, peak_speed_m_s: float) -> float:
    """Duration of a minimum-jerk move of ``distance_m`` whose peak speed is given."""
    if peak_speed_m_s <= 0:
        raise ValueError("peak speed must be positive")
    return MIN_JERK_PEAK_FACTOR * distance_m / peak_speed_m_s


@dataclass(frozen=True)
class MinJerk:
    """A minimum-jerk move from ``x0`` to ``x1`` (4-vectors) starting at ``t0_s``."""

    x0: np.ndarray
    x1: np.ndarray
    t0_s: float
    duration_s: float

    def __call__(self, t_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        tau = (t_s - self.t0_s) / self.duration_s
        s, ds, dds = min_jerk_profile(tau)
        d = self.x1 - self.x0
        T = self.duration_s
        return self.x0 + s * d, (ds / T) * d, (dds / (T * T)) * d

    def done(self, t_s: float) -> bool:
        return t_s >= self.t0_s + self.duration_s


@dataclass(frozen=True)
class MinJerkBackForth:
    """Repeated minimum-jerk moves between ``x_a`` and ``x_b`` (Fig. 15), no dwell."""

    x_a: np.ndarray
    x_b: np.ndarray
    t0_s: float
    duration_s: float

    def __call__(self, t_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if t_s <= self.t0_s:
            return self.x_a.copy(), np.zeros(self.x_a.shape), np.zeros(self.x_a.shape)
        k, rem = divmod(t_s - self.t0_s, self.duration_s)
        forward = int(k) % 2 == 0
        x0, x1 = (self.x_a, self.x_b) if forward else (self.x_b, self.x_a)
        return MinJerk(x0, x1, 0.0, self.duration_s)(rem)


@dataclass(frozen=True)
class Sine:
    """A sine about ``centre`` on one axis, introduced gradually (Fig. 14).

    The amplitude grows with a minimum-jerk blend over ``fade_in_s`` so that position,
    velocity and acceleration all start at rest.
    """

    centre: np.ndarray
    axis: int
    amplitude_m: float
    frequency_hz: float
    fade_in_s: float = 0.0
    t0_s: float = 0.0

    def __call__(self, t_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        t = t_s - self.t0_s
        x = self.centre.copy()
        xd = np.zeros(x.shape)  # np.zeros_like costs ten times more on a 4-vector
        xdd = np.zeros(x.shape)
        if t <= 0:
            return x, xd, xdd
        w = 2.0 * math.pi * self.frequency_hz
        if self.fade_in_s > 0:
            s, ds, dds = min_jerk_profile(t / self.fade_in_s)
            ds /= self.fade_in_s
            dds /= self.fade_in_s**2
        else:
            s, ds, dds = 1.0, 0.0, 0.0
        A = self.amplitude_m
        sn, cs = math.sin(w * t), math.cos(w * t)
        x[self.axis] += A * s * sn
        xd[self.axis] = A * (ds * sn + s * w * cs)
        xdd[self.axis] = A * (dds * sn + 2.0 * ds * w * cs - s * w * w * sn)
        return x, xd, xdd


@dataclass(frozen=True)
class ForceSine:
    """A desired cylinder force ``offset + amplitude sin(2 pi f t)`` and its rate."""

    amplitude_n: float
    frequency_hz: float
    offset_n: float = 0.0
    t0_s: float = 0.0

    def __call__(self, t_s: float) -> tuple[float, float]:
        t = max(t_s - self.t0_s, 0.0)
        w = 2.0 * math.pi * self.frequency_hz
        return (
            self.offset_n + self.amplitude_n * math.sin(w * t),
            self.amplitude_n * w * math.cos(w * t),
        )
