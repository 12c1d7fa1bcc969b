"""What every simulated rig shares: the Rig lifecycle, the clock, the zero-order hold.

A subclass provides the plant (:meth:`SimRigBase._advance`, which integrates a whole
number of substeps) and the sensors (:meth:`SimRigBase._sample`). This class turns
clock time into substeps, holds the last written voltages in between, caps the catch-up
after a stalled clock and keeps the safe state.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from control.clock import Clock
from control.params.physical import P_ATM_PA
from control.rig.base import SAFE_VOLTAGE_V, Command, Reading, RigInfo, RigState
from control.rig.sim.params import SimConfig

__all__ = ["SimRigBase", "leak_conductances"]


def leak_conductances(cfg: SimConfig, n_valves: int,
                      rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Per-valve leakage conductances (supply -> chamber, chamber -> exhaust), m^3/(s Pa).

    Each is ``leak_frac * C`` times a seeded factor ``1 + leak_spread * N(0, 1)``, kept
    above a tenth of the mean, so leakage differs from valve to valve.
    """
    mean = cfg.valve.leak_frac * cfg.valve.C_m3_s_pa
    spread = cfg.valve.leak_spread
    f = 1.0 + spread * rng.standard_normal((2, n_valves))
    f = np.maximum(f, 0.1)
    return mean * f[0], mean * f[1]


@numba.njit(cache=True, error_model="numpy")
def _hold_voltages(u, out):
    """Copy ``u`` clipped to 0-10 V into ``out``; False (and ``out`` untouched) if any
    voltage is not finite."""
    for x in u:
        if not math.isfinite(x):
            return False
    for i in range(u.shape[0]):
        out[i] = min(max(u[i], 0.0), 10.0)
    return True


