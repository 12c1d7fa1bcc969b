"""The controller thread: read -> step -> write at a fixed rate, on a wall or simulated clock.

:class:`Runtime` implements :class:`control.runtime.api.RuntimeFacade`. One tick:

1. wait for the tick's start time (``clock.sleep_until``) and note how late it is;
2. read the rig; take the chamber transducers' zero offsets off the pressures
   (:mod:`control.runtime.zeroing`; until the zeroing is done, feed it the vented
   readings); check sensor health;
3. apply the commands that arrived in the mailbox since the last tick (a task asked for
   before the zeroing is done waits for it);
4. ask the task for a reference and run one controller step (in INACTIVE, FAULT and
   ESTOPPED only the estimator runs and the valves get the safe command);
5. check the outputs; on a trip, enter FAULT and command the safe state this tick;
6. write the command; append a telemetry row; every few ticks publish a snapshot.

The same ``tick`` runs in a thread on the wall clock (``start``) or in the caller's
thread on a :class:`control.clock.SimClock` (``run_for``), so fast deterministic tests
and live use share one code path.
"""

from __future__ import annotations

import bisect
import collections
import dataclasses
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from control import controller as ctl
from control.clock import Clock
from control.rig.base import Command, Reading, Rig, RigLostError, RigState, safe_command
from control.runtime.api import Event, LoopStats, Mode, Snapshot, TaskSpec, json_safe
from control.runtime.supervisor import Rule, SafetyLimits, Supervisor, Trip
from control.runtime.tasks import Reference, RefMode, Task, TaskContext, make_task
from control.runtime.telemetry import COLUMN_SLICES, TelemetryRing
from control.runtime.zeroing import (
    PressureZeroing,
    ZeroingSettings,
    ZeroState,
    supply_reads_shut,
)

__all__ = ["Runtime"]


def _state_gather() -> tuple[np.ndarray, np.ndarray]:
    """Telemetry columns copied straight from the controller state, as index arrays."""
    dst: list[int] = []
    src: list[int] = []
    for col, field in (("x_hat", "x_hat"), ("xd_hat", "xd_hat"), ("F_des", "F_des"),
                       ("f_des", "f_des"), ("f_meas", "f_meas"),
                       ("leak_hat_kg_s", "leak_hat")):
        sl = COLUMN_SLICES[col]
        a, _b = ctl.STATE_OFFSETS[field]
        dst.extend(range(sl.start, sl.stop))
        src.extend(range(a, a + (sl.stop - sl.start)))
    return np.array(dst), np.array(src)


# One gather per tick instead of a dozen slice assignments.
_ROW_FROM_STATE, _STATE_TO_ROW = _state_gather()
_T = COLUMN_SLICES["t_s"].start
_X_DES = COLUMN_SLICES["x_des"]
_XD_DES = COLUMN_SLICES["xd_des"]
_P0 = COLUMN_SLICES["p_chamber_pa"].start
_U0 = COLUMN_SLICES["u_spool_v"].start
_F_DES0 = COLUMN_SLICES["f_des"].start
_MODE = COLUMN_SLICES["mode"].start
_SUP_OK = COLUMN_SLICES["supervisor_ok"].start

_MODES = list(Mode)
#: A tick this many periods late moves the estimate's positions to the reading first.
_RESYNC_PERIODS = 10
#: How long a task waits for the supply the runtime opened after zeroing to read open, s.
_SUPPLY_OPEN_WAIT_S = 2.0
#: Lateness histogram edges, s: 1 us to 100 ms, log-spaced.
_LATE_EDGES = list(np.logspace(-6, -1, 201))


