"""A scripted stand-in for the runtime facade that plays a reaching game in a thread.

For the console's end-to-end browser test against the real service: while a task is
active, a thread advances a clock in 20 ms steps (250 Hz samples) and plays reaches to
targets. Each reach moves the joints along a minimum-jerk profile and the hand follows
through the real forward kinematics, so the 3D scene and the telemetry agree. It emits
the events the service records (``target_shown``, ``target_reached``, ``estop`` ...),
fills the telemetry ring the recorder drains, and grows ``a_hat`` as it "learns".
"""

from __future__ import annotations

import threading
from typing import Any

import numpy as np

from control.laws import kinematics
from control.params import geometry as geo
from control.runtime.api import TELEMETRY_COLUMNS, Event, LoopStats, Mode, Snapshot, TaskSpec

__all__ = ["ScriptedRuntime"]

_DT_S = 0.004
_STEP_S = 0.02
#: Joint-space targets of the game (rad); their hand points are the game's targets.
_Q_TARGETS = np.array(
    [
        [0.20, -0.30, 0.12, -0.08],
        [-0.20, 0.25, -0.10, 0.10],
        [0.10, 0.10, 0.20, -0.15],
        [-0.15, -0.20, -0.15, 0.12],
    ]
)
_REACTION_S = 0.2
_MOVE_S = 0.6


def _min_jerk(tau: np.ndarray) -> np.ndarray:
    return 10 * tau**3 - 15 * tau**4 + 6 * tau**5


