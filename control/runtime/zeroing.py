"""Zeroing the chamber pressure transducers against atmosphere while the rig is vented.

The force the controller computes from its chamber pressures (eq. 12) is what the force
law (eqs. 14-19) drives to the desired force, and the leakage adaptation (eq. 18) drives
the *measured* force error to zero: a fixed transducer offset ``e`` therefore goes
straight into the true rod force as ``a_A e_A - a_B e_B``. A real rig zeroes its
transducers in a known state; the only one the runtime can be sure of is the safe state
(every valve at 0 V, every chamber open to the exhaust), in which each chamber reads
atmosphere plus its offset.

The procedure (one :class:`PressureZeroing` per runtime, fed one reading per tick):

1. **venting**: the valves hold the safe state for at least ``vent_s`` (from the rig
   coming up, a reset or a re-zero request);
2. **averaging**: the chamber readings are averaged over ``window_s``, in two halves; the
   window counts as steady when, on every channel, the two halves' means differ by less
   than ``steady_pa`` plus four standard errors of that difference (the noise taken
   from successive differences, so that slow changes do not count as noise). The joint
   potentiometers must be steady by the same rule, with ``steady_pot_v``: an arm the
   patient moves changes the chamber volumes, and a vented chamber whose volume changes
   is pumped above or below atmosphere, which the zero would take for offset, while the
   pressure rule alone misses a steady motion, which pumps both halves of the window
   alike. A chamber still venting, or a moving arm, fails this and the window starts
   again (a rig without joints, such as the cylinder bench, has no potentiometer to
   check). Neither rule sees a motion symmetric about the window's middle (the hand
   turning back half-way through it): such a window is taken as steady;
3. the per-channel offset is the window's mean less the controller's atmospheric
   pressure ``p_atm`` (what eq. 12 takes a vented chamber to be); an offset beyond
   ``max_offset_pa`` is not applied: it is reported as a supervisor trip naming the
   channel. With no steady window within ``timeout_s`` the zeroing trips too, naming
   the chamber that was not steady, or the joint when only the arm kept moving.

Once done, :meth:`PressureZeroing.correct` subtracts the offsets from every chamber
reading before the supervisor and the controller see it.

With the supply on, each valve's supply-side leakage holds a vented chamber a little
above atmosphere (1-2 kPa on the simulated rig, growing about with the square of the
leakage, see ``docs/simulated-rig.md``); that excess is read as part of the offset, so
after such a zero a chamber reads that much *below* its true pressure. With the supply
shut (a shut-off valve ahead of the servovalves), nothing holds the chambers above
atmosphere and the zero is exact. A rig that can shut its own supply (``set_supply``:
the simulated rigs) has it shut by the runtime for the zeroing and opened again after
(``ZeroingSettings.shut_supply``); on a real rig the operator closes the valve. Either
way the runtime sees it: when the supply transducer read below
``p_atm + SUPPLY_SHUT_GAUGE_PA`` throughout the accepted window, the zero is marked
``supply_shut`` and the supply transducer, vented too, is zeroed with the chambers
(otherwise its offset is kept from the last such zero, zero at first). A task is not
started while the supply is shut by anyone but the runtime
(:class:`control.runtime.loop.Runtime` refuses it, naming the supply).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np

from control.rig.base import Reading
from control.runtime.supervisor import Rule, Trip

__all__ = ["SUPPLY_SHUT_GAUGE_PA", "PressureZeroing", "ZeroState", "ZeroingSettings",
           "supply_reads_shut"]

#: A supply transducer reading less than this above atmosphere means the supply is shut,
#: Pa. Far below any working supply (the paper's 690 kPa) and far above the
#: transducer's own error (1.75-7 kPa, physics.md).
SUPPLY_SHUT_GAUGE_PA = 50e3


def supply_reads_shut(p_supply_pa: float, p_atm_pa: float) -> bool:
    """The supply transducer says the supply is shut (under ``SUPPLY_SHUT_GAUGE_PA``)."""
    return p_supply_pa < p_atm_pa + SUPPLY_SHUT_GAUGE_PA


class ZeroState(enum.Enum):
    """Where the zeroing is."""

    OFF = "off"  #: disabled: readings pass unchanged
    VENTING = "venting"  #: waiting for the chambers to have vented for ``vent_s``
    AVERAGING = "averaging"  #: averaging a window of vented readings
    DONE = "done"  #: offsets found and applied to every reading
    FAILED = "failed"  #: an implausible offset or no steady window: a trip was raised


@dataclass(frozen=True)
class ZeroingSettings:
    """Timing and bounds of the zeroing.

    Attributes
    ----------
    vent_s
        Time in the safe state before averaging starts, s. From supply pressure a chamber
        of the arm or the bench vents through a fully open valve to within about 2 kPa of
        its final value in 0.3-0.5 s (measured on the simulated rig); 0.5 s lets most
        of that go, and the steadiness test catches a chamber still venting.
    window_s
        Averaging window, s. 0.2 s (200 samples at 1 kHz) brings 0.7 kPa rms transducer
        noise down to a 50 Pa standard error, well under the offsets it removes.
    steady_pa
        Allowed difference between the chamber pressures' means of the window's two
        halves beyond four of its standard errors, Pa.
    steady_pot_v
        The same for the joint potentiometer voltages, V. 0.05 V is 26 mrad (1.5 deg) at
        the arm's 1.91 V/rad: a mean joint speed of about 0.26 rad/s between the halves
        of the 0.2 s window, which on the simulated arm pumps its vented chambers by
        some 150-300 Pa, about ``steady_pa``. Measured on the simulated arm (seeds
        0-9): left to fall onto its stops or a table, it zeroes after 1.3-1.9 s with
        50-240 Pa of pumping in the zero, against 0.7-1.3 s and 160-880 Pa with the
        pressures alone; held still (``zero_transducers``) it zeroes after 0.7 s as
        before; a patient oscillating the hand (5 cm, 1 Hz) is never steady and trips.
        A still arm's potentiometers stay within a few mV (a few LSB of noise and the
        slow creep of a vented arm at rest).
    max_offset_pa
        Largest offset accepted, Pa. Transducers of 0.25-1 % FS on a 700 kPa range are
        accurate to 1.75-7 kPa (``physics.md``); valve leakage can hold a vented chamber
        a few kPa above atmosphere. 20 kPa is about three times the worst stated
        accuracy: beyond it the transducer, its scaling or its channel is wrong, or the
        chamber is not venting, and no offset should hide that.
    timeout_s
        Trip when no steady window was found this long after zeroing began, s.
    shut_supply
        On a rig that can shut its own supply (one with ``set_supply``, the simulated
        rigs), the runtime shuts it while zeroing and opens it again afterwards, so the
        zero is exact; a real rig's operator closes its shut-off valve by hand.
    """

    vent_s: float = 0.5
    window_s: float = 0.2
    steady_pa: float = 300.0
    steady_pot_v: float = 0.05
    max_offset_pa: float = 20e3
    timeout_s: float = 10.0
    shut_supply: bool = True

    def __post_init__(self) -> None:
        if not isinstance(self.shut_supply, bool):
            raise ValueError(f"zeroing shut_supply must be true or false, "
                             f"got {self.shut_supply!r}")
        for name in ("vent_s", "window_s", "steady_pa", "steady_pot_v", "max_offset_pa",
                     "timeout_s"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
                raise ValueError(f"zeroing {name} must be a finite number >= 0, got {v!r}")
        if self.window_s <= 0 or self.max_offset_pa <= 0:
            raise ValueError("zeroing window_s and max_offset_pa must be positive")


def _channel_name(i: int) -> str:
    """Chamber ``2k`` is cylinder ``k``'s cap side (A), ``2k + 1`` its rod side (B)."""
    return f"chamber {i} (cylinder {i // 2}, side {'AB'[i % 2]})"


