"""The composition root: the one place that builds rig, runtime, service and 3D scene.

``pneuwrex serve`` and the end-to-end tests call :func:`build_services`; nothing else
constructs these pieces or wires them together.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from fastapi import FastAPI

from control.clock import Clock, WallClock
from control.compose import build_runtime, build_sim_runtime
from control.runtime.api import TaskSpec
from control.runtime.loop import Runtime
from server.config import Settings
from server.main import create_app

__all__ = ["SIM_PATIENT", "ConsoleRuntime", "Services", "build_services", "console_gains",
           "console_task", "game_targets"]

log = logging.getLogger("pneuwrex.compose")


@dataclass
class Services:
    """Everything ``pneuwrex serve`` runs, with one start and one stop."""

    settings: Settings
    runtime: Any  #: a Runtime, or a ProcessRuntime with the same facade
    rig: Any  #: the rig, when it lives in this process
    app: FastAPI
    scene: Any | None

    def start(self) -> None:
        """Start the controller thread, then the 3D scene."""
        self.runtime.start()
        if self.scene is not None:
            self.scene.start()

    def stop(self) -> None:
        """Stop the scene, then stop the loop and vent the rig."""
        if self.scene is not None:
            self.scene.stop()
        self.runtime.close()


#: The simulated patient on ``rig = "sim"``: they play the reaching game (``reach``
#: effort toward each target the game shows) with a gravity weakness at half strength,
#: so the learned impairment map has something to find.
SIM_PATIENT = {"effort": "reach", "impairment": "gravity", "strength": 0.5}
#: The simulated rig of the console: that patient, and a table under the hand so the
#: arm rests where the RBF grid can lift it whenever the robot vents.
SIM_RIG = {"patient": dict(SIM_PATIENT), "arm": {"table": True}}


def _udp_rig(settings: Settings):
    from control.rig.udp import UdpRig

    host, _, port = settings.rig[len("udp://") :].rpartition(":")
    return UdpRig(host, int(port))


#: Timing limits on the simulated rig, s and ticks. A Python loop sharing two cores with
#: the web server, the 3D scene and other jobs misses 20 ms now and then (measured: p99.9
#: lateness 18-40 ms at a load average of 6, single ticks up to 0.25 s with a browser
#: rendering the scene), and the default rule would end the demo in seconds. The
#: simulated plant integrates a stall exactly and hurts nobody, so here the rule only
#: catches a hung loop; a real rig (``udp://``) keeps the supervisor's 20 ms / 50 ticks.
SIM_TIMING = {"max_lateness_s": 1.0, "overrun_burst": 2000}


# ----------------------------------------------------------------- console task options
def _out_and_back(points: list[list[float]], n: int) -> list[list[float]]:
    """``n`` targets: each point, then the centre, cycling through ``points``."""
    seq = [t for p in points for t in (p, [0.0, 0.0, 0.0])]
    return [list(map(float, seq[i % len(seq)])) for i in range(max(1, n))]


def game_targets(target_set: str, reach_range_m: float, n_targets: int) -> list[list[float]]:
    """Reaching-game targets from the console's target set, range and count.

    Offsets from the RBF grid centre, m, in the horizontal plane through it (where the
    runtime's default game plays), ``y`` scaled by 2/3 like the runtime's default set
    because the workspace is shallower front to back than it is wide.

    Parameters
    ----------
    target_set
        ``centre_out`` (eight directions), ``grid`` (the eight outer points of a 3 x 3
        grid) or ``random`` (seeded, inside the range); each target is followed by the
        centre.
    reach_range_m
        Distance from the centre to the farthest targets, m.
    n_targets
        Targets shown before the set repeats.
    """
    r = float(reach_range_m)
    if target_set == "centre_out":
        pts = [[r * math.cos(a), 2 / 3 * r * math.sin(a), 0.0]
               for a in (2 * math.pi * k / 8 for k in range(8))]
    elif target_set == "grid":
        pts = [[i * r, j * 2 / 3 * r, 0.0] for i in (-1, 0, 1) for j in (-1, 0, 1)
               if (i, j) != (0, 0)]
    elif target_set == "random":
        rng = np.random.default_rng(0)  # the same "random" set every session
        a = rng.uniform(0.0, 2 * math.pi, 8)
        rho = r * np.sqrt(rng.uniform(0.1, 1.0, 8))
        pts = [[float(d * math.cos(t)), float(2 / 3 * d * math.sin(t)), 0.0]
               for d, t in zip(rho, a, strict=True)]
    else:
        raise ValueError(f"target_set must be centre_out, grid or random, not {target_set!r}")
    return _out_and_back(pts, n_targets)


def console_gains(options: dict[str, Any]) -> dict[str, Any]:
    """Controller gain changes from the console's assistance and forgetting options.

    ``assistance: {kp_scale, kd_scale}`` multiply the default K_P and K_D on x, y, z;
    ``forgetting`` is a rate in 1/s, the inverse of the forgetting time constant of
    Wolbrecht et al. (2008) (0 turns forgetting off).
    """
    from control.params.gains import ControllerGains

    base = ControllerGains()
    changes: dict[str, Any] = {}
    assist = options.get("assistance") or {}
    for key, field in (("kp_scale", "K_P"), ("kd_scale", "K_D")):
        if assist.get(key) is not None:
            scale = float(assist[key])
            if not 0.0 < scale <= 5.0:
                raise ValueError(f"assistance {key} must be within (0, 5], not {scale}")
            vec = list(getattr(base, field))
            changes[field] = tuple(v * scale for v in vec[:3]) + tuple(vec[3:])
    if options.get("forgetting") is not None:
        rate = float(options["forgetting"])
        if rate < 0.0:
            raise ValueError(f"forgetting must be >= 0 1/s, not {rate}")
        changes["tau_f_s"] = 1.0 / rate if rate > 0.0 else 0.0
    return changes


#: Console options that are controller gains, not task options (see console_gains).
_NOT_APPLIED = ("assistance", "forgetting")


def console_task(spec: TaskSpec) -> TaskSpec:
    """The console's task options (docs/console.md) as the runtime's task takes them.

    The console plans a game by range, count, target set and time per target; the
    runtime's ``reach_game`` takes a target list and a timeout. The assistance scales and
    the forgetting rate are gains (:func:`console_gains`); ``duration_s`` of a
    trajectory task is logged and dropped (the runtime's trajectories run until stopped).
    """
    o = dict(spec.options)
    for k in _NOT_APPLIED:
        o.pop(k, None)
    dropped: list[str] = []
    if spec.kind == "reach_game":
        if "targets" not in o and {"reach_range_m", "n_targets", "target_set"} & set(o):
            o["targets"] = game_targets(
                str(o.pop("target_set", "centre_out")),
                float(o.pop("reach_range_m", 0.15)),
                int(o.pop("n_targets", 16)),
            )
        for k in ("reach_range_m", "n_targets", "target_set"):
            o.pop(k, None)
        if "target_time_s" in o:
            o["timeout_s"] = float(o.pop("target_time_s"))
    elif spec.kind == "assist":
        if o.get("trajectory") == "min_jerk" and "reach_range_m" in o:
            r = float(o.pop("reach_range_m"))
            o.setdefault("from_m", -r)
            o.setdefault("to_m", r)
        for k in ("reach_range_m", "n_targets", "target_time_s", "target_set", "duration_s"):
            if o.pop(k, None) is not None:
                dropped.append(k)
    if dropped:
        log.warning("task %s: options %s are not applied by the runtime", spec.kind, dropped)
    return TaskSpec(spec.kind, o)


class ConsoleRuntime:
    """The runtime as the service sees it: console task options translated on start.

    Everything else is the wrapped :class:`control.runtime.loop.Runtime` itself.
    """

    def __init__(self, runtime: Runtime) -> None:
        self._runtime = runtime

    def start_task(self, task: TaskSpec) -> None:
        """Start ``task``: its gains first (:func:`console_gains`), then the task itself.

        Both go through the loop's mailbox in that order, so the task's first tick
        already runs on its gains.
        """
        gains = console_gains(dict(task.options))
        if gains:
            self._runtime.set_params(gains)
        self._runtime.start_task(console_task(task))

    def __getattr__(self, name: str) -> Any:
        return getattr(self._runtime, name)


def build_services(
    settings: Settings,
    *,
    with_scene: bool = True,
    seed: int = 0,
    clock: Clock | None = None,
    process: bool | None = None,
) -> Services:
    """Build the rig (simulated or UDP), the runtime, the app with its pages, the scene.

    The simulated patient on a simulated rig plays the reaching game: the runtime
    hands every target it shows to the patient model. Until a session names its
    patient (``Runtime.set_patient`` on ``POST /runtime/start``), the controller runs on
    the simulated patient's geometry and arm weight (default geometry on a UDP rig).

    On the wall clock the loop runs in a process of its own (``settings.loop_process``,
    :class:`control.runtime.process.ProcessRuntime`): beside the web server and the
    scene in one interpreter it would be late for a third of its ticks. With a given
    ``clock`` (tests on a simulated clock) it runs in this process.
    """
    from web.pages import mount_pages

    if process is None:
        process = clock is None and settings.loop_process
    rig = None
    if process:
        from control.runtime.process import ProcessRuntime

        spec: dict[str, Any] = {"rig": settings.rig, "seed": seed}
        if settings.rig == "sim":
            spec["rig_overrides"] = SIM_RIG
            spec["timing_limits"] = SIM_TIMING
        runtime: Any = ProcessRuntime(spec, start_timeout_s=600.0)
    else:
        clock = clock or WallClock()
        if settings.rig == "sim":
            runtime, rig = build_sim_runtime(seed, clock, "arm", SIM_RIG,
                                             limit_overrides=SIM_TIMING)
        else:
            rig = _udp_rig(settings)
            runtime = build_runtime(rig, clock)
    app = create_app(settings, ConsoleRuntime(runtime))
    mount_pages(app, viewer_port=settings.viewer_port)
    scene = None
    if with_scene:
        from web.scene import ArmScene

        scene = ArmScene(runtime, host=settings.host, port=settings.viewer_port)

        def on_patient(p: dict[str, Any]) -> None:
            scene.set_geometry(float(p["upper_arm_length_m"]), float(p["shoulder_offset_m"]))

        app.state.on_patient = on_patient
    return Services(settings, runtime, rig, app, scene)
