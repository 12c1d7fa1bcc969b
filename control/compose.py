"""Composition of the control side: a rig, controller parameters and the runtime.

The one place that decides which rig, which valve map and which gains go together
for a simulated run; the service's composition root (``server/compose.py``), the
scenario runner and the benchmarks all build their runtime here.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from control import controller as ctl
from control.clock import Clock, SimClock
from control.runtime.loop import Runtime

__all__ = ["build_runtime", "build_sim_rig", "build_sim_runtime"]


def build_sim_rig(
    clock: Clock, kind: str = "arm", overrides: Mapping[str, Any] | None = None, seed: int = 0
):
    """A simulated rig of ``kind`` ("arm", "cylinder" or "valve_bench")."""
    from control.rig import sim

    config = sim.SimConfig.from_overrides(overrides or {})
    names = {"arm": "SimRig", "cylinder": "CylinderBench", "valve_bench": "ValveBench"}
    if kind not in names:
        raise ValueError(f"rig kind must be one of {', '.join(names)}, not {kind!r}")
    return getattr(sim, names[kind])(clock, config, seed=seed)


def build_runtime(rig, clock: Clock, controller: Mapping[str, Any] | None = None,
                  patient: Mapping[str, Any] | None = None, rate_hz: float = 1000.0,
                  on_target=None, **runtime_kw) -> Runtime:
    """A runtime on ``rig`` with controller options (see ``ControllerParams.build``)."""
    params = ctl.ControllerParams.build(
        rig.info.kind, dt=1.0 / rate_hz, options=controller, patient=patient
    )
    return Runtime(rig, params, clock, rate_hz=rate_hz, on_target=on_target, **runtime_kw)


def build_sim_runtime(
    seed: int = 0,
    clock: Clock | None = None,
    kind: str = "arm",
    rig_overrides: Mapping[str, Any] | None = None,
    controller: Mapping[str, Any] | None = None,
    rate_hz: float = 1000.0,
    **runtime_kw,
) -> tuple[Runtime, Any]:
    """A runtime on a simulated rig; the simulated patient sees the game's targets.

    Returns ``(runtime, rig)``; with no clock given the run is on a fresh
    :class:`control.clock.SimClock` (advance it with ``runtime.run_for``).
    """
    clock = clock or SimClock()
    rig = build_sim_rig(clock, kind, rig_overrides, seed)
    patient = None
    on_target = None
    if kind == "arm":
        cfg = rig.config.patient
        patient = {**rig.patient_geometry(),
                   "arm_weight_n": cfg.arm_weight_n if cfg.attached else 0.0}
        on_target = rig.patient.set_intent_target_callback()
    runtime = build_runtime(rig, clock, controller, patient, rate_hz, on_target, **runtime_kw)
    return runtime, rig
