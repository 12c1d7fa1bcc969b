"""Timing cases of the simulated rig for ``pneuwrex bench``.

Each case is a zero-argument callable that runs one unit of work on a rig built (and
compiled) when :func:`bench_cases` is called, so the timer sees only steady-state cost.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from control.clock import SimClock
from control.rig.base import Command

__all__ = ["bench_cases"]


def _tick_case(rig_cls, n_chambers: int, tick_s: float = 0.001,
               settle_s: float = 0.0) -> Callable[[], None]:
    clock = SimClock()
    rig = rig_cls(clock)
    rig.configure()
    rig.activate()
    rng = np.random.default_rng(0)
    u = 5.0 + 2.0 * rng.standard_normal(n_chambers)
    rig.write(Command(0, np.clip(u, 0.0, 10.0)))
    rig.read()
    if settle_s > 0:
        rig.advance(settle_s)

    def tick() -> None:
        clock.sleep_until(clock.now() + tick_s)
        rig.read()

    return tick


def _advance_case(rig_cls, n_chambers: int, settle_s: float = 0.0) -> Callable[[], None]:
    clock = SimClock()
    rig = rig_cls(clock)
    rig.configure()
    rig.activate()
    rig.write(Command(0, np.full(n_chambers, 6.0)))
    rig.advance(0.001 + settle_s)

    def plant_1ms() -> None:
        rig.advance(0.001)

    return plant_1ms


def bench_cases() -> list[tuple[str, Callable[[], None]]]:
    """(name, zero-argument callable) pairs: one 1 ms tick of each simulated rig.

    ``*_tick`` is a whole ``read()`` after the clock moved 1 ms (plant plus sensors);
    ``*_plant_1ms`` is the plant alone, 1 ms of plant time. The arm cases first let the
    arm come to rest under fixed voltages (3 s), so they time the steady state; an arm
    in fast motion also re-linearizes its dynamics (``sim.arm_relinearize``, about every
    ``arm.relin_rad`` of joint travel).
    """
    from control.rig.sim.benches import CylinderBench, ValveBench

    cases = [
        ("sim.cylinder_bench_tick", _tick_case(CylinderBench, 2)),
        ("sim.valve_bench_tick", _tick_case(ValveBench, 2)),
        ("sim.cylinder_bench_plant_1ms", _advance_case(CylinderBench, 2)),
    ]
    try:
        from control.rig.sim.rig import SimRig
    except ImportError:  # the arm needs control.laws.kinematics
        return cases
    arm = SimRig(SimClock())
    arm.configure()
    cases += [
        ("sim.arm_tick", _tick_case(SimRig, 8, settle_s=3.0)),
        ("sim.arm_plant_1ms", _advance_case(SimRig, 8, settle_s=3.0)),
        ("sim.arm_relinearize", arm._linearize),
    ]
    return cases
