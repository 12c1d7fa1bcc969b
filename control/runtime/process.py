"""The controller loop in a process of its own, behind the same facade.

Measured on these machines (``pneuwrex bench --realtime``), a loop thread that shares
its interpreter with the web server and the 3D scene starts about a third of its ticks
more than 0.5 ms late: every request, JSON encoding and scene update holds the GIL the
loop needs. :class:`ProcessRuntime` runs the :class:`control.runtime.loop.Runtime` in a
child process that does nothing else, and gives the service the same facade:

- the telemetry ring lives in shared memory: the loop writes it, readers in the
  service copy from it without any call into the child; the block's name is unlinked
  as soon as the child has attached it, so nothing is left in ``/dev/shm`` however the
  processes end;
- snapshots (30 Hz) and events are pushed by the child through a pipe and kept here;
- commands and queries (start, stop, e-stop, parameters, learned state) go through a
  second pipe; the child applies commands at its next tick boundary, as in-process.
"""

from __future__ import annotations

import itertools
import multiprocessing as mp
import threading
import time
from multiprocessing import shared_memory
from typing import Any

import numpy as np

from control.runtime.api import Event, Snapshot
from control.runtime.telemetry import TelemetryRing

__all__ = ["ProcessRuntime"]

#: How often the child pushes a snapshot, s.
PUSH_PERIOD_S = 1.0 / 30.0
#: Facade calls that are forwarded as they are.
_FORWARDED = {"start_task", "stop_task", "estop", "reset", "rezero", "set_params",
              "set_patient", "import_learned", "export_learned"}


class ProcessRuntime:
    """A :class:`control.runtime.api.RuntimeFacade` whose loop runs in a child process.

    Parameters
    ----------
    spec
        How the child builds its rig and runtime (see :func:`_child_main`): ``rig``
        ("sim" or "udp://host:port"), ``seed``, ``rig_overrides`` (simulated rig),
        ``rate_hz``, ``controller`` options,
        ``telemetry_capacity``, ``timing_limits`` (overrides of the supervisor's
        ``max_lateness_s`` and ``overrun_burst``).
    start_timeout_s
        How long to wait for the child to come up (it compiles or loads numba code).
    """

    def __init__(self, spec: dict[str, Any], start_timeout_s: float = 120.0) -> None:
        self.spec = dict(spec)
        capacity = int(self.spec.setdefault("telemetry_capacity", 20_000))
        self._shm = shared_memory.SharedMemory(create=True, size=TelemetryRing.nbytes(capacity))
        self.ring = TelemetryRing(capacity, self._shm.buf)
        ctx = mp.get_context("spawn")
        self._rpc, child_rpc = ctx.Pipe(duplex=True)
        self._push, child_push = ctx.Pipe(duplex=False)
        self._proc = ctx.Process(
            target=_child_main,
            args=(self.spec, self._shm.name, child_rpc, child_push),
            name="pneuwrex-loop",
            daemon=True,
        )
        self._proc.start()
        child_rpc.close()
        child_push.close()
        self._lock = threading.Lock()
        self._ids = itertools.count(1)
        self._snapshot: Snapshot | None = None
        self._events: list[Event] = []
        self._closed = False
        self._unlinked = False
        try:
            first = self._push.recv() if self._push.poll(start_timeout_s) else None
        except EOFError:
            self._abandon()
            raise RuntimeError("the controller process exited while starting (exit code "
                               f"{self._proc.exitcode})") from None
        except BaseException:  # interrupted while waiting (SIGTERM, Ctrl+C): leave nothing
            self._abandon()
            raise
        if first is None:
            self._abandon()
            raise RuntimeError("the controller process did not start in time")
        # The child attaches the block before it reports anything, so the name has done
        # its job: unlinked now, no segment outlives the two processes however they end
        # (SIGKILL included); the mappings stay valid until both have closed them.
        self._unlink()
        kind, payload = first
        if kind == "error":
            self._abandon()
            raise RuntimeError(f"the controller process failed to start: {payload}")
        self._snapshot = payload
        self._receiver = threading.Thread(target=self._receive, name="loop-pushes",
                                          daemon=True)
        self._receiver.start()

    # ------------------------------------------------------------------ plumbing
    def _call(self, method: str, *args: Any) -> Any:
        if self._closed:
            raise RuntimeError("the controller process has been closed")
        with self._lock:  # one request at a time; answers come back in order
            self._rpc.send((next(self._ids), method, args))
            ok, value = self._rpc.recv()
        if not ok:
            raise value
        return value

    def _receive(self) -> None:
        while True:
            try:
                kind, payload = self._push.recv()
            except (EOFError, OSError):
                return
            if kind == "snapshot":
                self._snapshot = payload
            elif kind == "events":
                self._events.extend(payload)
                if len(self._events) > 20_000:
                    del self._events[: len(self._events) - 10_000]

    def __getattr__(self, name: str):
        if name in _FORWARDED:
            return lambda *args: self._call(name, *args)
        raise AttributeError(name)

    # ------------------------------------------------------------------ facade
    def snapshot(self) -> Snapshot:
        return self._snapshot

    def telemetry_since(self, t_s: float) -> dict[str, np.ndarray]:
        return self.ring.since(t_s)

    def events_since(self, seq: int) -> list[Event]:
        return [e for e in list(self._events) if e.seq > seq]

    def loop_stats(self):
        """The loop's timing, as of the newest snapshot."""
        return self._snapshot.loop

    def wait_for(self, predicate, timeout_s: float = 5.0) -> bool:
        """Poll until ``predicate()`` holds (tests and scripts)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if predicate():
                return True
            time.sleep(0.005)
        return predicate()

    def close(self, timeout_s: float = 5.0) -> None:
        """Stop the loop (the rig goes to its safe state) and end the child process."""
        if self._closed:
            return
        try:
            if self._proc.is_alive():
                self._call("close")
        except (EOFError, OSError, RuntimeError):
            pass
        self._closed = True
        self._proc.join(timeout_s)
        if self._proc.is_alive():
            self._proc.kill()
            self._proc.join(timeout_s)
        self._release_block()

    def _abandon(self) -> None:
        """End a child that never started serving (it cannot answer a close request)."""
        self._closed = True
        if self._proc.is_alive():
            self._proc.kill()
        self._proc.join(5.0)
        self._release_block()

    def _unlink(self) -> None:
        if not self._unlinked:
            self._unlinked = True
            self._shm.unlink()

    def _release_block(self) -> None:
        self.ring = TelemetryRing(2)  # drop the views on the block before closing it
        self._shm.close()
        self._unlink()

    def start(self) -> None:
        """The loop starts with the child process; kept for the facade's users."""


