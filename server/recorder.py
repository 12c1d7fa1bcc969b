"""Durability: a background thread that moves the runtime's data into the database.

Every ``recorder_period_s`` (about 1 s) it drains ``telemetry_since`` into a telemetry
chunk and ``events_since`` into safety events, alarms and trials; every
``map_snapshot_period_s`` (about 10 s) it stores a map snapshot from ``export_learned``.
A crash therefore loses at most the last period of samples and the last map interval of
learning. :meth:`Recorder.step` does one round and is what the tests drive directly.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from sqlalchemy import func, select
from sqlalchemy.orm import Session, sessionmaker

from control.analysis.reaching import reach_metrics
from control.runtime.api import Event, RuntimeFacade
from server.config import Settings
from server.crud import new_map
from server.impairment import grid_of
from server.live import LiveState
from server.models import Alarm, SafetyEvent, TherapySession, Trial
from server.telemetry import encode_chunk

__all__ = ["ALARM_RULES", "Recorder"]

log = logging.getLogger("pneuwrex.recorder")

#: Event kinds that raise an alarm: kind -> (priority, message prefix).
ALARM_RULES: dict[str, tuple[str, str]] = {
    "trip": ("high", "safety supervisor tripped"),
    "estop": ("high", "emergency stop"),
}
#: Event kinds stored as safety events.
SAFETY_KINDS = frozenset({"trip", "estop", "reset", "task_started", "task_stopped",
                          "zeroed"})
#: Samples kept in memory for trial metrics, s (a reach longer than this is cut).
BUFFER_S = 120.0


@dataclass
class _OpenTrial:
    index: int
    target_m: list[float]
    start_m: list[float] | None
    shown_at_s: float
    end_s: float | None = None
    reached: bool = False


class Recorder:
    """Drains the runtime into the database (see the module docstring).

    Parameters
    ----------
    runtime
        The runtime facade.
    session_factory
        Makes database sessions (the recorder uses its own, one per round).
    live
        Which therapy session is running (set by the runtime routes).
    settings
        Periods and the RBF grid description.
    clock
        Monotonic seconds, for the map period (tests pass a fake).
    """

    def __init__(
        self,
        runtime: RuntimeFacade,
        session_factory: sessionmaker[Session],
        live: LiveState,
        settings: Settings,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.runtime = runtime
        self.session_factory = session_factory
        self.live = live
        self.settings = settings
        self.clock = clock
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._t_last = -math.inf
        # Sequence numbers belong to this runtime instance: start from its first event.
        self._seq = 0
        self._buf_t: list[np.ndarray] = []
        self._buf_x: list[np.ndarray] = []
        self._buf_f: list[np.ndarray] = []
        self._open: _OpenTrial | None = None
        self._pending: list[_OpenTrial] = []
        self._next_index = 0
        self._session_id: int | None = None
        self._last_map_t = clock()

    # --- lifecycle -------------------------------------------------------------------
    def start(self) -> None:
        """Start the background thread."""
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="pneuwrex-recorder", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop the thread and write what is left."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=10.0)
            self._thread = None
        self.flush()

    def _run(self) -> None:
        while not self._stop.wait(self.settings.recorder_period_s):
            try:
                self.step()
            except Exception:  # keep recording after a transient database error
                log.exception("recorder round failed")

    def session_started(self, session_id: int) -> None:
        """A session starts: trials are numbered after the ones it already has."""
        with self._lock, self.session_factory() as db:
            n = db.scalar(select(func.max(Trial.index)).where(Trial.session_id == session_id))
            self._next_index = 0 if n is None else int(n) + 1
            self._session_id = session_id
            self._open = None
            self._last_map_t = self.clock()

    def session_stopped(self) -> None:
        """The running session has ended (after a final :meth:`flush`)."""
        with self._lock:
            self._session_id = None
            self._open = None
            self._pending.clear()

    def flush(self) -> None:
        """One round now, closing trials even if their last samples are missing."""
        self.step(final=True)

    # --- one round -------------------------------------------------------------------
    def step(self, *, final: bool = False) -> None:
        """Drain telemetry and events; store a map snapshot when one is due."""
        with self._lock, self.session_factory() as db:
            session_id = self.live.session_id
            if session_id != self._session_id and session_id is not None:
                self._session_id = session_id
            self._drain_telemetry(db, session_id)
            self._drain_events(db, session_id)
            if final and self._open is not None and self._open.end_s is None:
                # The session is ending: the open reach ends with the newest sample.
                self._open.end_s = self._t_newest()
                self._pending.append(self._open)
                self._open = None
            self._write_trials(db, session_id, final=final)
            now = self.clock()
            if (
                session_id is not None
                and now - self._last_map_t >= self.settings.map_snapshot_period_s
            ):
                self._store_map(db, session_id)
                self._last_map_t = now
            db.commit()
            self._trim_buffer()

    def _t_newest(self) -> float:
        return float(self._buf_t[-1][-1]) if self._buf_t else self._t_last

    def _drain_telemetry(self, db: Session, session_id: int | None) -> None:
        data = self.runtime.telemetry_since(self._t_last)
        t = np.asarray(data.get("t_s", ()), dtype=float)
        if t.size == 0:
            return
        self._t_last = float(t[-1])
        if session_id is None:
            return  # no session to file the samples under
        db.add(encode_chunk(session_id, data))
        self._buf_t.append(t)
        self._buf_x.append(np.asarray(data["x_hat"], dtype=float)[:, :3])
        # The robot's force on the hand is the desired task force F_r^d; its measured
        # counterpart exists only in cylinder space.
        self._buf_f.append(np.asarray(data["F_des"], dtype=float)[:, :3])

    def _drain_events(self, db: Session, session_id: int | None) -> None:
        for ev in self.runtime.events_since(self._seq):
            self._seq = max(self._seq, ev.seq)
            if ev.kind in SAFETY_KINDS:
                self._store_event(db, ev, session_id)
            if session_id is None:
                continue
            if ev.kind == "target_shown":
                self._close_open(ev.t_s, reached=False)
                target = ev.data.get("target_m", ev.data.get("target"))
                if target is None:
                    log.warning("target_shown event %d without a target", ev.seq)
                    continue
                start = ev.data.get("start_m")
                self._open = _OpenTrial(
                    index=self._next_index,
                    target_m=[float(v) for v in target][:3],
                    start_m=None if start is None else [float(v) for v in start][:3],
                    shown_at_s=float(ev.t_s),
                )
                self._next_index += 1
            elif ev.kind == "target_reached":
                self._close_open(ev.t_s, reached=True)
            elif ev.kind in ("task_stopped", "trip", "estop"):
                self._close_open(ev.t_s, reached=False)

    def _close_open(self, t_s: float, *, reached: bool) -> None:
        if self._open is not None:
            self._open.end_s = float(t_s)
            self._open.reached = reached
            self._pending.append(self._open)
            self._open = None

    def _store_event(self, db: Session, ev: Event, session_id: int | None) -> None:
        row = SafetyEvent(
            session_id=session_id, seq=ev.seq, t_s=float(ev.t_s), kind=ev.kind, data=ev.data
        )
        db.add(row)
        rule = ALARM_RULES.get(ev.kind)
        if rule is not None:
            db.flush()
            priority, prefix = rule
            reason = ev.data.get("reason") or ev.data.get("rule") or ""
            db.add(
                Alarm(
                    event_id=row.id,
                    session_id=session_id,
                    t_s=float(ev.t_s),
                    priority=priority,
                    kind=ev.kind,
                    message=f"{prefix}: {reason}" if reason else prefix,
                )
            )

    def _samples(self, t0: float, t1: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if not self._buf_t:
            return np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3))
        t = np.concatenate(self._buf_t)
        keep = (t >= t0) & (t <= t1)
        return t[keep], np.concatenate(self._buf_x)[keep], np.concatenate(self._buf_f)[keep]

    def _write_trials(self, db: Session, session_id: int | None, *, final: bool) -> None:
        if session_id is None:
            self._pending.clear()
            return
        waiting = []
        for tr in self._pending:
            assert tr.end_s is not None
            if not final and self._t_newest() < tr.end_s:
                waiting.append(tr)  # its last samples arrive next round
                continue
            db.add(self._trial_row(session_id, tr))
        self._pending = waiting

    def _trial_row(self, session_id: int, tr: _OpenTrial) -> Trial:
        assert tr.end_s is not None
        t, x, f = self._samples(tr.shown_at_s, tr.end_s)
        start = tr.start_m
        if start is None:
            start = x[0].tolist() if x.shape[0] else list(tr.target_m)
        metrics: dict[str, Any] = {}
        if t.size >= 4:
            m = reach_metrics(
                t, x, np.array(tr.target_m), np.array(start), f, shown_at_s=tr.shown_at_s
            )
            metrics = {k: (None if v is None else v) for k, v in m.as_dict().items()}
        return Trial(
            session_id=session_id,
            index=tr.index,
            target_m=tr.target_m,
            start_m=[float(v) for v in start],
            shown_at_s=tr.shown_at_s,
            end_s=tr.end_s,
            reached=tr.reached,
            **metrics,
        )

    def _store_map(self, db: Session, session_id: int) -> None:
        session = db.get(TherapySession, session_id)
        if session is None:
            return
        learned = self.runtime.export_learned()
        db.add(new_map(session, learned, grid_of(learned), final=False))

    def _trim_buffer(self) -> None:
        if not self._buf_t:
            return
        newest = self._t_newest()
        open_from = [tr.shown_at_s for tr in [self._open, *self._pending] if tr is not None]
        # Keep what an open reach needs (at most BUFFER_S), else a few seconds.
        keep_from = max(min(open_from), newest - BUFFER_S) if open_from else newest - 5.0
        while self._buf_t and self._buf_t[0][-1] < keep_from:
            self._buf_t.pop(0)
            self._buf_x.pop(0)
            self._buf_f.pop(0)