class SimRigBase:
    """Lifecycle, time keeping and zero-order hold of a simulated rig.

    Parameters
    ----------
    clock
        Time source (``control.clock.SimClock`` or ``WallClock``).
    config
        Plant parameters (defaults when ``None``).
    seed
        Seed of every random draw of this rig (leakage spread, sensor errors, noise).
    info
        What the rig is.
    """

    def __init__(self, clock: Clock, config: SimConfig | None, seed: int,
                 info: RigInfo) -> None:
        self.info = info
        self.clock = clock
        self.config = config if config is not None else SimConfig()
        self.seed = int(seed)
        self.rng = np.random.default_rng(self.seed)
        self._state = RigState.UNCONFIGURED
        self._u = np.full(info.n_chambers, SAFE_VOLTAGE_V)
        self._seq = 0
        self._t0: float | None = None
        self._n_done = 0  # substeps integrated since _t0
        self._n_skipped = 0  # substeps dropped by the catch-up cap
        ic = self.config.integration
        self.dt_sub_s = ic.dt_sub_s
        self._max_sub = max(1, round(ic.max_catchup_s / ic.dt_sub_s))
        self.leak_scale = self.config.rig.leak_scale
        self.supply_on = True
        self.p_supply_pa = self._configured_supply_pa()

    # ------------------------------------------------------------------ lifecycle
    @property
    def state(self) -> RigState:
        """The lifecycle state."""
        return self._state

    def configure(self) -> None:
        """UNCONFIGURED or LOST -> INACTIVE; the plant's time starts at the first call."""
        if self._state in (RigState.UNCONFIGURED, RigState.LOST):
            if self._t0 is None:
                self._t0 = float(self.clock.now())
            self._u[:] = SAFE_VOLTAGE_V
            self._state = RigState.INACTIVE

    def activate(self) -> None:
        """INACTIVE -> ACTIVE."""
        if self._state is not RigState.INACTIVE:
            raise RuntimeError(f"activate() needs an INACTIVE rig, not {self._state.value}")
        self._state = RigState.ACTIVE

    def read(self) -> Reading:
        """Integrate the plant up to ``clock.now()``, then sample every sensor."""
        if self._state in (RigState.UNCONFIGURED, RigState.LOST):
            raise RuntimeError(f"read() on a rig that is {self._state.value}")
        self._catch_up()
        self._seq += 1
        return self._sample(self._seq, self._t0 + self.t_plant_s)

    def write(self, command: Command) -> None:
        """Hold ``command``'s voltages from now on (ignored unless ACTIVE)."""
        if self._state is not RigState.ACTIVE:
            return
        u = command.u_spool_v
        if type(u) is not np.ndarray or u.dtype != np.float64:
            u = np.asarray(u, dtype=np.float64)
        if u.shape != self._u.shape:
            raise ValueError(f"command has shape {u.shape}, expected ({self.info.n_chambers},)")
        self._catch_up()  # the old voltages held until this instant (zero-order hold)
        if not _hold_voltages(u, self._u):
            raise ValueError("command holds a non-finite voltage")

    def safe_state(self) -> None:
        """Every valve to 0 V: all chambers vent to atmosphere."""
        if self._t0 is not None and self._state is not RigState.UNCONFIGURED:
            self._catch_up()
        self._u[:] = SAFE_VOLTAGE_V

    def deactivate(self) -> None:
        """Safe state, then ACTIVE -> INACTIVE."""
        self.safe_state()
        if self._state is RigState.ACTIVE:
            self._state = RigState.INACTIVE

    def close(self) -> None:
        """Safe state and back to UNCONFIGURED (the plant keeps its state)."""
        self.safe_state()
        self._state = RigState.UNCONFIGURED

    # ------------------------------------------------------------------ sim extras
    @property
    def t_plant_s(self) -> float:
        """Plant time since the first ``configure()``, s (catch-up drops excluded)."""
        return (self._n_done + self._n_skipped) * self.dt_sub_s

    @property
    def u_held_v(self) -> np.ndarray:
        """The voltages the valves hold now, V (a copy)."""
        return self._u.copy()

    def set_leak_scale(self, k: float) -> None:
        """Multiply every valve's leakage by ``k`` from now on (1 = as configured)."""
        if not (k >= 0.0 and math.isfinite(k)):
            raise ValueError(f"leak scale must be a finite number >= 0, got {k!r}")
        self.leak_scale = float(k)

    def set_supply(self, on: bool) -> None:
        """Open or shut the supply from now on (a 3/2 shut-off valve ahead of the valves).

        Shut, the valve vents the line downstream of it, so the valves' supply ports see
        atmosphere (the simulation drops it at once: a short line vents in milliseconds)
        and the supply transducer reads atmosphere plus its offset. Opening restores the
        configured supply. The way to zero the chamber transducers exactly
        (:mod:`control.runtime.zeroing`): with the supply shut, no valve leakage holds a
        vented chamber above atmosphere.
        """
        if self._t0 is not None and self._state is not RigState.UNCONFIGURED:
            self._catch_up()  # the old supply held until now
        self.supply_on = bool(on)
        self.p_supply_pa = (self._configured_supply_pa() if self.supply_on
                            else self.config.gas.p_atm_pa)  # the plant's own atmosphere

    def _configured_supply_pa(self) -> float:
        """The supply pressure when open, Pa absolute."""
        return self.config.rig.supply_kpa * 1e3 + P_ATM_PA

    def _leak_mult(self) -> float:
        """Current leakage multiplier: scale times wear since the start."""
        wear = self.config.valve.wear_per_hour * self.t_plant_s / 3600.0
        return self.leak_scale * (1.0 + wear)

    def advance(self, duration_s: float) -> None:
        """Integrate ``duration_s`` of plant time with the held voltages, off the clock.

        For offline experiments and tests that do not want to move a clock; the plant's
        time origin shifts back by the same amount, so ``read()`` still follows the clock.
        """
        if self._t0 is None:
            raise RuntimeError("advance() before configure()")
        n = round(duration_s / self.dt_sub_s)
        if n > 0:
            self._advance(n)
            self._n_done += n
            self._t0 -= n * self.dt_sub_s

    # ------------------------------------------------------------------ internals
    def _catch_up(self) -> None:
        if self._t0 is None:
            return
        target = math.floor((self.clock.now() - self._t0) / self.dt_sub_s + 1e-6)
        n = target - self._n_done - self._n_skipped
        if n <= 0:
            return
        if n > self._max_sub:
            # A stalled clock: integrate the cap and let the rest go.
            self._n_skipped += n - self._max_sub
            n = self._max_sub
        self._advance(n)
        self._n_done += n

    def _advance(self, n_sub: int) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def _sample(self, seq: int, t_s: float) -> Reading:  # pragma: no cover - abstract
        raise NotImplementedError
