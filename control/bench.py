"""``pneuwrex bench``: speed figures, reported as min / median / p99 / max.

Benchmarks report; tests assert behaviour. Sections:

- default: every hot law and one whole controller step (per-call times over at least
  10,000 calls), the estimator step beside filterpy's ``KalmanFilter`` doing the same
  four-axis update, and the simulated rig plus the controller step as a real-time factor;
- ``--realtime``: the loop on the wall clock for ``--seconds`` (default 60) against the
  simulated rig, beside a bare timing loop, idle and with another process loading a CPU;
- ``--api``: latency and throughput of the service's queries on SQLite and PostgreSQL.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
import time
from collections.abc import Callable

import numpy as np

__all__ = ["add_arguments", "main", "time_calls"]

#: Modules that offer ``bench_cases() -> list[(name, callable)]``.
CASE_MODULES = [
    "control.laws.kinematics",
    "control.laws.estimator",
    "control.laws.position",
    "control.laws.chambers",
    "control.laws.force",
    "control.laws.valve",
    "control.controller",
    "control.rig.protocol",
    "control.rig.sim",
]


def time_calls(fn: Callable[[], object], n: int = 10_000, warmup: int = 200) -> dict[str, float]:
    """Time ``n`` calls one by one; figures in microseconds."""
    for _ in range(warmup):
        fn()
    t = np.empty(n)
    clock = time.perf_counter_ns
    for i in range(n):
        t0 = clock()
        fn()
        t[i] = clock() - t0
    t /= 1e3
    return {
        "calls": n,
        "min_us": float(t.min()),
        "median_us": float(np.median(t)),
        "p99_us": float(np.percentile(t, 99)),
        "max_us": float(t.max()),
    }


def law_cases() -> list[tuple[str, Callable[[], object]]]:
    cases: list[tuple[str, Callable[[], object]]] = []
    for name in CASE_MODULES:
        try:
            module = importlib.import_module(name)
        except ImportError as exc:
            print(f"skipping {name}: {exc}", file=sys.stderr)
            continue
        get = getattr(module, "bench_cases", None)
        if get is not None:
            cases.extend(get())
    return cases


def filterpy_comparison(n: int) -> dict[str, object]:
    """The estimator's four-axis step against filterpy doing the same update."""
    try:
        from filterpy.kalman import KalmanFilter
    except ImportError:
        return {"skipped": "filterpy is not installed (pip install -e '.[bench]')"}
    from control.laws import estimator as est

    cases = dict(est.bench_cases())
    ours_name = next(k for k in cases if "observer" in k or "kalman" in k)
    ours = time_calls(cases[ours_name], n)
    dt = 1e-3
    alpha = 56.36
    A, _B, C = est.observer_matrices(alpha)[:3]
    Ad = np.eye(3) + A * dt
    filters = []
    for _ in range(4):
        kf = KalmanFilter(dim_x=3, dim_z=1, dim_u=1)
        kf.F = Ad
        kf.B = np.array([[0.0], [0.0], [alpha * dt]])
        kf.H = C.reshape(1, 3)
        kf.Q *= 1e-6
        kf.R *= 1e-8
        filters.append(kf)
    z = np.array([[0.01]])
    u = np.array([[0.1]])

    def filterpy_step() -> None:
        for kf in filters:
            kf.predict(u=u)
            kf.update(z)

    theirs = time_calls(filterpy_step, max(2000, n // 5))
    return {
        "ours": {"case": ours_name, **ours},
        "filterpy": theirs,
        "speedup_median": theirs["median_us"] / ours["median_us"],
    }


def _spread(values: list[float]) -> dict[str, float]:
    return {"min": float(np.min(values)), "median": float(np.median(values)),
            "max": float(np.max(values))}


def realtime_factor(seconds: float = 10.0, blocks: int = 5) -> dict[str, object]:
    """The simulated rig plus the whole controller step on one core, simulated clock.

    Exactly the issue's figure: read, step, write in a plain loop, the arm tracking a
    1 Hz sine so the plant relinearizes as it moves; the runtime's own bookkeeping
    (telemetry, snapshots, supervisor) is measured separately as ``runtime_factor``.
    Each is timed over ``blocks`` equal blocks of ``seconds`` in all and reported as the
    median block with the min and max beside it (a shared machine loses the CPU for
    milliseconds at a time, which one long block hides in its mean). ``tick_parts_us``
    splits a tick into the rig's read (plant and sensors), making the reference, the
    controller step and the write, from a further timed run.
    """
    from control import controller as ctl
    from control.compose import build_sim_runtime, zero_transducers
    from control.rig.base import Command
    from control.runtime.api import TaskSpec
    from control.runtime.tasks import Reference, RefMode
    from control.trajectories import Sine

    runtime, rig = build_sim_runtime(seed=1)
    params, clock, dt = runtime.params, runtime.clock, runtime.period_s
    rig.configure()
    rig.activate()
    reading = rig.read()
    state = ctl.initial_state(params, reading)
    sine = Sine(state.x_hat.copy(), 0, 0.025, 1.0, fade_in_s=0.0)
    t = 0.0
    clk = time.perf_counter_ns
    parts = np.zeros(4)  # ns in read, reference, step, write

    def run(n: int, timed: bool = False) -> None:
        nonlocal t, state
        for _ in range(n):
            t0 = clk()
            t += dt
            clock.sleep_until(t)
            r = rig.read()
            t1 = clk()
            x, xd, xdd = sine(t)
            ref = Reference(RefMode.POSITION, x, xd, xdd)
            t2 = clk()
            u, state = ctl.step(r, ref, state, params, dt)
            t3 = clk()
            rig.write(Command(0, u))
            if timed:
                parts[:] += (t1 - t0, t2 - t1, t3 - t2, clk() - t3)

    def block_walls(advance: Callable[[int], None]) -> list[float]:
        n = int(seconds / blocks / dt)
        walls = []
        for _ in range(blocks):
            t0 = time.perf_counter()
            advance(n)
            walls.append(time.perf_counter() - t0)
        return walls

    run(200)  # load compiled code
    walls = block_walls(run)
    n_parts = int(seconds / dt) // 4
    run(n_parts, timed=True)  # where the time goes (the clock calls cost a little)
    per_tick_us = parts / n_parts / 1e3
    # the same with the whole runtime around it
    runtime2, rig2 = build_sim_runtime(seed=1)
    zero_transducers(runtime2, rig2)
    runtime2.start_task(TaskSpec("position_sine", {"amplitude_m": 0.025, "frequency_hz": 1.0}))
    runtime2.run_for(0.5)
    walls_rt = block_walls(lambda n: runtime2.run_for(n * dt))
    block_s = seconds / blocks
    factors = [block_s / w for w in walls]
    return {
        "simulated_s": seconds,
        "blocks": blocks,
        "realtime_factor": float(np.median(factors)),
        "realtime_factor_spread": _spread(factors),
        "tick_us": _spread([1e6 * w / (block_s / dt) for w in walls]),
        "tick_parts_us": dict(zip(("rig_read", "reference", "controller_step", "rig_write"),
                                  map(float, per_tick_us), strict=True)),
        "runtime_factor": float(np.median([block_s / w for w in walls_rt])),
        "runtime_factor_spread": _spread([block_s / w for w in walls_rt]),
    }


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--calls", type=int, default=10_000, help="calls per case")
    parser.add_argument("--realtime", action="store_true", help="wall-clock loop lateness")
    parser.add_argument("--seconds", type=float, default=60.0, help="--realtime duration")
    parser.add_argument("--api", action="store_true", help="service query latency")
    parser.add_argument("--patients", type=int, default=1000, help="--api: patients seeded")
    parser.add_argument("--sessions", type=int, default=20, help="--api: sessions each")


def main(args: argparse.Namespace) -> int:
    if args.calls < 10_000:
        print("note: fewer than 10,000 calls per case", file=sys.stderr)
    out: dict[str, object] = {}
    if args.realtime:
        from control.runtime.bench_realtime import realtime_bench

        out["realtime"] = realtime_bench(args.seconds)
    elif args.api:
        from server.bench_api import run_api_benches

        out["api"] = run_api_benches(args.patients, args.sessions)
    else:
        laws = {}
        for name, fn in law_cases():
            laws[name] = time_calls(fn, args.calls)
            if not args.json:
                r = laws[name]
                print(
                    f"{name:40s} min {r['min_us']:8.2f}  median {r['median_us']:8.2f}  "
                    f"p99 {r['p99_us']:8.2f}  max {r['max_us']:9.2f} us"
                )
        out["laws"] = laws
        out["estimator_vs_filterpy"] = filterpy_comparison(args.calls)
        out["plant_and_controller"] = realtime_factor()
    # Without --json the per-law lines are already printed; the rest follows as JSON.
    shown = out if args.json else {k: v for k, v in out.items() if k != "laws"}
    print(json.dumps(shown, indent=2))
    return 0