def _child_main(spec: dict[str, Any], shm_name: str, rpc, push) -> None:
    """The child: build rig and runtime, run the loop thread, serve requests."""
    import sys

    # Python work besides the loop is small here; a short switch interval lets the loop
    # thread take the GIL back quickly from the two helper threads.
    sys.setswitchinterval(0.0005)
    # The child shares the parent's resource tracker (spawn passes it on), so attaching
    # registers nothing new; the parent owns the block and unlinks its name once this
    # child has reported (ready or error), which it does only after attaching here.
    shm = shared_memory.SharedMemory(name=shm_name)
    try:
        from control.clock import WallClock
        from control.compose import build_runtime, build_sim_runtime

        capacity = int(spec["telemetry_capacity"])
        clock = WallClock()
        rig_spec = spec.get("rig", "sim")
        kw: dict[str, Any] = dict(rate_hz=float(spec.get("rate_hz", 1000.0)),
                                  telemetry_capacity=capacity)
        if spec.get("timing_limits"):  # e.g. lenient overrun limits for a loaded test box
            kw["limit_overrides"] = dict(spec["timing_limits"])
        if rig_spec == "sim":
            runtime, _rig = build_sim_runtime(seed=int(spec.get("seed", 0)), clock=clock,
                                              rig_overrides=spec.get("rig_overrides"),
                                              controller=spec.get("controller"), **kw)
        else:
            from control.rig.udp import UdpRig

            host, _, port = rig_spec[len("udp://") :].rpartition(":")
            runtime = build_runtime(UdpRig(host, int(port)), clock, spec.get("controller"),
                                    **kw)
        # The loop writes its telemetry straight into the shared block.
        runtime.ring = TelemetryRing(capacity, shm.buf)
        runtime.warm_up()
        runtime.start()
    except Exception as exc:  # report why, then leave
        push.send(("error", f"{type(exc).__name__}: {exc}"))
        shm.close()
        return
    push.send(("ready", runtime.snapshot()))
    stop = threading.Event()

    def pusher() -> None:
        seq = 0
        while not stop.is_set():
            time.sleep(PUSH_PERIOD_S)
            events = runtime.events_since(seq)
            try:
                if events:
                    seq = events[-1].seq
                    push.send(("events", events))
                push.send(("snapshot", runtime.snapshot()))
            except OSError:  # the parent has gone (BrokenPipeError): the loop closes
                return

    threading.Thread(target=pusher, name="pushes", daemon=True).start()
    try:
        while True:
            try:
                _req, method, args = rpc.recv()
            except (EOFError, OSError):
                break
            if method == "close":
                rpc.send((True, None))
                break
            try:
                rpc.send((True, getattr(runtime, method)(*args)))
            except Exception as exc:  # the caller re-raises it
                rpc.send((False, exc))
    finally:
        stop.set()
        runtime.close()
        runtime.ring = TelemetryRing(2)  # drop the views before closing the block
        shm.close()
