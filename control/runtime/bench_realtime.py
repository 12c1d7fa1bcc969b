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


def _time_ticks(runtime) -> list[float]:
    """Record each tick's exact lateness (the loop's own histogram bins it)."""
    lates: list[float] = []
    tick = runtime.tick

    def timed_tick() -> None:
        t_due = runtime._t_next if runtime._t_next is not None else runtime.clock.now()
        tick()
        lates.append(runtime._last_tick_start - t_due)

    runtime.tick = timed_tick  # type: ignore[method-assign]
    return lates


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
    from control.compose import build_sim_runtime, zero_transducers
    from control.runtime.api import TaskSpec

    runtime, rig = build_sim_runtime(seed=3, clock=WallClock(), rate_hz=rate_hz)
    zero_transducers(runtime, rig)  # about 0.7 s of wall clock
    runtime.start_task(TaskSpec("position_sine", {"amplitude_m": 0.025, "frequency_hz": 1.0}))
    runtime.warm_up()
    lates = _time_ticks(runtime)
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
    out["runtime_serving_thread"] = runtime_serving(seconds, process=False)
    out["runtime_serving_process"] = runtime_serving(seconds, process=True)
    hog = _cpu_hog()
    try:
        out["bare_loaded"] = bare_loop(seconds)
        out["runtime_loaded"] = runtime_loop(seconds)
    finally:
        hog.kill()
        hog.wait()
    # The service and its client load the CPUs as the hog does: the loaded bare loop is
    # the fair floor for the serving phases; the idle one is shown too.
    for phase, bare_phase in (("idle", "idle"), ("loaded", "loaded"),
                              ("serving_thread", "loaded"), ("serving_process", "loaded"),
                              ("serving_thread_vs_idle", "idle"),
                              ("serving_process_vs_idle", "idle")):
        bare = out[f"bare_{bare_phase}"]["late_over_0_5ms_pct"]
        ours = out[f"runtime_{phase.removesuffix('_vs_idle')}"]["late_over_0_5ms_pct"]
        out[f"late_ratio_{phase}"] = ours / bare if bare > 0 else None
    return out


_LOAD_SCRIPT = r"""
import asyncio, json, sys, time
import httpx, websockets
base, email, password, seconds = sys.argv[1], sys.argv[2], sys.argv[3], float(sys.argv[4])
async def main():
    async with httpx.AsyncClient(base_url=base, timeout=5.0) as c:
        tok = (await c.post("/api/v1/auth/login",
                            json={"email": email, "password": password})).json()["access_token"]
        h = {"Authorization": f"Bearer {tok}"}
        n = 0
        ws_url = base.replace("http", "ws") + "/api/v1/runtime/ws?token=" + tok
        async def ws_reader():
            async with websockets.connect(ws_url) as ws:
                end = time.monotonic() + seconds
                while time.monotonic() < end:
                    await ws.recv()
        task = asyncio.create_task(ws_reader())
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            await c.get("/api/v1/runtime", headers=h)
            await c.get("/api/v1/patients", headers=h)
            n += 2
            await asyncio.sleep(0.02)
        await task
        print(json.dumps({"requests": n}))
asyncio.run(main())
"""


def runtime_serving(seconds: float, process: bool, rate_hz: float = 1000.0) -> dict[str, float]:
    """The loop beside the service (HTTP requests, a 30 Hz WebSocket) and the 3D scene.

    uvicorn answers a client process (~100 requests/s plus the live socket) and viser
    updates its scene at 30 Hz. With ``process=False`` the loop is a thread of that same
    interpreter; with ``process=True`` it runs in its own process, as ``pneuwrex serve``
    runs it, and its lateness comes from the loop's own statistics.
    """
    import socket
    import tempfile
    import threading

    import uvicorn

    from control.runtime.api import TaskSpec
    from server.bootstrap import create_first_admin
    from server.compose import build_services
    from server.config import get_settings
    from server.migrate import upgrade

    with tempfile.TemporaryDirectory() as tmp:
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            api_port = s.getsockname()[1]
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            viewer_port = s.getsockname()[1]
        url = f"sqlite:///{tmp}/bench.db"
        settings = get_settings(database_url=url, api_port=api_port, viewer_port=viewer_port)
        upgrade(url)
        create_first_admin(url, "bench@pneuwrex.local", "bench-password-1", clinic="Bench")
        services = build_services(settings, with_scene=True, seed=3, process=process)
        runtime = services.runtime
        lates: list[float] = []
        if not process:
            runtime.warm_up()
            lates = _time_ticks(runtime)
        server = uvicorn.Server(uvicorn.Config(services.app, host="127.0.0.1", port=api_port,
                                               log_level="warning"))
        web = threading.Thread(target=server.run, daemon=True)
        web.start()
        while not server.started:
            time.sleep(0.05)
        runtime.start_task(TaskSpec("reach_game", {}))
        services.start()
        stats0 = runtime.snapshot().loop
        load = subprocess.Popen(
            [sys.executable, "-c", _LOAD_SCRIPT, f"http://127.0.0.1:{api_port}",
             "bench@pneuwrex.local", "bench-password-1", str(seconds)],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )
        out_text, err_text = load.communicate(timeout=seconds + 60)
        if load.returncode:
            print(err_text, file=sys.stderr)
        stats1 = runtime.snapshot().loop
        services.stop()
        server.should_exit = True
        web.join(10)
    if process:  # the loop's own histogram (log bins: percentiles to within 6 %)
        ticks = stats1.ticks - stats0.ticks
        late = stats1.overruns - stats0.overruns
        out = {
            "ticks": ticks,
            "late_p50_ms": stats1.late_p50_s * 1e3,
            "late_p99_ms": stats1.late_p99_s * 1e3,
            "late_p999_ms": stats1.late_p999_s * 1e3,
            "late_over_0_5ms_pct": 100.0 * late / max(ticks, 1),
            "overruns": late,
            "longest_tick_ms": stats1.longest_tick_s * 1e3,
        }
    else:
        out = _summary(np.asarray(lates[200:]), 1.0 / rate_hz)
    try:
        import json

        out["requests_served"] = json.loads(out_text.strip().splitlines()[-1])["requests"]
    except (ValueError, IndexError, KeyError):
        out["requests_served"] = None
    return out
