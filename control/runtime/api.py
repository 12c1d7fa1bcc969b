"""The runtime facade: the only door from the service and the viewer into the controller.

The server and the web scene never reach into the controller's internals: they call
these methods, which return immutable snapshots and copies, and put commands in a
mailbox the loop reads once per tick at the tick boundary. No method blocks the loop.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

__all__ = [
    "TELEMETRY_COLUMNS",
    "Event",
    "LoopStats",
    "Mode",
    "RuntimeFacade",
    "Snapshot",
    "TaskSpec",
    "json_safe",
]

#: Columns of the telemetry ring and of ``telemetry_since``: name -> width. A width of 1
#: is returned as shape ``(n,)``, a width k > 1 as ``(n, k)``. ``mode`` holds the index of
#: the mode in ``list(Mode)``; ``supervisor_ok`` is 1.0 while no rule has tripped.
TELEMETRY_COLUMNS: dict[str, int] = {
    "t_s": 1,
    "x_hat": 4,
    "xd_hat": 4,
    "x_des": 4,
    "xd_des": 4,
    "F_des": 4,
    "f_des": 4,
    "f_meas": 4,
    "p_chamber_pa": 8,
    "u_spool_v": 8,
    "leak_hat_kg_s": 8,
    "mode": 1,
    "supervisor_ok": 1,
}


class Mode(enum.Enum):
    """Lifecycle of the runtime (issue: runtime)."""

    INACTIVE = "inactive"  #: readings flow, no commands (valves at the safe state)
    ACTIVE = "active"  #: a task runs and commands the valves
    FAULT = "fault"  #: the supervisor tripped; safe state until reset()
    ESTOPPED = "estopped"  #: emergency stop; safe state until reset()


@dataclass(frozen=True, slots=True)
class TaskSpec:
    """A task to run, as the API and the scenario files name it.

    ``kind`` is one of ``"zero_force"``, ``"assist"`` (trajectory tracking with the
    adaptive position law), ``"hold"``, ``"reach_game"``, ``"force_sine"``,
    ``"force_hold"`` (cylinder bench) and ``"characterize"`` (valve bench).
    ``options`` holds the kind's settings (trajectory, targets, amplitudes), plain JSON.
    """

    kind: str
    options: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True, slots=True)
class LoopStats:
    """Timing of the loop since it started (all in seconds)."""

    ticks: int
    period_s: float
    late_p50_s: float
    late_p99_s: float
    late_p999_s: float
    overruns: int  #: ticks that started more than half a period late
    longest_tick_s: float  #: longest compute time of one tick
    #: ticks that came so late (more than ten periods) that the estimate's positions were
    #: moved to the reading first (``control.controller.resync_position``)
    resyncs: int = 0


@dataclass(frozen=True, slots=True)
class Snapshot:
    """The newest state of the loop, immutable; arrays are private copies.

    Task-space vectors are ``[x, y, z, theta_z]`` in the shoulder frame (m, rad).
    """

    t_s: float
    tick: int
    mode: Mode
    task: str | None
    x_hat: np.ndarray  #: estimated hand position (4,)
    xd_hat: np.ndarray  #: estimated hand velocity (4,)
    x_des: np.ndarray  #: desired hand position (4,)
    q: np.ndarray  #: actuated joint angles from the potentiometers (4,)
    F_des: np.ndarray  #: desired task force F_r^d (4,)
    f_des: np.ndarray  #: desired cylinder forces (4,)
    f_meas: np.ndarray  #: cylinder forces from measured pressures (4,)
    p_chamber_pa: np.ndarray  #: measured chamber pressures (8,)
    u_spool_v: np.ndarray  #: valve commands (8,)
    leak_hat_kg_s: np.ndarray  #: leakage estimates l_hat (8,)
    supervisor: str  #: "ok" or the reason of the last trip
    loop: LoopStats
    game: dict[str, Any] | None = None  #: reach game: target, score, reached, time left
    #: Chamber transducer zeroing: "off", "venting", "averaging", "done" or "failed".
    zeroing: str = "off"
    #: Offsets taken off the chamber readings, Pa (zeros until zeroing is done), (8,).
    p_offset_pa: np.ndarray | None = None
    #: A task asked for before zeroing finished, waiting for it (its kind), else None.
    task_pending: str | None = None
    #: The zero was taken with the supply shut (exact: no leakage held the chambers up).
    zeroing_supply_shut: bool = False


@dataclass(frozen=True, slots=True)
class Event:
    """Something that happened in the loop: a trip, an e-stop, a target shown or reached.

    ``kind`` is one of ``"task_started"``, ``"task_stopped"``, ``"target_shown"``,
    ``"target_reached"``, ``"trip"``, ``"estop"``, ``"reset"``, ``"task_waiting"`` (a
    task waits for the transducer zeroing), ``"zeroing"`` (a re-zero began) and
    ``"zeroed"`` (offsets found: ``offset_pa``, ``noise_pa``); ``data`` holds the
    values that matter (the tripping values, the target position), plain JSON.
    """

    seq: int
    t_s: float
    kind: str
    data: dict[str, Any] = field(default_factory=dict)


class RuntimeFacade(Protocol):
    """What the service and the viewer may ask of the runtime."""

    def start_task(self, task: TaskSpec) -> None:
        """Start a task (INACTIVE -> ACTIVE); refused in FAULT or ESTOPPED."""
        ...

    def stop_task(self) -> None:
        """Stop the task and go to INACTIVE (valves to the safe state)."""
        ...

    def estop(self, reason: str = "operator") -> None:
        """Emergency stop: safe state within one tick, ESTOPPED until ``reset``."""
        ...

    def reset(self) -> None:
        """Leave FAULT or ESTOPPED for INACTIVE (an explicit operator action)."""
        ...

    def rezero(self) -> None:
        """Zero the chamber pressure transducers again (refused while a task runs)."""
        ...

    def set_params(self, changes: dict[str, Any]) -> None:
        """Change controller parameters at the next tick boundary."""
        ...

    def set_patient(self, patient: dict[str, Any]) -> None:
        """Run the controller on this patient's geometry and prior from the next tick."""
        ...

    def snapshot(self) -> Snapshot:
        """The newest immutable snapshot."""
        ...

    def telemetry_since(self, t_s: float) -> dict[str, np.ndarray]:
        """Full-rate samples newer than ``t_s`` as columns (see ``TELEMETRY_COLUMNS``)."""
        ...

    def events_since(self, seq: int) -> list[Event]:
        """Events with a sequence number greater than ``seq``."""
        ...

    def export_learned(self) -> dict[str, Any]:
        """The learned state (a_hat, leakage estimates, estimator offsets), versioned."""
        ...

    def import_learned(self, data: dict[str, Any]) -> None:
        """Start from a learned state exported earlier (refused if the version differs)."""
        ...


def json_safe(obj: Any) -> Any:
    """Plain JSON from event data: arrays and NumPy scalars to lists and numbers, NaN
    and infinities to ``None`` (a tripping NaN must still be recorded)."""
    if isinstance(obj, dict):
        return {str(k): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple | set):
        return [json_safe(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return json_safe(obj.tolist())
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj
