"""Tasks: what the loop asks of the controller, tick by tick.

A task turns time and the current estimate into a :class:`Reference`. Positions in
task options are task coordinates in metres relative to the centre of the RBF grid
(``origin``); the task converts them to the shoulder frame the controller uses.

Kinds (``TaskSpec.kind``):

- ``zero_force``: transparent; the robot follows the patient with as little resistance
  as it can (no position feedback, no adaptation).
- ``assist``: the adaptive position law along a trajectory: ``min_jerk`` (point to
  point and back and forth) or ``sine`` (one axis, gradual introduction).
- ``hold``: hold the hand where it is when the task starts.
- ``reach_game``: each new target starts a minimum-jerk trajectory from the current
  hand position to the target (Figure 2); targets are reached, scored and timed.
- ``force_sine`` and ``force_hold``: cylinder force tracking on the cylinder bench.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from control.runtime.api import TaskSpec
from control.trajectories import ForceSine, MinJerk, MinJerkBackForth, Sine, min_jerk_duration

__all__ = ["RefMode", "Reference", "Task", "TaskContext", "make_task"]

AXES = {"x": 0, "y": 1, "z": 2}


class RefMode(enum.IntEnum):
    """What the controller step does with a reference."""

    OBSERVE = 0  #: estimate only; valves at the safe state
    POSITION = 1  #: adaptive position law (eqs. 2-5) down to the valves
    ZERO_FORCE = 2  #: desired task force zero: transparent
    CYLINDER_FORCE = 3  #: desired force of cylinder 0 given directly (bench)


@dataclass(frozen=True, slots=True)
class Reference:
    """One tick's reference: task-space trajectory or a cylinder force."""

    mode: RefMode
    x_d: np.ndarray  #: desired position (4,), shoulder frame
    xd_d: np.ndarray  #: desired velocity (4,)
    xdd_d: np.ndarray  #: desired acceleration (4,)
    f_d_n: float = 0.0  #: desired cylinder force the controller acts on (bench), N
    fd_d_n_s: float = 0.0  #: its rate, N/s
    f_now_n: float = 0.0  #: desired cylinder force at this tick (for the record), N
    adapt: bool = True  #: update a_hat this tick


@dataclass
class TaskContext:
    """What a task may know: the grid origin and how to tell the world about targets."""

    origin: np.ndarray  #: RBF grid centre as a task vector (4,), shoulder frame
    emit: Callable[[str, dict[str, Any]], None]  #: record an event
    on_target: Callable[[np.ndarray, float, float], None] | None = None  #: (target, t, T)
    #: How far ahead a task whose reference is known in advance hands it to the
    #: controller, s: the actuation delay (tube transport plus spool lag) the controller
    #: believes. Only the force tasks use it: a position reference comes through the
    #: position law and cannot be previewed.
    preview_s: float = 0.0


class Task:
    """Base class: a task produces a reference per tick and may expose game state."""

    kind = "task"
    position_task = True

    def start(self, t_s: float, x_hat: np.ndarray) -> None:
        """Called once at the tick the task starts."""

    def reference(self, t_s: float, x_hat: np.ndarray) -> Reference:
        raise NotImplementedError

    def game(self) -> dict[str, Any] | None:
        return None

    def finished(self, t_s: float) -> bool:
        return False


def _zeros() -> np.ndarray:
    return np.zeros(4)


class ZeroForceTask(Task):
    kind = "zero_force"
    position_task = False

    def reference(self, t_s, x_hat):
        return Reference(RefMode.ZERO_FORCE, x_hat.copy(), _zeros(), _zeros(), adapt=False)


class HoldTask(Task):
    kind = "hold"

    def __init__(self, ctx: TaskContext, at_m: list[float] | None = None) -> None:
        self._at = None if at_m is None else ctx.origin + _vec4(at_m)
        self._hold = _zeros()

    def start(self, t_s, x_hat):
        self._hold = x_hat.copy() if self._at is None else self._at

    def reference(self, t_s, x_hat):
        return Reference(RefMode.POSITION, self._hold.copy(), _zeros(), _zeros())


