"""The composition root: the one place that builds rig, runtime, service and 3D scene.

``pneuwrex serve`` and the end-to-end tests call :func:`build_services`; nothing else
constructs these pieces or wires them together.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any

from fastapi import FastAPI

from control.clock import Clock, WallClock
from control.compose import build_runtime, build_sim_rig
from control.runtime.loop import Runtime
from server.config import Settings
from server.main import create_app

__all__ = ["Services", "build_services"]

log = logging.getLogger("pneuwrex.compose")


@dataclass
class Services:
    """Everything ``pneuwrex serve`` runs, with one start and one stop."""

    settings: Settings
    runtime: Runtime
    rig: Any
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


def _build_rig(settings: Settings, clock: Clock, seed: int):
    if settings.rig == "sim":
        return build_sim_rig(clock, "arm", None, seed)
    from control.rig.udp import UdpRig

    host, _, port = settings.rig[len("udp://") :].rpartition(":")
    return UdpRig(host, int(port))


def build_services(
    settings: Settings, *, with_scene: bool = True, seed: int = 0, clock: Clock | None = None
) -> Services:
    """Build the rig (simulated or UDP), the runtime, the app with its pages, the scene.

    The simulated patient on a simulated rig plays the reaching game: the runtime
    hands every target it shows to the patient model.
    """
    from web.pages import mount_pages

    clock = clock or WallClock()
    rig = _build_rig(settings, clock, seed)
    on_target = None
    if settings.rig == "sim":
        on_target = rig.patient.set_intent_target_callback()
    runtime = build_runtime(rig, clock, on_target=on_target)
    app = create_app(settings, runtime)
    mount_pages(app, viewer_port=settings.viewer_port)
    scene = None
    if with_scene:
        from web.scene import ArmScene

        scene = ArmScene(runtime, host=settings.host, port=settings.viewer_port)
    return Services(settings, runtime, rig, app, scene)