class ScriptedRuntime:
    """Implements :class:`control.runtime.api.RuntimeFacade`; see the module docstring."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._g = geo.DEFAULT_ARM.packed()
        self.t_s = 0.0
        self.mode = Mode.INACTIVE
        self.task: TaskSpec | None = None
        self.q = np.zeros(4)
        self.hand = kinematics.forward_kinematics(self.q, self._g)[:3].copy()
        self.cols: dict[str, list[np.ndarray]] = {k: [] for k in TELEMETRY_COLUMNS}
        self.events: list[Event] = []
        self.learned: dict[str, Any] = {"version": 1, "a_hat": [0.0] * 360}
        self.calls: list[str] = []
        self.game: dict[str, Any] | None = None
        self._phase_t = 0.0
        self._target_i = -1
        self._q_start = self.q.copy()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True, name="scripted-runtime")

    # ------------------------------------------------------------------ the thread

    def run_in_thread(self) -> None:
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)

    def _run(self) -> None:
        while not self._stop.wait(_STEP_S):
            with self._lock:
                self._advance(_STEP_S)

    def _emit(self, kind: str, /, **data: Any) -> None:
        self.events.append(Event(len(self.events) + 1, self.t_s, kind, data))

    def _next_target(self) -> None:
        self._target_i += 1
        q_target = _Q_TARGETS[self._target_i % len(_Q_TARGETS)]
        target = kinematics.forward_kinematics(q_target, self._g)[:3]
        self._q_start = self.q.copy()
        self._phase_t = 0.0
        assert self.game is not None
        self.game["target_m"] = target.tolist()
        self.game["shown"] += 1
        self._emit("target_shown", target_m=target.tolist(), start_m=self.hand.tolist())

    def _advance(self, dt_s: float) -> None:
        n = round(dt_s / _DT_S)
        xs = np.empty((n, 3))
        xdes = np.empty((n, 3))
        for i in range(n):
            self.t_s += _DT_S
            if self.mode is Mode.ACTIVE and self.game is not None:
                self._phase_t += _DT_S
                tau = min(max((self._phase_t - _REACTION_S) / _MOVE_S, 0.0), 1.0)
                q_target = _Q_TARGETS[self._target_i % len(_Q_TARGETS)]
                self.q = self._q_start + _min_jerk(np.array(tau)) * (q_target - self._q_start)
                self.hand = kinematics.forward_kinematics(self.q, self._g)[:3].copy()
                self.game["time_left_s"] = max(0.0, 60.0 - (self.t_s - self._t0))
                if tau >= 1.0:
                    self.game["reached"] += 1
                    self.game["score"] += 10
                    self._emit("target_reached", target_m=self.game["target_m"])
                    self.learned["a_hat"] = [
                        a + (0.5 if 240 <= k < 360 else 0.0)
                        for k, a in enumerate(self.learned["a_hat"])
                    ]
                    self._next_target()
            xs[i] = self.hand
            xdes[i] = np.asarray(self.game["target_m"]) if self.game else self.hand
        t = self.t_s - _DT_S * np.arange(n - 1, -1, -1)
        xd = np.gradient(xs, _DT_S, axis=0)
        active = self.mode is Mode.ACTIVE
        F = np.column_stack([np.zeros(n), np.zeros(n), np.full(n, 12.0 if active else 0.0)])
        z = np.zeros((n, 1))
        values = {
            "t_s": t,
            "x_hat": np.hstack([xs, z]),
            "xd_hat": np.hstack([xd, z]),
            "x_des": np.hstack([xdes, z]),
            "xd_des": np.zeros((n, 4)),
            "F_des": np.hstack([F, z]),
            "f_des": np.zeros((n, 4)),
            "f_meas": np.zeros((n, 4)),
            "p_chamber_pa": np.full((n, 8), 3.0e5 if active else 1.013e5),
            "u_spool_v": np.full((n, 8), 5.0),
            "leak_hat_kg_s": np.zeros((n, 8)),
            "mode": np.full(n, float(list(Mode).index(self.mode))),
            "supervisor_ok": np.ones(n),
        }
        for k, v in values.items():
            self.cols[k].append(np.asarray(v, dtype=float))

    # ------------------------------------------------------------------ the facade

    def start_task(self, task: TaskSpec) -> None:
        with self._lock:
            self.calls.append("start_task")
            if self.mode in (Mode.FAULT, Mode.ESTOPPED):
                raise RuntimeError(f"refused in {self.mode.value}")
            self.mode, self.task = Mode.ACTIVE, task
            self._t0 = self.t_s
            self._emit("task_started", kind=task.kind)
            if task.kind == "reach_game":
                self.game = {
                    "target_m": None,
                    "score": 0,
                    "reached": 0,
                    "shown": 0,
                    "time_left_s": 60.0,
                }
                self._next_target()

    def _end_task(self) -> None:
        self.task = None
        self.game = None

    def stop_task(self) -> None:
        with self._lock:
            self.calls.append("stop_task")
            if self.mode is Mode.ACTIVE:
                self.mode = Mode.INACTIVE
            self._end_task()
            self._emit("task_stopped")

    def estop(self, reason: str = "operator") -> None:
        with self._lock:
            self.calls.append("estop")
            self.mode = Mode.ESTOPPED
            self._end_task()
            self._emit("estop", reason=reason)

    def reset(self) -> None:
        with self._lock:
            self.calls.append("reset")
            if self.mode in (Mode.FAULT, Mode.ESTOPPED):
                self.mode = Mode.INACTIVE
                self._emit("reset")

    def set_params(self, changes: dict[str, Any]) -> None:
        self.calls.append("set_params")

    def snapshot(self) -> Snapshot:
        with self._lock:
            x4 = np.r_[self.hand, 0.0]
            xdes = np.r_[self.game["target_m"], 0.0] if self.game else x4
            z4 = np.zeros(4)
            active = self.mode is Mode.ACTIVE
            return Snapshot(
                t_s=self.t_s,
                tick=round(self.t_s / _DT_S),
                mode=self.mode,
                task=None if self.task is None else self.task.kind,
                x_hat=x4,
                xd_hat=z4,
                x_des=xdes,
                q=self.q.copy(),
                F_des=np.array([0.0, 0.0, 12.0 if active else 0.0, 0.0]),
                f_des=z4,
                f_meas=z4,
                p_chamber_pa=np.full(8, 3.0e5 if active else 1.013e5),
                u_spool_v=np.full(8, 5.0),
                leak_hat_kg_s=np.zeros(8),
                supervisor="ok",
                loop=LoopStats(round(self.t_s / _DT_S), _DT_S, 1e-5, 5e-5, 1e-4, 0, 2e-4),
                game=None if self.game is None else dict(self.game),
            )

    def telemetry_since(self, t_s: float) -> dict[str, np.ndarray]:
        with self._lock:
            if not self.cols["t_s"]:
                return {
                    k: np.zeros((0,) if w == 1 else (0, w)) for k, w in TELEMETRY_COLUMNS.items()
                }
            # Keep the ring short: the recorder drains it every period.
            t = np.concatenate(self.cols["t_s"])
            keep = t > t_s
            return {k: np.concatenate(v)[keep] for k, v in self.cols.items()}

    def events_since(self, seq: int) -> list[Event]:
        with self._lock:
            return [e for e in self.events if e.seq > seq]

    def export_learned(self) -> dict[str, Any]:
        with self._lock:
            return {k: list(v) if isinstance(v, list) else v for k, v in self.learned.items()}

    def import_learned(self, data: dict[str, Any]) -> None:
        with self._lock:
            self.calls.append("import_learned")
            if data.get("version") != 1:
                raise ValueError(f"learned state version {data.get('version')} is not 1")
            self.learned = {k: list(v) if isinstance(v, list) else v for k, v in data.items()}
