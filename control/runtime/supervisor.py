"""The safety supervisor: limits checked on the real-time side, every tick.

Each rule has a code; the per-tick check is one compiled function returning the first
rule that tripped (0 when all hold), so the check costs microseconds. The message and
the tripping values are built only when a rule trips. A trip puts the rig in its safe
state within the same tick; leaving it needs an explicit reset (see the runtime).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

import numba
import numpy as np

from control.params.physical import P_ATM_PA
from control.runtime.api import json_safe

__all__ = ["Rule", "SafetyLimits", "Supervisor", "Trip"]


class Rule(enum.IntEnum):
    """Supervisor rules, in the order they are checked."""

    OK = 0
    SENSOR_NAN = 1
    POT_RANGE = 2
    ACCEL_RANGE = 3
    PRESSURE_RANGE = 4
    STALE = 5
    STUCK = 6
    OVERPRESSURE = 7
    WORKSPACE = 8
    HAND_SPEED = 9
    TASK_FORCE = 10
    CYLINDER_FORCE = 11
    ASSIST_RATE = 12
    A_HAT_CAP = 13
    OVERRUN = 14
    RIG_LOST = 15
    CONTROLLER_NAN = 16
    RIG_FAULT = 17
    PRESSURE_ZERO = 18  #: transducer zeroing failed (control.runtime.zeroing)


@dataclass(frozen=True)
class SafetyLimits:
    """Every limit the supervisor enforces, with units.

    Workspace bounds are in the shoulder frame (m); the defaults are set by the
    runtime from the RBF grid (the grid's extent plus a margin).
    """

    workspace_min_m: np.ndarray = field(default_factory=lambda: np.array([-1.0, -1.0, -1.0]))
    workspace_max_m: np.ndarray = field(default_factory=lambda: np.array([1.0, 1.0, 1.0]))
    #: Hand speed limit, m/s. Training reaches stay under 0.5 m/s, but the compliance the
    #: paper designs for (109 N/m: a sudden 40 N load moves the hand 37 cm) lets a
    #: relaxing patient's arm sag at 1-1.5 m/s (about F / sqrt(K m) with some damping),
    #: which must not trip: venting would then drop the arm for good. 2 m/s catches a
    #: runaway without tripping on the designed compliance.
    max_hand_speed_m_s: float = 2.0
    max_task_force_n: float = 200.0
    max_cylinder_force_n: float = 1200.0
    #: Chamber pressure limit, Pa absolute (650 kPa gauge: below the 690 kPa supply).
    max_chamber_pressure_pa: float = P_ATM_PA + 650e3
    #: Largest allowed change of the desired task force, N/s (the controller's own slew
    #: limit keeps it lower; this is the safety net).
    max_assist_rate_n_s: float = 4000.0
    #: Cap on every adaptive weight, N.
    max_a_hat_n: float = 150.0
    pot_range_v: tuple[float, float] = (0.05, 9.95)
    accel_range_v: tuple[float, float] = (0.02, 2.98)
    pressure_range_pa: tuple[float, float] = (20e3, 1.3e6)
    #: Ticks without a new reading sequence number before the rig counts as stale.
    stale_ticks: int = 20
    #: Ticks with bit-identical potentiometer and pressure readings before "stuck".
    stuck_ticks: int = 500
    #: A single tick this late trips the supervisor, s.
    max_lateness_s: float = 0.020
    #: This many overruns in a row trip it.
    overrun_burst: int = 50

    def packed(self) -> np.ndarray:
        """The limits the compiled check needs, as one float64 array."""
        return np.array(
            [
                *self.workspace_min_m,
                *self.workspace_max_m,
                self.max_hand_speed_m_s,
                self.max_task_force_n,
                self.max_cylinder_force_n,
                self.max_chamber_pressure_pa,
                self.max_assist_rate_n_s,
                self.max_a_hat_n,
                *self.pot_range_v,
                *self.accel_range_v,
                *self.pressure_range_pa,
            ],
            dtype=np.float64,
        )


@numba.njit(cache=True, error_model="numpy")
def _check_reading(pot_v, accel_v, p_pa, lim):
    for v in pot_v:
        if not np.isfinite(v):
            return 1
    for v in accel_v:
        if not np.isfinite(v):
            return 1
    for v in p_pa:
        if not np.isfinite(v):
            return 1
    for v in pot_v:
        if v < lim[12] or v > lim[13]:
            return 2
    for v in accel_v:
        if v < lim[14] or v > lim[15]:
            return 3
    for v in p_pa:
        if v < lim[16] or v > lim[17]:
            return 4
    for v in p_pa:
        if v > lim[9]:
            return 7
    return 0


@numba.njit(cache=True, error_model="numpy")
def _check_outputs(x_hat, xd_hat, F_des, f_des, dF_des, a_hat, lim, position_task):
    for v in F_des:
        if not np.isfinite(v):
            return 16
    for v in f_des:
        if not np.isfinite(v):
            return 16
    if position_task:
        for i in range(3):
            if x_hat[i] < lim[i] or x_hat[i] > lim[3 + i]:
                return 8
        sp = np.sqrt(xd_hat[0] ** 2 + xd_hat[1] ** 2 + xd_hat[2] ** 2)
        if sp > lim[6]:
            return 9
    if np.sqrt(F_des[0] ** 2 + F_des[1] ** 2 + F_des[2] ** 2) > lim[7]:
        return 10
    for v in f_des:
        if abs(v) > lim[8]:
            return 11
    if np.sqrt(dF_des[0] ** 2 + dF_des[1] ** 2 + dF_des[2] ** 2) > lim[10]:
        return 12
    for v in a_hat:
        if abs(v) > lim[11] * 1.0001:
            return 13
    return 0


@numba.njit(cache=True, error_model="numpy")
def _same_or_copy(raw, last):
    """True when ``raw`` equals ``last`` exactly; otherwise copy it into ``last``."""
    same = True
    for i in range(raw.shape[0]):
        if raw[i] != last[i]:
            same = False
            break
    if not same:
        for i in range(raw.shape[0]):
            last[i] = raw[i]
    return same


@dataclass(frozen=True)
class Trip:
    """A tripped rule with the values that tripped it."""

    rule: Rule
    message: str
    values: dict


class Supervisor:
    """Per-tick safety checks with the memory that stale, stuck and overrun rules need."""

    def __init__(self, limits: SafetyLimits | None = None) -> None:
        self.limits = limits or SafetyLimits()
        self._lim = self.limits.packed()
        self._last_seq = -1
        self._same_seq = 0
        self._last_raw: np.ndarray | None = None
        self._same_raw = 0
        self._overruns_in_row = 0

    def reset(self) -> None:
        """Forget the history (after an operator reset)."""
        self._last_seq = -1
        self._same_seq = 0
        self._last_raw = None
        self._same_raw = 0
        self._overruns_in_row = 0

    def check_reading(self, reading) -> Trip | None:
        """Sensor health: NaN, ranges, stale and stuck signals, overpressure; rig faults."""
        if reading.fault:
            return self._trip(Rule.RIG_FAULT, reading=reading, fault=reading.fault)
        code = _check_reading(reading.pot_v, reading.accel_v, reading.p_chamber_pa, self._lim)
        if code:
            return self._trip(Rule(code), reading=reading)
        if reading.seq == self._last_seq:
            self._same_seq += 1
            if self._same_seq >= self.limits.stale_ticks:
                return self._trip(Rule.STALE, seq=reading.seq, ticks=self._same_seq)
        else:
            self._same_seq = 0
            self._last_seq = reading.seq
            # potentiometers where the rig has them, otherwise the pressure transducers
            raw = reading.pot_v if reading.pot_v.size else reading.p_chamber_pa
            last = self._last_raw
            if last is None or last.shape != raw.shape:
                self._same_raw = 0
                self._last_raw = np.array(raw, dtype=np.float64)
            elif _same_or_copy(raw, last):
                self._same_raw += 1
                if self._same_raw >= self.limits.stuck_ticks:
                    return self._trip(Rule.STUCK, pot_v=raw.tolist(), ticks=self._same_raw)
            else:
                self._same_raw = 0
        return None

    def check_outputs(
        self, x_hat, xd_hat, F_des, f_des, dF_des, a_hat, position_task: bool
    ) -> Trip | None:
        """Workspace, speed, forces, assistance rate, adaptive-weight cap, NaN outputs."""
        code = _check_outputs(x_hat, xd_hat, F_des, f_des, dF_des, a_hat, self._lim, position_task)
        if code:
            rule = Rule(code)
            return self._trip(
                rule,
                x_hat=x_hat[:3].tolist(),
                xd_hat=xd_hat[:3].tolist(),
                F_des=F_des.tolist(),
                f_des=f_des.tolist(),
                dF_des=dF_des[:3].tolist(),
                a_hat_max=float(np.max(np.abs(a_hat))) if a_hat.size else 0.0,
            )
        return None

    def check_timing(self, lateness_s: float, period_s: float) -> Trip | None:
        """Loop overruns: one very late tick, or a burst of late ones."""
        if lateness_s > self.limits.max_lateness_s:
            return self._trip(Rule.OVERRUN, lateness_s=lateness_s)
        if lateness_s > 0.5 * period_s:
            self._overruns_in_row += 1
            if self._overruns_in_row >= self.limits.overrun_burst:
                return self._trip(Rule.OVERRUN, overruns_in_row=self._overruns_in_row)
        else:
            self._overruns_in_row = 0
        return None

    def _trip(self, rule: Rule, reading=None, **values) -> Trip:
        if reading is not None:
            values.update(
                seq=reading.seq,
                pot_v=np.asarray(reading.pot_v).tolist(),
                accel_v=np.asarray(reading.accel_v).tolist(),
                p_chamber_kpa=(np.asarray(reading.p_chamber_pa) / 1e3).tolist(),
            )
        text = rule.name.lower().replace("_", " ")
        return Trip(rule, text, json_safe(values))