class _LatenessHistogram:
    """Percentiles of tick lateness without storing every tick (O(1) per tick)."""

    def __init__(self) -> None:
        self.counts = [0] * (len(_LATE_EDGES) + 1)
        self.n = 0

    def add(self, late_s: float) -> None:
        self.counts[bisect.bisect(_LATE_EDGES, late_s)] += 1
        self.n += 1

    def fraction_above(self, late_s: float) -> float:
        """Fraction of ticks later than ``late_s`` (to the histogram's resolution)."""
        if self.n == 0:
            return 0.0
        i = bisect.bisect(_LATE_EDGES, late_s)
        return sum(self.counts[i + 1 :]) / self.n

    def percentile(self, p: float) -> float:
        if self.n == 0:
            return 0.0
        target = p / 100.0 * self.n
        acc = 0
        for i, c in enumerate(self.counts):
            acc += c
            if acc >= target:
                return _LATE_EDGES[min(i, len(_LATE_EDGES) - 1)]
        return _LATE_EDGES[-1]


class Runtime:
    """The 1 kHz controller loop and its facade.

    Parameters
    ----------
    rig
        Any :class:`control.rig.base.Rig`; configured and activated by :meth:`start`
        or :meth:`run_for`.
    params
        Controller parameters (:class:`control.controller.ControllerParams`).
    clock
        :class:`control.clock.WallClock` for live use, :class:`control.clock.SimClock`
        for simulated time.
    rate_hz
        Loop rate (default 1 kHz).
    limits
        Safety limits; the default derives the workspace box from the joint limits.
    limit_overrides
        Fields of the limits to change (e.g. a lenient ``max_lateness_s`` in a test).
    on_target
        Called as ``on_target(target (4,), t_s, duration_s)`` whenever the reaching game
        shows a target (the composition root hands it to the simulated patient).
    snapshot_every
        Publish a snapshot every this many ticks (and on every mode change).
    zeroing
        Timing and bounds of the chamber transducers' zeroing against atmosphere when
        the rig comes up vented (:class:`control.runtime.zeroing.ZeroingSettings`);
        ``None`` turns zeroing off (readings pass unchanged, tasks start at once).
    """

    def __init__(
        self,
        rig: Rig,
        params: ctl.ControllerParams,
        clock: Clock,
        rate_hz: float = 1000.0,
        limits: SafetyLimits | None = None,
        limit_overrides: dict[str, Any] | None = None,
        on_target: Callable[[np.ndarray, float, float], None] | None = None,
        snapshot_every: int = 10,
        telemetry_capacity: int = 20_000,
        zeroing: ZeroingSettings | None = ZeroingSettings(),  # frozen: one instance may be shared
    ) -> None:
        if rate_hz <= 0:
            raise ValueError("rate_hz must be positive")
        self.rig = rig
        self.params = params
        self.clock = clock
        self.period_s = 1.0 / rate_hz
        limits = limits or ctl.default_limits(params)
        if limit_overrides:
            limits = dataclasses.replace(limits, **limit_overrides)
        self.supervisor = Supervisor(limits)
        self.on_target = on_target
        self.snapshot_every = max(1, snapshot_every)
        self.ring = TelemetryRing(telemetry_capacity)
        self._mailbox: collections.deque[tuple[str, Any]] = collections.deque()
        self._events: collections.deque[Event] = collections.deque(maxlen=10_000)
        self._event_seq = 0
        self.mode = Mode.INACTIVE
        self.task: Task | None = None
        self.task_spec: TaskSpec | None = None
        self.state: ctl.ControllerState | None = None
        self.last_trip: Trip | None = None
        self._tick = 0
        self._t_next: float | None = None
        self._late = _LatenessHistogram()
        self._overruns = 0
        self._resyncs = 0
        self._longest_tick_s = 0.0
        self._thread: threading.Thread | None = None
        self._running = threading.Event()
        self._snapshot: Snapshot | None = None
        self._last_reading: Reading | None = None
        self._seq = 0
        self._last_tick_start = 0.0
        self._restart_estimator = False
        self.zeroing = PressureZeroing(rig.info.n_chambers, params.p_atm_pa,
                                       self.period_s, zeroing, n_joints=rig.info.n_joints)
        self._zero_on = zeroing is not None
        #: A rig that can shut its own supply has it shut while the transducers are zeroed
        #: (an exact zero, control.runtime.zeroing); the runtime opens it again after.
        self._shut_supply = (zeroing is not None and zeroing.shut_supply
                             and callable(getattr(rig, "set_supply", None)))
        self._supply_shut_by_us = False
        #: After the runtime opened the supply again: wait until it reads open (or this
        #: clock time passes) before a task starts.
        self._supply_open_by_s: float | None = None
        #: A task asked for while the transducers are being zeroed: it starts when done.
        self._pending: TaskSpec | None = None

    # ------------------------------------------------------------------ lifecycle
    def _ensure_rig(self) -> None:
        if self.rig.state in (RigState.UNCONFIGURED, RigState.LOST):
            self.rig.configure()
        if self.rig.state is RigState.INACTIVE:
            self.rig.activate()

    def start(self) -> None:
        """Run the loop in its own thread on the runtime's clock (live use)."""
        if self._thread is not None and self._thread.is_alive():
            return
        self._ensure_rig()
        self._running.set()
        self._thread = threading.Thread(target=self._run, name="pneuwrex-loop", daemon=True)
        self._thread.start()

    def close(self, timeout_s: float = 2.0) -> None:
        """Stop the thread (if any), vent the rig and release it."""
        self._running.clear()
        if self._thread is not None:
            self._thread.join(timeout_s)
            self._thread = None
        try:
            self.rig.deactivate()
        finally:
            self._open_supply()
            self.rig.close()

    def warm_up(self, ticks: int = 3) -> None:
        """Run a few ticks to load (or compile) all compiled code, then restart timing.

        The first tick of a process can take seconds while numba loads its cache; the
        loop's lateness statistics and the overrun rule must not count that.
        """
        for _ in range(ticks):
            self.tick()
        self._t_next = None
        self._late = _LatenessHistogram()
        self._overruns = 0
        self._resyncs = 0
        self._longest_tick_s = 0.0

    def _run(self) -> None:
        while self._running.is_set():
            self.tick()

    def run_for(self, duration_s: float) -> None:
        """Run ticks in the caller's thread for ``duration_s`` of the runtime's clock."""
        self._ensure_rig()
        n = round(duration_s / self.period_s)
        for _ in range(n):
            self.tick()

    # ------------------------------------------------------------------ the tick
    def tick(self) -> None:
        """One tick of the loop (see the module docstring)."""
        clock = self.clock
        if self._t_next is None:  # first tick: bring the rig up, start the clock
            self._ensure_rig()
            self._t_next = clock.now()
        clock.sleep_until(self._t_next)
        t_start = clock.now()
        self._last_tick_start = t_start
        lateness = t_start - self._t_next
        self._late.add(lateness)
        if lateness > 0.5 * self.period_s:
            self._overruns += 1

        trip: Trip | None = None
        raw: Reading | None = None
        try:
            raw = self.rig.read()
        except RigLostError as exc:
            reading = self._last_reading  # already corrected
            trip = Trip(Rule.RIG_LOST, "rig lost", {"error": str(exc)})
        else:
            reading = self.zeroing.correct(raw) if self._zero_on else raw
        if reading is None:  # lost before the first reading: nothing to estimate
            self._enter_fault(trip or Trip(Rule.RIG_LOST, "rig lost", {}))
            self._advance(t_start)
            return
        self._last_reading = reading
        if trip is None:
            trip = self.supervisor.check_reading(reading)
        if trip is None and self.mode is Mode.ACTIVE:
            trip = self.supervisor.check_timing(lateness, self.period_s)
        zeroing = self.zeroing
        if self._supply_open_by_s is not None and (
                not supply_reads_shut(reading.p_supply_pa, self.params.p_atm_pa)
                or t_start > self._supply_open_by_s):
            self._supply_open_by_s = None  # open again (or given up on: a task is refused)
        if trip is None and zeroing.in_progress and self.mode is not Mode.ACTIVE:
            # the valves hold the safe state in every mode but ACTIVE: the chambers vent
            if self._shut_supply and not self._supply_shut_by_us:
                self.rig.set_supply(False)  # the vent phase lets the supply line empty
                self._supply_shut_by_us = True
            trip = zeroing.feed(raw.p_chamber_pa, raw.pot_v, raw.p_supply_pa)
            if zeroing.done:
                reading = zeroing.correct(raw)
                self._last_reading = reading
                # with the supply on, valve leakage holds a vented chamber a little above
                # atmosphere and that excess is read as offset: record the supply
                # (status() says whether it was shut, which makes the zero exact)
                self._emit("zeroed", {**zeroing.status(), "p_supply_pa": raw.p_supply_pa})
                self._publish()
        if self._supply_shut_by_us and not zeroing.in_progress:  # done, failed or reset
            self._open_supply()
            self._supply_open_by_s = t_start + _SUPPLY_OPEN_WAIT_S

        t_s = self._t_next
        sensors_ok = trip is None
        if self.state is None and sensors_ok:
            self.state = ctl.initial_state(self.params, reading)
        elif self._restart_estimator and sensors_ok:
            # After a fault the estimate may hold NaN or a jump: start it again where the
            # first good reading says the arm is, keeping what was learned.
            self.state = ctl.restart_estimator(self.state, self.params, reading)
            self._restart_estimator = False
        elif lateness > _RESYNC_PERIODS * self.period_s and sensors_ok:
            # The loop lost the CPU while the arm moved (allowed on a simulated rig, whose
            # timing rule is lenient): the estimator would take the stall's travel for one
            # period's and its velocity would spike. Move its positions to the reading.
            self.state = ctl.resync_position(self.state, self.params, reading)
            self._resyncs += 1
        # Commands are applied here, at the tick boundary, once the state exists (an
        # import before the first tick must land on the estimate of the first reading).
        self._drain_mailbox()
        if (self._pending is not None and zeroing.done and trip is None
                and self._supply_open_by_s is None):
            spec, self._pending = self._pending, None
            self._start_task(spec)
        active = self.mode is Mode.ACTIVE and trip is None and self.task is not None
        if sensors_ok and self.state is not None:
            ref = self._reference(t_s) if active else self._observe_ref()
            u, self.state = ctl.step(reading, ref, self.state, self.params, self.period_s)
        else:  # a reading that tripped never reaches the estimator
            ref = self._observe_ref()
            u = safe_command(0, self.rig.info.n_chambers).u_spool_v
            self._restart_estimator = True
        if active:
            s = self.state
            trip = self.supervisor.check_outputs(
                s.x_hat, s.xd_hat, s.F_des, s.f_des, s.dF_des, s.a_hat.ravel(),
                self.task.position_task,
            )
        if trip is not None:
            self._enter_fault(trip)
        if self.mode is not Mode.ACTIVE:
            u = safe_command(0, self.rig.info.n_chambers).u_spool_v
        self._seq += 1
        self.rig.write(Command(self._seq, u))
        self._record(t_s, u, ref)
        if active and self.task is not None and self.task.finished(t_s):
            self._stop_task("finished")
        self._tick += 1
        if self._tick % self.snapshot_every == 0:
            self._publish()
        self._advance(t_start)

    def _advance(self, t_start: float) -> None:
        took = self.clock.now() - t_start
        if took > self._longest_tick_s:
            self._longest_tick_s = took
        self._t_next += self.period_s
        # After a long stall do not try to catch up tick by tick: skip ahead.
        now = self.clock.now()
        if now - self._t_next > 10 * self.period_s:
            self._t_next = now

    def _observe_ref(self) -> Reference:
        s = self.state
        x = s.x_hat if s is not None else np.zeros(4)
        return Reference(RefMode.OBSERVE, x, np.zeros(4), np.zeros(4), adapt=False)

    def _reference(self, t_s: float) -> Reference:
        assert self.task is not None and self.state is not None
        return self.task.reference(t_s, self.state.x_hat)

    def _record(self, t_s: float, u: np.ndarray, ref: Reference) -> None:
        row = self.ring.row()
        row[_ROW_FROM_STATE] = self.state.vec[_STATE_TO_ROW] if self.state is not None else np.nan
        row[_T] = t_s
        row[_X_DES] = ref.x_d
        row[_XD_DES] = ref.xd_d
        n = u.shape[0]
        row[_P0 : _P0 + n] = self._last_reading.p_chamber_pa
        row[_U0 : _U0 + n] = u
        if ref.mode is RefMode.CYLINDER_FORCE:  # record what was asked for now
            row[_F_DES0] = ref.f_now_n
        row[_MODE] = _MODES.index(self.mode)
        row[_SUP_OK] = 0.0 if self.last_trip else 1.0
        self.ring.commit()

    # ------------------------------------------------------------------ mode changes
    def _emit(self, kind: str, data: dict[str, Any]) -> None:
        self._event_seq += 1
        self._events.append(Event(self._event_seq, self._t_next or 0.0, kind, data))

    def _enter_fault(self, trip: Trip) -> None:
        self.rig.safe_state()
        self._cancel_pending("fault")
        if self.mode in (Mode.FAULT, Mode.ESTOPPED):
            return
        self.last_trip = trip
        self.mode = Mode.FAULT
        self.task = None
        self._emit("trip", {"rule": trip.rule.name.lower(), "message": trip.message,
                            **trip.values})
        self._publish()

    def _start_task(self, spec: TaskSpec) -> None:
        if self.mode in (Mode.FAULT, Mode.ESTOPPED):
            self._emit("refused", {"command": "start", "reason": f"runtime is {self.mode.value}"})
            return
        ctx = TaskContext(self.params.origin, self._emit, self.on_target,
                          self.params.actuation_delay_s)
        try:
            task = make_task(spec, ctx)
        except ValueError as exc:
            self._emit("refused", {"command": "start", "reason": str(exc)})
            return
        if not self.zeroing.done or self._supply_open_by_s is not None:
            # Pressing start right after power-up is normal: wait the second the zeroing
            # takes (valves vented, mode INACTIVE; then the supply opening again, if the
            # runtime shut it) and then start, rather than refuse.
            self._pending = spec
            why = ("zeroing the pressure transducers" if not self.zeroing.done
                   else "opening the supply after zeroing")
            self._emit("task_waiting", {"kind": spec.kind, "reason": why,
                                        "zeroing": self.zeroing.state.value})
            self._publish()
            return
        shut = self._supply_shut()
        if shut:
            self._emit("refused", {"command": "start", "reason": shut})
            return
        assert self.state is not None or self._last_reading is None
        x_hat = self.state.x_hat if self.state is not None else self.params.origin
        task.start(self._t_next or 0.0, x_hat)
        self.task, self.task_spec = task, spec
        self.mode = Mode.ACTIVE
        self._emit("task_started", {"kind": spec.kind, "options": json_safe(spec.options)})
        self._publish()

    def _cancel_pending(self, why: str) -> None:
        if self._pending is not None:
            self._emit("task_stopped", {"kind": self._pending.kind, "why": why,
                                        "started": False})
            self._pending = None

    def _stop_task(self, why: str = "stopped") -> None:
        self._cancel_pending(why)
        if self.task is not None:
            self._emit("task_stopped", {"kind": self.task.kind, "why": why})
        self.task = None
        if self.mode is Mode.ACTIVE:
            self.mode = Mode.INACTIVE
        self.rig.safe_state()
        self._publish()

    def _drain_mailbox(self) -> None:
        while self._mailbox:
            cmd, arg = self._mailbox.popleft()
            if cmd == "estop":
                self.rig.safe_state()
                self.task = None
                self._cancel_pending("estop")
                if self.mode is not Mode.ESTOPPED:
                    self.mode = Mode.ESTOPPED
                    self._emit("estop", {"reason": arg})
                self._publish()
            elif cmd == "reset":
                if self.mode in (Mode.FAULT, Mode.ESTOPPED):
                    self.mode = Mode.INACTIVE
                    self.last_trip = None
                    self.supervisor.reset()
                    self._emit("reset", {})
                    if self.zeroing.state is ZeroState.FAILED:
                        self.zeroing.restart()  # try again, from the vented state
                    self._publish()
            elif cmd == "rezero":
                self._rezero()
            elif cmd == "start":
                self._start_task(arg)
            elif cmd == "stop":
                self._stop_task()
            elif cmd == "params":
                try:
                    self.params = ctl.update_params(self.params, arg)
                    self._emit("params", {"changes": json_safe(arg)})
                except ValueError as exc:
                    self._emit("refused", {"command": "params", "reason": str(exc)})
            elif cmd == "import":
                self.state = ctl.import_learned(self.state, self.params, arg)
                self._emit("learned_imported", {})
            elif cmd == "patient":
                self._apply_patient(*arg)

    @property
    def ready_for_task(self) -> bool:
        """Zeroing done and the supply the runtime shut for it open again: a task started
        now starts at the next tick (unless it is refused)."""
        return self.zeroing.done and self._supply_open_by_s is None

    def _open_supply(self) -> None:
        """Open the supply the runtime shut for zeroing (nothing if it did not)."""
        if self._supply_shut_by_us:
            self._supply_shut_by_us = False
            self.rig.set_supply(True)

    def _rezero(self) -> None:
        if not self._zero_on:
            self._emit("refused", {"command": "rezero", "reason": "zeroing is off"})
        elif self.mode is Mode.ACTIVE or self._pending is not None:
            self._emit("refused", {"command": "rezero", "reason": "a task is running"})
        else:
            self.zeroing.restart()
            self._emit("zeroing", {"state": self.zeroing.state.value})
            self._publish()

    def _apply_patient(self, params: ctl.ControllerParams, patient: dict[str, Any]) -> None:
        if self.mode is Mode.ACTIVE:  # never swap the model under a running task
            self._emit("refused", {"command": "patient", "reason": "a task is running"})
            return
        self.params = params
        # A fresh state on the new geometry where the arm is now, learned weights from
        # this patient's prior; a stored map imported next replaces them.
        self.state = ctl.initial_state(self.params, self._last_reading)
        self._emit("patient", {"patient": json_safe(patient)})

    # ------------------------------------------------------------------ facade
    def start_task(self, task: TaskSpec) -> None:
        shut = self._supply_shut()
        if shut:  # refused at once, so the caller hears why (the tick checks it again)
            raise ValueError(shut)
        self._mailbox.append(("start", task))

    def _supply_shut(self) -> str | None:
        """Why no task may start while the newest reading's supply is shut, else None.

        A supply left shut (after an exact zero, say) leaves no valve anything to push.
        """
        r = self._last_reading
        if (r is None or not supply_reads_shut(r.p_supply_pa, self.params.p_atm_pa)
                or self._supply_shut_by_us or self._supply_open_by_s is not None):
            return None  # open, or shut for the zero by the runtime, which opens it
        gauge_kpa = (r.p_supply_pa - self.params.p_atm_pa) / 1e3
        return f"the supply reads {gauge_kpa:.0f} kPa gauge: open the supply first"

    def stop_task(self) -> None:
        self._mailbox.append(("stop", None))

    def estop(self, reason: str = "operator") -> None:
        self._mailbox.append(("estop", reason))

    def reset(self) -> None:
        self._mailbox.append(("reset", None))

    def rezero(self) -> None:
        """Zero the chamber transducers again (vent, steady, average); refused while a
        task runs. Tasks asked for meanwhile wait for it."""
        self._mailbox.append(("rezero", None))

    def set_params(self, changes: dict[str, Any]) -> None:
        ctl.update_params(self.params, changes)  # validate now so the caller hears of errors
        self._mailbox.append(("params", dict(changes)))

    def set_patient(self, patient: dict[str, Any]) -> None:
        """Rebuild the controller parameters for ``patient`` at the next tick boundary.

        ``patient`` has ``upper_arm_length_m``, ``shoulder_offset_m`` and ``arm_weight_n``
        (see ``ControllerParams.build``); gains, estimator, switches and valve map stay.
        The state restarts where the arm is from the patient's prior (device calibration
        plus arm weight); call :meth:`import_learned` after this to warm-start from a
        stored map. Refused (an event) while a task runs; bad values raise ValueError here.
        """
        # Built here, not in the loop: loading the maps takes tens of ms, a late tick.
        params = _params_for_patient(self.params, patient)
        self._mailbox.append(("patient", (params, dict(patient))))

    def import_learned(self, data: dict[str, Any]) -> None:
        ctl.check_learned(data)  # refuse bad data in the caller's thread
        self._mailbox.append(("import", data))

    def export_learned(self) -> dict[str, Any]:
        state = self.state  # the loop replaces, never mutates, the state's arrays
        return ctl.export_learned(state, self.params)

    def snapshot(self) -> Snapshot:
        snap = self._snapshot
        if snap is None:
            self._publish()
            snap = self._snapshot
        return snap

    def telemetry_since(self, t_s: float) -> dict[str, np.ndarray]:
        return self.ring.since(t_s)

    def events_since(self, seq: int) -> list[Event]:
        return [e for e in list(self._events) if e.seq > seq]

    def loop_stats(self) -> LoopStats:
        h = self._late
        return LoopStats(
            ticks=self._tick,
            period_s=self.period_s,
            late_p50_s=h.percentile(50),
            late_p99_s=h.percentile(99),
            late_p999_s=h.percentile(99.9),
            overruns=self._overruns,
            longest_tick_s=self._longest_tick_s,
            resyncs=self._resyncs,
        )

    def _publish(self) -> None:
        s = self.state
        r = self._last_reading
        z4 = np.zeros(4)
        n = self.rig.info.n_chambers
        last = self.ring.latest(1)[0] if self.ring.count else None
        snap = Snapshot(
            t_s=self._t_next or 0.0,
            tick=self._tick,
            mode=self.mode,
            task=self.task.kind if self.task is not None else None,
            x_hat=s.x_hat.copy() if s else z4,
            xd_hat=s.xd_hat.copy() if s else z4,
            x_des=last[COLUMN_SLICES["x_des"]] if last is not None else z4,
            q=s.q.copy() if s else z4,
            F_des=s.F_des.copy() if s else z4,
            f_des=s.f_des.copy() if s else z4,
            f_meas=s.f_meas.copy() if s else z4,
            p_chamber_pa=np.array(r.p_chamber_pa, dtype=float) if r else np.zeros(n),
            u_spool_v=last[COLUMN_SLICES["u_spool_v"]][:n] if last is not None else np.zeros(n),
            leak_hat_kg_s=s.leak_hat.copy() if s else np.zeros(n),
            supervisor="ok" if self.last_trip is None else self.last_trip.message,
            loop=self.loop_stats(),
            game=self.task.game() if self.task is not None else None,
            zeroing=self.zeroing.state.value,
            p_offset_pa=self.zeroing.offset_pa.copy(),
            task_pending=self._pending.kind if self._pending is not None else None,
            zeroing_supply_shut=self.zeroing.supply_shut,
        )
        self._snapshot = snap

    def wait_for(self, predicate: Callable[[], bool], timeout_s: float = 5.0) -> bool:
        """Live use only: poll until ``predicate()`` holds (tests and scripts)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if predicate():
                return True
            time.sleep(0.002)
        return predicate()


def _params_for_patient(
    params: ctl.ControllerParams, patient: dict[str, Any]
) -> ctl.ControllerParams:
    """``params`` on the patient's geometry and prior, everything else unchanged."""
    fresh = ctl.ControllerParams.build(
        params.kind,
        dt=params.dt,
        options={
            "estimator": params.estimator,
            "smoothing": params.smoothing,
            "adaptation": params.adaptation,
            "leak_adaptation": params.leak_adaptation,
            "gains": dataclasses.asdict(params.gains),
        },
        patient=patient,
    )
    # build() loads the default valve map; keep the one this runtime runs with.
    return dataclasses.replace(fresh, valve_map=params.valve_map, map_packed=params.map_packed)
