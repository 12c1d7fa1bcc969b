"""Composition of the control side: a rig, controller parameters and the runtime.

The one place that decides which rig, which valve map and which gains go together
for a simulated run; the service's composition root (``server/compose.py``), the
scenario runner and the benchmarks all build their runtime here.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from control import controller as ctl
from control.clock import Clock, SimClock
from control.runtime.api import Mode
from control.runtime.loop import Runtime

__all__ = ["build_runtime", "build_sim_rig", "build_sim_runtime", "zero_transducers"]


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
    :class:`control.clock.SimClock` (advance it with ``runtime.run_for``). A simulated arm
    has its potentiometers calibrated on a jig first (``controller["pots"]`` unless
    given; :func:`control.calibrate.fit_pot_calibration`).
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
        if "pots" not in (controller or {}):
            # the simulated rig comes calibrated, as a real one is once on a jig
            from control.calibrate import fit_pot_calibration, jig_poses

            poses = jig_poses()
            controller = {**(controller or {}),
                          "pots": fit_pot_calibration(poses, rig.jig_pot_readings(poses))}
    runtime = build_runtime(rig, clock, controller, patient, rate_hz, on_target, **runtime_kw)
    return runtime, rig


def zero_transducers(runtime: Runtime, rig=None) -> dict[str, Any]:
    """Tick the vented rig in this thread until the runtime has zeroed its transducers.

    The runtime zeroes them by itself when the rig comes up (and a task asked for
    meanwhile waits, :mod:`control.runtime.zeroing`); the scenario runner, calibration and
    benchmarks call this before they start a task so that the task starts from the same
    state as it did without zeroing. Returns the zeroing's state, duration and offsets
    (with the simulated rig's true offsets beside them when ``rig`` is simulated).

    A vented arm falls: with a simulated arm given as ``rig``, the patient rests and the
    hand is held at its start pose meanwhile by its own static support wrench (a
    therapist holding the arm; the simulated patient's ``static_support_wrench``), let go
    when zeroing is done.
    A simulated rig's supply is shut meanwhile by the runtime itself (an exact zero,
    ``ZeroingSettings.shut_supply``); this returns once it reads open again.
    """
    z = runtime.zeroing
    t0 = runtime.clock.now()
    if z.settings is None:
        return {"zeroing": z.state.value}
    hold = rig is not None and rig.info.kind == "arm" and hasattr(rig, "patient")
    if hold:
        # The patient rests meanwhile: an arm moved while the chambers vent pumps them,
        # and the zero would take that pressure for offset.
        effort, rig.patient.effort = rig.patient.effort, "relaxed"
        x0 = rig.true_state()["x"]
        rig.push(rig.patient.static_support_wrench(x0), 3600.0)
    limit = round((z.settings.timeout_s + 1.0) / runtime.period_s)
    for _ in range(limit):
        if runtime.ready_for_task or runtime.mode is Mode.FAULT:
            break
        runtime.tick()
    if hold:
        rig.push(np.zeros(4), 0.0)
        rig.patient.effort = effort
    n = runtime.rig.info.n_chambers
    out: dict[str, Any] = {
        "zeroing": z.state.value,
        "zeroing_s": float(runtime.clock.now() - t0),
        "p_offset_pa": [float(v) for v in z.offset_pa],
        "supply_shut": z.supply_shut,
    }
    sensors = getattr(rig, "_p_sensors", None)
    if sensors is not None:  # the simulated rig's truth
        out["p_offset_true_pa"] = [float(v) for v in sensors.offset_pa[:n]]
        out["p_offset_residual_pa"] = [float(a - b) for a, b in
                                       zip(z.offset_pa, sensors.offset_pa[:n], strict=True)]
    return out
