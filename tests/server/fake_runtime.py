"""A small stand-in for the runtime facade: synthetic minimum-jerk reaches on a fake clock.

Nothing runs in a thread: the test calls :meth:`FakeRuntime.reach` or :meth:`FakeRuntime.hold`
to advance the fake clock and produce samples and events.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from control.runtime.api import TELEMETRY_COLUMNS, Event, LoopStats, Mode, Snapshot, TaskSpec

__all__ = ["FakeRuntime", "min_jerk"]

START_M = np.array([0.0, 0.40, -0.10])


def min_jerk(tau: np.ndarray) -> np.ndarray:
    """Normalised minimum-jerk position s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5."""
    return 10 * tau**3 - 15 * tau**4 + 6 * tau**5


class FakeRuntime:
    """Implements :class:`control.runtime.api.RuntimeFacade` with scripted data."""

    def __init__(self, rate_hz: float = 250.0) -> None:
        self.dt_s = 1.0 / rate_hz
        self.t_s = 0.0
        self.mode = Mode.INACTIVE
        self.task: TaskSpec | None = None
        self.hand_m = START_M.copy()
        self.force_n = np.array([0.0, 0.0, 12.0])
        self.cols: dict[str, list[np.ndarray]] = {k: [] for k in TELEMETRY_COLUMNS}
        self.events: list[Event] = []
        self.imported: list[dict[str, Any]] = []
        self.params: dict[str, Any] = {}
        self.learned = {
            "version": 1,
            "a_hat": [0.0] * 360,
            "leak_hat_kg_s": [0.0] * 8,
            "delta_v": [0.0] * 4,
        }
        self.calls: list[str] = []

    # --- scripting -------------------------------------------------------------------
    def _emit(self, kind: str, /, **data: Any) -> None:
        self.events.append(Event(len(self.events) + 1, self.t_s, kind, data))

    def _samples(self, x: np.ndarray) -> None:
        n = x.shape[0]
        t = self.t_s + self.dt_s * np.arange(1, n + 1)
        xd = np.gradient(x, self.dt_s, axis=0) if n > 1 else np.zeros_like(x)
        x4 = np.column_stack([x, np.zeros(n)])
        xd4 = np.column_stack([xd, np.zeros(n)])
        F4 = np.tile(np.r_[self.force_n, 0.0], (n, 1))
        values = {
            "t_s": t,
            "x_hat": x4,
            "xd_hat": xd4,
            "x_des": x4,
            "xd_des": xd4,
            "F_des": F4,
            "f_des": F4,
            "f_meas": F4,
            "p_chamber_pa": np.full((n, 8), 3e5),
            "u_spool_v": np.full((n, 8), 5.0),
            "leak_hat_kg_s": np.zeros((n, 8)),
            "mode": np.full(n, float(list(Mode).index(self.mode))),
            "supervisor_ok": np.ones(n),
        }
        for k, v in values.items():
            self.cols[k].append(np.asarray(v, dtype=float))
        self.t_s = float(t[-1])
        self.hand_m = x[-1].copy()

    def hold(self, duration_s: float) -> None:
        """Keep the hand still for ``duration_s``."""
        n = max(1, round(duration_s / self.dt_s))
        self._samples(np.tile(self.hand_m, (n, 1)))

    def reach(self, target_m: np.ndarray, T_s: float = 1.0, reaction_s: float = 0.2) -> None:
        """Show a target, wait ``reaction_s``, reach it in ``T_s`` (minimum jerk), report it."""
        target = np.asarray(target_m, dtype=float)
        self._emit("target_shown", target_m=target.tolist())
        self.hold(reaction_s)
        start = self.hand_m.copy()
        tau = np.arange(1, round(T_s / self.dt_s) + 1) * self.dt_s / T_s
        self._samples(start + np.outer(min_jerk(tau), target - start))
        self._emit("target_reached", target_m=target.tolist())
        # learning grows with use, so map snapshots differ
        self.learned["a_hat"] = [a + 0.5 for a in self.learned["a_hat"]]

    def trip(self, reason: str = "pressure limit") -> None:
        """The supervisor trips."""
        self.mode = Mode.FAULT
        self._emit("trip", reason=reason)

    # --- the facade ------------------------------------------------------------------
    def start_task(self, task: TaskSpec) -> None:
        self.calls.append("start_task")
        if self.mode in (Mode.FAULT, Mode.ESTOPPED):
            raise RuntimeError(f"refused in {self.mode.value}")
        self.mode, self.task = Mode.ACTIVE, task
        self._emit("task_started", kind=task.kind)

    def stop_task(self) -> None:
        self.calls.append("stop_task")
        if self.mode is Mode.ACTIVE:
            self.mode = Mode.INACTIVE
        self.task = None
        self._emit("task_stopped")

    def estop(self, reason: str = "operator") -> None:
        self.calls.append("estop")
        self.mode = Mode.ESTOPPED
        self._emit("estop", reason=reason)

    def reset(self) -> None:
        self.calls.append("reset")
        if self.mode in (Mode.FAULT, Mode.ESTOPPED):
            self.mode = Mode.INACTIVE
            self._emit("reset")

    def rezero(self) -> None:
        self.calls.append("rezero")
        self._emit("zeroing", state="venting")

    def set_params(self, changes: dict[str, Any]) -> None:
        self.params.update(changes)

    def snapshot(self) -> Snapshot:
        x4 = np.r_[self.hand_m, 0.0]
        z4 = np.zeros(4)
        return Snapshot(
            t_s=self.t_s,
            tick=round(self.t_s / self.dt_s),
            mode=self.mode,
            task=None if self.task is None else self.task.kind,
            x_hat=x4,
            xd_hat=z4,
            x_des=x4,
            q=z4,
            F_des=np.r_[self.force_n, 0.0],
            f_des=z4,
            f_meas=z4,
            p_chamber_pa=np.full(8, 3e5),
            u_spool_v=np.full(8, 5.0),
            leak_hat_kg_s=np.zeros(8),
            supervisor="ok" if self.mode is not Mode.FAULT else "pressure limit",
            loop=LoopStats(round(self.t_s / self.dt_s), self.dt_s, 1e-5, 5e-5, 1e-4, 0, 2e-4),
            game=None,
        )

    def telemetry_since(self, t_s: float) -> dict[str, np.ndarray]:
        if not self.cols["t_s"]:
            return {k: np.zeros((0,) if w == 1 else (0, w)) for k, w in TELEMETRY_COLUMNS.items()}
        t = np.concatenate(self.cols["t_s"])
        keep = t > t_s
        return {k: np.concatenate(v)[keep] for k, v in self.cols.items()}

    def events_since(self, seq: int) -> list[Event]:
        return [e for e in self.events if e.seq > seq]

    def export_learned(self) -> dict[str, Any]:
        self.calls.append("export_learned")
        return {k: list(v) if isinstance(v, list) else v for k, v in self.learned.items()}

    def import_learned(self, data: dict[str, Any]) -> None:
        self.calls.append("import_learned")
        if data.get("version") != 1:
            raise ValueError(f"learned state version {data.get('version')} is not 1")
        self.imported.append(data)
        self.learned = {k: list(v) if isinstance(v, list) else v for k, v in data.items()}
