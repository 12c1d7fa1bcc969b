"""What the API and the recorder share about the live session (thread-safe)."""

from __future__ import annotations

import threading

__all__ = ["LiveState"]


class LiveState:
    """The id of the session the runtime is running, or None."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._session_id: int | None = None

    @property
    def session_id(self) -> int | None:
        """The running session's id, or None."""
        with self._lock:
            return self._session_id

    @session_id.setter
    def session_id(self, value: int | None) -> None:
        with self._lock:
            self._session_id = value