class TrajectoryTask(Task):
    """The adaptive position law along a trajectory; starts with a move to its start."""

    kind = "assist"

    def __init__(self, make: Callable[[float, np.ndarray], Callable], lead_in_s: float) -> None:
        self._make = make
        self._lead_in_s = lead_in_s
        self._traj: Callable | None = None
        self._lead: MinJerk | None = None

    def start(self, t_s, x_hat):
        self._traj = self._make(t_s + self._lead_in_s, x_hat)
        x0, _, _ = self._traj(t_s + self._lead_in_s)
        x0 = x0.copy()
        x0[3] = x_hat[3] if not np.isfinite(x0[3]) else x0[3]
        self._lead = MinJerk(x_hat.copy(), x0, t_s, self._lead_in_s) if self._lead_in_s else None

    def reference(self, t_s, x_hat):
        if self._lead is not None and not self._lead.done(t_s):
            x, xd, xdd = self._lead(t_s)
        else:
            x, xd, xdd = self._traj(t_s)
        return Reference(RefMode.POSITION, x, xd, xdd)


class ReachGameTask(Task):
    """The reaching game: targets shown one by one, each reached along minimum jerk.

    Options: ``targets`` (list of [x, y, z] relative to the grid centre; default a
    centre-out set), ``peak_speed_m_s``, ``reach_radius_m``, ``dwell_s`` (time inside
    the radius that counts as reached), ``timeout_s`` per target, ``rest_s`` between
    targets, ``repeat`` (cycle through the targets), ``duration_s`` (0 = until stopped).
    """

    kind = "reach_game"

    def __init__(
        self,
        ctx: TaskContext,
        targets: list[list[float]] | None = None,
        peak_speed_m_s: float = 0.15,
        reach_radius_m: float = 0.03,
        dwell_s: float = 0.3,
        timeout_s: float = 8.0,
        rest_s: float = 0.5,
        repeat: bool = True,
        duration_s: float = 0.0,
    ) -> None:
        if peak_speed_m_s <= 0 or reach_radius_m <= 0 or timeout_s <= 0:
            raise ValueError("peak_speed_m_s, reach_radius_m and timeout_s must be positive")
        if targets is None:
            targets = default_targets()
        if not targets:
            raise ValueError("targets must not be empty")
        self._ctx = ctx
        self._targets = [ctx.origin + _vec4(t) for t in targets]
        self.peak_speed_m_s = peak_speed_m_s
        self.reach_radius_m = reach_radius_m
        self.dwell_s = dwell_s
        self.timeout_s = timeout_s
        self.rest_s = rest_s
        self.repeat = repeat
        self.duration_s = duration_s
        self._i = -1
        self._move: MinJerk | None = None
        self._target: np.ndarray | None = None
        self._shown_at = 0.0
        self._inside_since: float | None = None
        self._rest_until: float | None = None
        self._hold = _zeros()
        self._t0 = 0.0
        self._t = 0.0
        self.shown = 0
        self.reached = 0
        self.score = 0

    def start(self, t_s, x_hat):
        self._t0 = t_s
        self._hold = x_hat.copy()
        self._rest_until = t_s + self.rest_s

    def _show_next(self, t_s: float, x_hat: np.ndarray) -> None:
        self._i += 1
        if self._i >= len(self._targets):
            if not self.repeat:
                self._target = None
                return
            self._i = 0
        target = self._targets[self._i].copy()
        target[3] = x_hat[3]
        start = self._hold.copy()
        dist = float(np.linalg.norm(target[:3] - start[:3]))
        T = max(min_jerk_duration(max(dist, 1e-3), self.peak_speed_m_s), 0.5)
        self._move = MinJerk(start, target, t_s, T)
        self._target = target
        self._shown_at = t_s
        self._inside_since = None
        self.shown += 1
        data = {
            "index": self.shown - 1,
            "target_m": target[:3].tolist(),
            "start_m": x_hat[:3].tolist(),
            "duration_s": T,
        }
        self._ctx.emit("target_shown", data)
        if self._ctx.on_target is not None:
            self._ctx.on_target(target.copy(), t_s, T)

    def reference(self, t_s, x_hat):
        self._t = t_s
        if self._rest_until is not None:
            if t_s >= self._rest_until and not self.finished(t_s):
                self._rest_until = None
                self._show_next(t_s, x_hat)
            else:
                return Reference(RefMode.POSITION, self._hold.copy(), _zeros(), _zeros())
        if self._target is None or self._move is None:
            return Reference(RefMode.POSITION, self._hold.copy(), _zeros(), _zeros())
        x, xd, xdd = self._move(t_s)
        dist = float(np.linalg.norm(x_hat[:3] - self._target[:3]))
        if dist <= self.reach_radius_m:
            if self._inside_since is None:
                self._inside_since = t_s
            elif t_s - self._inside_since >= self.dwell_s:
                self._end_target(t_s, x_hat, reached=True)
        else:
            self._inside_since = None
        if self._target is not None and t_s - self._shown_at > self.timeout_s:
            self._end_target(t_s, x_hat, reached=False)
        return Reference(RefMode.POSITION, x, xd, xdd)

    def _end_target(self, t_s: float, x_hat: np.ndarray, reached: bool) -> None:
        assert self._target is not None
        if reached:
            self.reached += 1
            self.score += 10 + int(max(0.0, self.timeout_s - (t_s - self._shown_at)))
        self._ctx.emit(
            "target_reached" if reached else "target_missed",
            {
                "index": self.shown - 1,
                "target_m": self._target[:3].tolist(),
                "end_m": x_hat[:3].tolist(),
                "elapsed_s": t_s - self._shown_at,
            },
        )
        self._hold = self._target.copy()
        self._target = None
        self._move = None
        self._rest_until = t_s + self.rest_s

    def finished(self, t_s):
        return self.duration_s > 0 and t_s - self._t0 >= self.duration_s

    def game(self):
        left = self.timeout_s - (self._t - self._shown_at) if self._target is not None else None
        return {
            "target_m": None if self._target is None else self._target[:3].tolist(),
            "score": self.score,
            "reached": self.reached,
            "shown": self.shown,
            "time_left_s": left,
        }


