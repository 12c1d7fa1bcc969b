"""``pneuwrex bench --realtime``: tick lateness of the loop on the wall clock.

Each phase runs for the same time on this machine, in the same run, so the figures
compare against the machine's own noise floor (a bare loop doing nothing but keeping
time): the loop alone, the loop while another process loads a CPU, and the bare loop
under the same load.
"""

from __future__ import annotations

import subprocess
import sys
import time

import numpy as np

from control.clock import WallClock

__all__ = ["bare_loop", "realtime_bench", "runtime_loop"]

LATE_THRESHOLD_S = 0.0005


def _summary(late_s: np.ndarray, period_s: float) -> dict[str, float]:
    return {
        "ticks": int(late_s.size),
        "late_p50_ms": float(np.percentile(late_s, 50) * 1e3),
        "late_p99_ms": float(np.percentile(late_s, 99) * 1e3),
        "late_p999_ms": float(np.percentile(late_s, 99.9) * 1e3),
        "late_max_ms": float(late_s.max() * 1e3),
        "late_over_0_5ms_pct": float(np.mean(late_s > LATE_THRESHOLD_S) * 100),
        "overruns": int(np.sum(late_s > 0.5 * period_s)),
    }


def bare_loop(seconds: float, rate_hz: float = 1000.0) -> dict[str, float]:
    """Keep time at ``rate_hz`` with the runtime's clock and do nothing else."""
    clock = WallClock()
    period = 1.0 / rate_hz
    n = int(seconds * rate_hz)
    late = np.empty(n)
    t_next = clock.now()
    for i in range(n):
        clock.sleep_until(t_next)
        late[i] = clock.now() - t_next
        t_next += period
        now = clock.now()
        if now - t_next > 10 * period:
            t_next = now
    return _summary(late, period)


def runtime_loop(seconds: float, rate_hz: float = 1000.0) -> dict[str, float]:
    """The real runtime thread on the wall clock, simulated rig, sine tracking."""
    from control.compose import build_sim_runtime
    from control.runtime.api import TaskSpec

    runtime, _rig = build_sim_runtime(seed=3, clock=WallClock(), rate_hz=rate_hz)
    lates: list[float] = []
    tick = runtime.tick

    def timed_tick() -> None:  # record each tick's lateness exactly
        t_due = runtime._t_next if runtime._t_next is not None else runtime.clock.now()
        tick()
        lates.append(runtime._last_tick_start - t_due)

    runtime.tick = timed_tick  # type: ignore[method-assign]
    runtime.start_task(TaskSpec("position_sine", {"amplitude_m": 0.025, "frequency_hz": 1.0}))
    runtime.start()
    time.sleep(seconds)
    runtime.close()
    stats = runtime.loop_stats()
    out = _summary(np.asarray(lates[200:]), 1.0 / rate_hz)
    out["longest_tick_ms"] = stats.longest_tick_s * 1e3
    out["mode_at_end"] = runtime.mode.value
    return out


def _cpu_hog() -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", "while True: pass"])


def realtime_bench(seconds: float = 60.0) -> dict[str, object]:
    """All phases, each ``seconds`` long."""
    out: dict[str, object] = {"seconds_per_phase": seconds}
    out["bare_idle"] = bare_loop(seconds)
    out["runtime_idle"] = runtime_loop(seconds)
    hog = _cpu_hog()
    try:
        out["bare_loaded"] = bare_loop(seconds)
        out["runtime_loaded"] = runtime_loop(seconds)
    finally:
        hog.kill()
        hog.wait()
    for phase in ("idle", "loaded"):
        bare = out[f"bare_{phase}"]["late_over_0_5ms_pct"]
        ours = out[f"runtime_{phase}"]["late_over_0_5ms_pct"]
        out[f"late_ratio_{phase}"] = ours / bare if bare > 0 else None
    return out
