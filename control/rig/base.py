"""The Rig interface: lifecycle, sensor readings, valve commands and the safe state.

Modelled on ros2_control's hardware interface: the runtime calls ``read`` and ``write``
once per tick and never knows whether the rig is simulated or real.

Lifecycle::

    UNCONFIGURED --configure()--> INACTIVE --activate()--> ACTIVE
         ^                           ^   <--deactivate()--   |
         |                           +------ (safe state) ---+
         +-------------- LOST (the rig stopped answering; configure() again)

``read`` works in INACTIVE and ACTIVE (readings flow, no commands in INACTIVE); ``write``
is applied only in ACTIVE. ``deactivate`` and ``safe_state`` put every valve at 0 V, which
opens each chamber to the exhaust: all chambers vent to atmosphere, the arm is free and
no energy stays stored in compressed air. That is the rig's defined safe state.

Channel order, for every rig: chamber ``2k`` is cylinder ``k``'s cap side (A, non-rod),
chamber ``2k + 1`` its rod side (B); valve ``i`` feeds chamber ``i``.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from control.params.physical import P_ATM_PA, P_SUPPLY_PA, U_MIN_V

__all__ = [
    "SAFE_VOLTAGE_V",
    "Command",
    "MockRig",
    "Reading",
    "Rig",
    "RigInfo",
    "RigLostError",
    "RigState",
]

#: Spool voltage of the safe state: full opening from chamber to exhaust.
SAFE_VOLTAGE_V = U_MIN_V


class RigState(enum.Enum):
    """Lifecycle state of a rig."""

    UNCONFIGURED = "unconfigured"
    INACTIVE = "inactive"
    ACTIVE = "active"
    LOST = "lost"


class RigLostError(RuntimeError):
    """The rig has stopped answering (``read`` raises it once the silence is too long)."""


@dataclass(frozen=True, slots=True)
class RigInfo:
    """What a rig is: its kind and how many channels each reading and command carries.

    Attributes
    ----------
    kind
        ``"arm"`` (Pneu-WREX), ``"cylinder"`` (one cylinder with the rod held) or
        ``"valve_bench"`` (two valves in series around one chamber, Fig. 7).
    n_cylinders
        Number of double-acting cylinders (4 on the arm).
    n_chambers
        Number of chambers and valves (8 on the arm).
    n_joints
        Number of potentiometers (actuated joints).
    n_accel
        Number of accelerometer channels.
    name
        Free text: ``"sim"``, ``"udp://host:port"``, a serial number.
    """

    kind: str
    n_cylinders: int
    n_chambers: int
    n_joints: int
    n_accel: int
    name: str = ""


ARM_INFO = RigInfo("arm", n_cylinders=4, n_chambers=8, n_joints=4, n_accel=4, name="arm")


@dataclass(frozen=True, slots=True)
class Reading:
    """One sample of every sensor of a rig.

    Attributes
    ----------
    seq
        Sequence number, increasing by one per reading the rig produced.
    t_s
        Rig timestamp of the sample, s.
    pot_v
        Joint potentiometer voltages, V, shape ``(n_joints,)``.
    accel_v
        Accelerometer channel voltages, V, shape ``(n_accel,)``.
    p_chamber_pa
        Chamber pressures, Pa absolute, shape ``(n_chambers,)``.
    p_supply_pa
        Supply pressure, Pa absolute.
    force_n
        Load-cell force on a bench (NaN on a rig without one), N.
    flow_slpm
        Flow-sensor reading on the valve bench (NaN elsewhere), standard l/min.
    fault
        Faults the rig reports about itself ("" when healthy), e.g. a real rig's
        hardware e-stop chain or converter fault; the supervisor trips on any.
    """

    seq: int
    t_s: float
    pot_v: np.ndarray
    accel_v: np.ndarray
    p_chamber_pa: np.ndarray
    p_supply_pa: float
    force_n: float = float("nan")
    flow_slpm: float = float("nan")
    fault: str = ""


@dataclass(frozen=True, slots=True)
class Command:
    """Spool voltages for every valve, V, shape ``(n_chambers,)``, 0-10 V, 5 V centred."""

    seq: int
    u_spool_v: np.ndarray


@runtime_checkable
class Rig(Protocol):
    """What the runtime needs from a rig, simulated or real."""

    info: RigInfo

    @property
    def state(self) -> RigState:
        """The lifecycle state."""
        ...

    def configure(self) -> None:
        """Open connections and check the rig; UNCONFIGURED or LOST -> INACTIVE."""
        ...

    def activate(self) -> None:
        """Accept commands from now on; INACTIVE -> ACTIVE."""
        ...

    def read(self) -> Reading:
        """The newest reading (raises :class:`RigLostError` when the rig is silent too long)."""
        ...

    def write(self, command: Command) -> None:
        """Send valve voltages (ignored unless ACTIVE)."""
        ...

    def safe_state(self) -> None:
        """Vent every chamber at once; stays in the current lifecycle state."""
        ...

    def deactivate(self) -> None:
        """Safe state, then ACTIVE -> INACTIVE."""
        ...

    def close(self) -> None:
        """Release resources (sockets, processes)."""
        ...


def safe_command(seq: int, n_chambers: int) -> Command:
    """The safe-state command: every valve at 0 V (chambers to exhaust)."""
    return Command(seq, np.full(n_chambers, SAFE_VOLTAGE_V))


@dataclass
class MockRig:
    """A rig that mirrors commands, for tests of the plumbing.

    Each ``read`` reports the last applied voltages in place of pressures (as
    ``P_ATM_PA + u * 1e4``) so a test can see a command come back; potentiometers and
    accelerometers read ``pot_v`` and ``accel_v``, which a test may set.
    """

    info: RigInfo = ARM_INFO
    pot_v: np.ndarray = field(default_factory=lambda: np.full(4, 5.0))
    accel_v: np.ndarray = field(default_factory=lambda: np.full(4, 1.5))
    dt_s: float = 0.001
    _state: RigState = RigState.UNCONFIGURED
    _seq: int = 0
    _u: np.ndarray = field(default_factory=lambda: np.full(8, SAFE_VOLTAGE_V))
    writes: int = 0

    @property
    def state(self) -> RigState:
        return self._state

    def configure(self) -> None:
        self._state = RigState.INACTIVE

    def activate(self) -> None:
        if self._state is not RigState.INACTIVE:
            raise RuntimeError(f"activate() needs an INACTIVE rig, not {self._state.value}")
        self._state = RigState.ACTIVE

    def read(self) -> Reading:
        if self._state in (RigState.UNCONFIGURED, RigState.LOST):
            raise RuntimeError(f"read() on a rig that is {self._state.value}")
        self._seq += 1
        return Reading(
            seq=self._seq,
            t_s=self._seq * self.dt_s,
            pot_v=self.pot_v.copy(),
            accel_v=self.accel_v.copy(),
            p_chamber_pa=P_ATM_PA + self._u * 1e4,
            p_supply_pa=P_SUPPLY_PA,
        )

    def write(self, command: Command) -> None:
        if self._state is RigState.ACTIVE:
            self._u = np.clip(np.asarray(command.u_spool_v, dtype=float), 0.0, 10.0)
            self.writes += 1

    def safe_state(self) -> None:
        self._u = np.full(self.info.n_chambers, SAFE_VOLTAGE_V)

    def deactivate(self) -> None:
        self.safe_state()
        if self._state is RigState.ACTIVE:
            self._state = RigState.INACTIVE

    def close(self) -> None:
        self.safe_state()
        self._state = RigState.UNCONFIGURED