class PressureZeroing:
    """Per-channel chamber transducer offsets found while the rig is vented.

    Parameters
    ----------
    n_chambers
        Number of chamber transducers.
    p_atm_pa
        The pressure a vented chamber should read, Pa absolute (the controller's).
    period_s
        Loop period, s (one reading per tick).
    settings
        Timing and bounds; ``None`` disables zeroing (offsets stay zero).
    n_joints
        Number of joint potentiometers that must be steady too (0: none, a bench).
    """

    def __init__(self, n_chambers: int, p_atm_pa: float, period_s: float,
                 settings: ZeroingSettings | None = None, n_joints: int = 0) -> None:
        self.n = int(n_chambers)
        self.n_joints = int(n_joints)
        self.p_atm_pa = float(p_atm_pa)
        self.settings = settings
        self.offset_pa = np.zeros(self.n)  #: applied offsets (zero until DONE)
        #: Offset of the supply transducer, Pa: found only by a zero with the supply shut.
        self.supply_offset_pa = 0.0
        #: The last accepted zero was taken with the supply shut (an exact zero).
        self.supply_shut = False
        self._n_vent = round(settings.vent_s / period_s) if settings else 0
        self._n_half = max(1, round(settings.window_s / period_s / 2)) if settings else 1
        self._n_timeout = round(settings.timeout_s / period_s) if settings else 0
        # The window's statistics run over the chambers (Pa) then the joints (V) alike;
        # each channel has its own allowance.
        m = self.n + self.n_joints
        self._allow = np.zeros(m)
        if settings is not None:
            self._allow[: self.n] = settings.steady_pa
            self._allow[self.n :] = settings.steady_pot_v
        self._x = np.zeros(m)  # this tick's sample: pressures, then potentiometers
        self._p0 = np.zeros(m)
        self._sum = np.zeros((2, m))
        self._sumdd = np.zeros(m)  # squared differences of successive samples
        self._prev = np.zeros(m)
        self._d = np.zeros(m)
        self._last_excess = np.zeros(m)  # by how much the last window was not steady
        self.windows_rejected = 0  #: windows that were not steady since the last start
        self.noise_pa = np.zeros(self.n)  #: standard deviation seen in the accepted window
        self.state = ZeroState.OFF
        self.restart()

    @property
    def state(self) -> ZeroState:
        """Where the zeroing is."""
        return self._state

    @state.setter
    def state(self, value: ZeroState) -> None:
        self._state = value
        # plain attributes: the loop reads them every tick
        #: The offsets are final (or zeroing is off): tasks may start.
        self.done = value in (ZeroState.DONE, ZeroState.OFF)
        #: Readings are still to be fed (venting or averaging).
        self.in_progress = value in (ZeroState.VENTING, ZeroState.AVERAGING)

    def restart(self) -> None:
        """Begin again from the venting phase.

        The offsets applied so far (zeros before the first success) stay applied until
        new ones are found; :attr:`done` is False meanwhile, so no task starts.
        """
        if self.settings is None:
            self.state = ZeroState.OFF
            return
        self.state = ZeroState.VENTING
        self._ticks = 0  # ticks vented since the start
        self._k = 0  # samples in the current window
        self._sup_sum = 0.0  # the supply transducer over the window: sum and largest
        self._sup_max = -math.inf
        self.windows_rejected = 0

    def feed(self, p_chamber_pa: np.ndarray, pot_v: np.ndarray | None = None,
             p_supply_pa: float = math.inf) -> Trip | None:
        """One raw, healthy reading taken with the valves in the safe state.

        Parameters
        ----------
        p_chamber_pa
            Raw chamber pressures, Pa absolute, shape ``(n_chambers,)``.
        pot_v
            Joint potentiometer voltages, V, shape ``(n_joints,)``; may be omitted (or
            empty) when ``n_joints`` is 0.
        p_supply_pa
            Raw supply transducer reading, Pa absolute (omitted: taken as on).

        Returns
        -------
        Trip or None
            A :class:`Trip` (rule ``PRESSURE_ZERO``) when zeroing fails, else None; check
            :attr:`done` afterwards.
        """
        if not self.in_progress:
            return None
        self._ticks += 1
        if self.state is ZeroState.VENTING:
            if self._ticks < self._n_vent:
                return None
            self.state = ZeroState.AVERAGING
            self._k = 0
        x = self._x
        x[: self.n] = p_chamber_pa
        if self.n_joints:
            x[self.n :] = pot_v
        if self._k == 0:
            self._p0[:] = x
            self._prev[:] = x
            self._sum[:] = 0.0
            self._sumdd[:] = 0.0
            self._sup_sum = 0.0
            self._sup_max = -math.inf
        self._sup_sum += p_supply_pa
        self._sup_max = max(self._sup_max, p_supply_pa)
        np.subtract(x, self._p0, out=self._d)
        self._sum[0 if self._k < self._n_half else 1] += self._d
        np.subtract(x, self._prev, out=self._d)
        self._sumdd += self._d * self._d
        self._prev[:] = x
        self._k += 1
        if self._k < 2 * self._n_half:
            if self._ticks > self._n_timeout:
                return self._not_steady(None)
            return None
        return self._finish_window()

    def _finish_window(self) -> Trip | None:
        s = self.settings
        nh = self._n_half
        n = 2 * nh
        m1 = self._sum[0] / nh
        m2 = self._sum[1] / nh
        mean_d = (m1 + m2) / 2.0
        # Each sensor's noise from successive differences, E[(x_k - x_k-1)^2] = 2 sd^2 for
        # white noise: a drift, a step or a slow oscillation (an arm moving) hardly enters
        # it, so it cannot widen the tolerance that is meant to catch them.
        sd = np.sqrt(self._sumdd / (2.0 * max(n - 1, 1)))
        drift = np.abs(m2 - m1)
        tol = self._allow + 4.0 * sd * math.sqrt(2.0 / nh)
        self._k = 0
        if np.any(drift > tol):
            self.windows_rejected += 1
            self._last_excess[:] = drift - tol
            if self._ticks > self._n_timeout:
                return self._not_steady(drift - tol)
            return None
        offset = (self._p0 + mean_d)[: self.n] - self.p_atm_pa
        shut = supply_reads_shut(self._sup_max, self.p_atm_pa)
        sup_offset = self._sup_sum / n - self.p_atm_pa if shut else self.supply_offset_pa
        worst = int(np.argmax(np.abs(offset)))
        if abs(offset[worst]) > s.max_offset_pa or abs(sup_offset) > s.max_offset_pa:
            self.state = ZeroState.FAILED
            what, value = ((_channel_name(worst), offset[worst])
                           if abs(offset[worst]) > s.max_offset_pa
                           else ("the supply transducer", sup_offset))
            advice = "" if shut else "; shut the supply and zero again to tell leakage apart"
            return Trip(Rule.PRESSURE_ZERO,
                        f"pressure zeroing: {what} reads {value / 1e3:+.1f} kPa from "
                        f"atmosphere while vented (limit {s.max_offset_pa / 1e3:g} kPa)"
                        f"{advice}",
                        {"channel": worst, "offset_pa": offset.tolist(),
                         "limit_pa": s.max_offset_pa, "supply_shut": shut})
        self.offset_pa[:] = offset
        self.supply_offset_pa = float(sup_offset)
        self.supply_shut = bool(shut)
        self.noise_pa[:] = sd[: self.n]
        self.state = ZeroState.DONE
        return None

    def _not_steady(self, excess: np.ndarray | None) -> Trip:
        self.state = ZeroState.FAILED
        s = self.settings
        if excess is None:  # timed out inside a window: the last rejected one's excess
            excess = self._last_excess
        data = {"timeout_s": s.timeout_s, "windows_rejected": self.windows_rejected}
        chambers, joints = excess[: self.n], excess[self.n :]
        if joints.size and np.max(chambers) <= 0.0 < np.max(joints):  # only the arm moved
            worst = int(np.argmax(joints))
            what = f"joint {worst} potentiometer (the arm moved)"
            data["joint"] = worst
        else:  # a chamber failed (or no window was judged yet)
            worst = int(np.argmax(chambers))
            what = _channel_name(worst)
            data["channel"] = worst
        return Trip(Rule.PRESSURE_ZERO,
                    f"pressure zeroing: {what} not steady after {s.timeout_s:g} s vented",
                    data)

    def correct(self, reading: Reading) -> Reading:
        """``reading`` with the offsets taken off its pressures (a new Reading;
        the rig's own arrays are never changed: a rig may hand the same one back)."""
        r = reading
        return Reading(r.seq, r.t_s, r.pot_v, r.accel_v, r.p_chamber_pa - self.offset_pa,
                       r.p_supply_pa - self.supply_offset_pa, r.force_n, r.flow_slpm,
                       r.fault)

    def status(self) -> dict:
        """Plain JSON for events: the state, the offsets and the window's noise, Pa."""
        return {"state": self.state.value, "offset_pa": self.offset_pa.tolist(),
                "noise_pa": self.noise_pa.tolist(), "windows_rejected": self.windows_rejected,
                "supply_shut": self.supply_shut, "supply_offset_pa": self.supply_offset_pa}