class ForceTask(Task):
    """Cylinder force tracking on the bench: a sine (Figs. 12, 13) or a constant.

    The desired force is known in advance, so the controller gets it ``preview_s``
    ahead: the air it commands now reaches the chamber one actuation delay later. This
    is not in the paper; ``preview_s = 0`` gives the paper's law.
    """

    kind = "force_sine"
    position_task = False

    def __init__(self, sine: ForceSine, preview_s: float = 0.0) -> None:
        self._sine = sine
        self.preview_s = preview_s

    def start(self, t_s, x_hat):
        self._sine = ForceSine(self._sine.amplitude_n, self._sine.frequency_hz,
                               self._sine.offset_n, t_s)

    def reference(self, t_s, x_hat):
        f, fd = self._sine(t_s + self.preview_s)
        now = self._sine(t_s)[0] if self.preview_s else f
        return Reference(RefMode.CYLINDER_FORCE, _zeros(), _zeros(), _zeros(), f, fd, now)


def default_targets() -> list[list[float]]:
    """A centre-out set in the horizontal plane of the grid centre, 15 cm out and back."""
    out: list[list[float]] = []
    for k in range(8):
        a = 2 * math.pi * k / 8
        out.append([0.15 * math.cos(a), 0.10 * math.sin(a), 0.0])
        out.append([0.0, 0.0, 0.0])
    return out


def _vec4(p: list[float] | np.ndarray) -> np.ndarray:
    p = np.asarray(p, dtype=float).ravel()
    if p.shape not in ((3,), (4,)) or not np.all(np.isfinite(p)):
        raise ValueError(f"a position must be 3 or 4 finite numbers, got {p.tolist()}")
    return np.concatenate([p, [0.0]]) if p.shape == (3,) else p


