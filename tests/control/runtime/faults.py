"""Fault injection for runtime tests: a Rig wrapper and a clock that can run late.

:class:`FaultRig` implements the Rig protocol by delegating to a real (simulated) rig
and altering what ``read`` returns once a fault is armed; it also records every
command written, so a test can see what the runtime sent on the tick a rule tripped.
:class:`LateClock` is a :class:`control.clock.SimClock` whose ``sleep_until`` can
overshoot its deadline, as a preempted thread would.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from control.clock import SimClock
from control.rig.base import Command, Reading, RigInfo, RigLostError, RigState

__all__ = ["FAULTS", "FaultRig", "LateClock"]

#: Faults :meth:`FaultRig.arm` knows.
FAULTS = ("nan_pot", "stuck", "overpressure", "lost", "stale")


class FaultRig:
    """A Rig that passes everything to ``inner`` and corrupts readings on demand.

    Parameters
    ----------
    inner
        The rig to delegate to (a ``SimRig``); its plant keeps running underneath.

    Attributes
    ----------
    fault
        The armed fault (one of :data:`FAULTS`) or ``None``.
    n_faulty
        Readings returned (or refused) since the fault was armed.
    commands
        Every command passed to :meth:`write`, in order.
    """

    def __init__(self, inner: Any) -> None:
        self.inner = inner
        self.info: RigInfo = inner.info
        self.fault: str | None = None
        self.n_faulty = 0
        self.commands: list[Command] = []
        self.safe_calls = 0
        self._frozen: Reading | None = None
        self._last: Reading | None = None
        self._opts: dict[str, float] = {}

    # ------------------------------------------------------------------ injection
    def arm(self, fault: str, **opts: float) -> None:
        """Corrupt readings from the next ``read`` on.

        ``nan_pot``: potentiometer ``channel`` (default 0) reads NaN.
        ``stuck``: every sensor repeats the next real reading; the sequence number
        still advances. ``overpressure``: chamber ``channel`` reads ``pressure_pa``.
        ``lost``: ``read`` raises
        :class:`RigLostError`. ``stale``: ``read`` returns the last reading again, same
        sequence number and all.
        """
        if fault not in FAULTS:
            raise ValueError(f"unknown fault {fault!r}; known: {', '.join(FAULTS)}")
        self.fault = fault
        self.n_faulty = 0
        self._frozen = None
        self._opts = dict(opts)

    def clear(self) -> None:
        """Healthy readings again."""
        self.fault = None
        self.n_faulty = 0
        self._frozen = None

    # ------------------------------------------------------------------ Rig protocol
    @property
    def state(self) -> RigState:
        return self.inner.state

    def configure(self) -> None:
        self.inner.configure()

    def activate(self) -> None:
        self.inner.activate()

    def read(self) -> Reading:
        f = self.fault
        if f == "lost":
            self.n_faulty += 1
            raise RigLostError("injected: the rig stopped answering")
        if f == "stale" and self._last is not None:
            self.n_faulty += 1
            return self._last  # same object: same seq, same values
        real = self.inner.read()
        out = real
        if f is not None:
            self.n_faulty += 1
            ch = int(self._opts.get("channel", 0))
            if f == "nan_pot":
                pot = real.pot_v.copy()
                pot[ch] = np.nan
                out = dataclasses.replace(real, pot_v=pot)
            elif f == "stuck":
                if self._frozen is None:
                    self._frozen = real
                fr = self._frozen
                out = dataclasses.replace(fr, seq=real.seq, t_s=real.t_s,
                                          pot_v=fr.pot_v.copy(), accel_v=fr.accel_v.copy(),
                                          p_chamber_pa=fr.p_chamber_pa.copy())
            elif f == "overpressure":
                p = real.p_chamber_pa.copy()
                p[ch] = float(self._opts["pressure_pa"])
                out = dataclasses.replace(real, p_chamber_pa=p)
        self._last = out
        return out

    def write(self, command: Command) -> None:
        self.commands.append(command)
        self.inner.write(command)

    def safe_state(self) -> None:
        self.safe_calls += 1
        self.inner.safe_state()

    def deactivate(self) -> None:
        self.inner.deactivate()

    def close(self) -> None:
        self.inner.close()


class LateClock(SimClock):
    """A simulated clock whose ``sleep_until`` can wake late.

    ``late_once(d)`` makes the next sleep overshoot by ``d`` s; ``late_every(d)`` makes
    every sleep overshoot by ``d`` s until ``on_time()``.
    """

    def __init__(self, t0_s: float = 0.0) -> None:
        super().__init__(t0_s)
        self._once = 0.0
        self._every = 0.0

    def late_once(self, delay_s: float) -> None:
        self._once = float(delay_s)

    def late_every(self, delay_s: float) -> None:
        self._every = float(delay_s)

    def on_time(self) -> None:
        self._once = 0.0
        self._every = 0.0

    def sleep_until(self, t_s: float) -> None:
        extra = self._once + self._every
        self._once = 0.0
        super().sleep_until(t_s + extra)
