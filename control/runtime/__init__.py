"""The controller thread and the small facade the rest of the system talks to."""

from control.runtime.api import (
    Event,
    LoopStats,
    Mode,
    RuntimeFacade,
    Snapshot,
    TaskSpec,
)

__all__ = ["Event", "LoopStats", "Mode", "RuntimeFacade", "Snapshot", "TaskSpec"]