def _check_options(kind: str, options: dict[str, Any], allowed: set[str]) -> None:
    unknown = set(options) - allowed - {"patient"}
    if unknown:
        raise ValueError(
            f"unknown option(s) for task {kind!r}: {', '.join(sorted(unknown))}; "
            f"allowed: {', '.join(sorted(allowed))}"
        )


def make_task(spec: TaskSpec, ctx: TaskContext) -> Task:
    """Build a task from its spec; unknown kinds and options are refused by name."""
    o = dict(spec.options)
    kind = spec.kind
    if kind == "zero_force":
        _check_options(kind, o, set())
        return ZeroForceTask()
    if kind == "hold":
        _check_options(kind, o, {"at_m"})
        return HoldTask(ctx, o.get("at_m"))
    if kind in ("min_jerk", "position_sine", "assist"):
        return _trajectory_task(kind, o, ctx)
    if kind == "reach_game":
        allowed = {"targets", "peak_speed_m_s", "reach_radius_m", "dwell_s", "timeout_s",
                   "rest_s", "repeat", "duration_s"}
        _check_options(kind, o, allowed)
        o.pop("patient", None)
        return ReachGameTask(ctx, **o)
    if kind in ("force_sine", "force_hold"):
        allowed = {"force_amplitude_n", "frequency_hz", "force_n", "preview"}
        _check_options(kind, o, allowed)
        preview = ctx.preview_s if o.get("preview", True) else 0.0
        if kind == "force_hold":
            return ForceTask(ForceSine(0.0, 0.0, float(o.get("force_n", 20.0))), preview)
        sine = ForceSine(float(o.get("force_amplitude_n", 25.0)),
                         float(o.get("frequency_hz", 1.0)), float(o.get("force_n", 0.0)))
        return ForceTask(sine, preview)
    raise ValueError(
        f"unknown task kind {kind!r}; known: zero_force, hold, assist, min_jerk, "
        "position_sine, reach_game, force_sine, force_hold"
    )


def _trajectory_task(kind: str, o: dict[str, Any], ctx: TaskContext) -> Task:
    traj = o.get("trajectory", "sine" if kind == "position_sine" else "min_jerk")
    if kind == "assist":
        o = {k: v for k, v in o.items() if k != "trajectory"}
    lead_in_s = float(o.pop("lead_in_s", 2.0))
    axis = AXES.get(o.get("axis", "x"))
    if axis is None:
        raise ValueError(f"axis must be one of x, y, z, not {o.get('axis')!r}")
    if traj in ("sine", "position_sine"):
        _check_options(kind, o, {"axis", "amplitude_m", "frequency_hz", "fade_in_s"})
        A = float(o.get("amplitude_m", 0.025))
        f = float(o.get("frequency_hz", 1.0))
        fade = float(o.get("fade_in_s", 5.0))
        if A <= 0 or f <= 0 or fade < 0:
            raise ValueError("amplitude_m and frequency_hz must be positive, fade_in_s >= 0")

        def make_sine(t0: float, x_hat: np.ndarray) -> Callable:
            c = ctx.origin.copy()
            c[3] = x_hat[3]
            return Sine(c, axis, A, f, fade, t0)

        return TrajectoryTask(make_sine, lead_in_s)
    if traj == "min_jerk":
        _check_options(kind, o, {"axis", "from_m", "to_m", "peak_speed_m_s"})
        a = float(o.get("from_m", -0.2))
        b = float(o.get("to_m", 0.2))
        v = float(o.get("peak_speed_m_s", 0.148))
        if a == b or v <= 0:
            raise ValueError("from_m and to_m must differ and peak_speed_m_s be positive")

        def make_mj(t0: float, x_hat: np.ndarray) -> Callable:
            xa = ctx.origin.copy()
            xb = ctx.origin.copy()
            xa[3] = xb[3] = x_hat[3]
            xa[axis] += a
            xb[axis] += b
            return MinJerkBackForth(xa, xb, t0, min_jerk_duration(abs(b - a), v))

        return TrajectoryTask(make_mj, lead_in_s)
    raise ValueError(f"unknown trajectory {traj!r}; known: sine, min_jerk")
