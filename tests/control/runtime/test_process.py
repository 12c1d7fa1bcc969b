"""The loop in its own process: the same facade, telemetry through shared memory."""

import time
from pathlib import Path

import numpy as np
import pytest

from control.runtime.api import Mode, TaskSpec
from control.runtime.process import ProcessRuntime


def wait_for(predicate, timeout_s=30.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.01)
    return predicate()


@pytest.mark.slow
def test_process_runtime_serves_the_facade():
    # Timing is not what this test is about: on a loaded test machine a tick can start
    # tens of milliseconds late, which would trip the overrun rule.
    lenient = {"max_lateness_s": 5.0, "overrun_burst": 10**9}
    # On the wall clock the arm may settle while the child warms up: the table catches it.
    rt = ProcessRuntime({"rig": "sim", "seed": 2, "timing_limits": lenient,
                         "rig_overrides": {"arm": {"table": True}}}, start_timeout_s=300)
    try:
        # both processes have the block mapped; its name is no longer needed
        assert not Path("/dev/shm", rt._shm.name.lstrip("/")).exists()
        # vented at start-up, the arm drops onto the table: start once it is at rest
        assert wait_for(lambda: rt.snapshot().tick > 500
                        and np.linalg.norm(rt.snapshot().xd_hat[:3]) < 0.01)
        rt.start_task(TaskSpec("hold"))
        t0 = rt.snapshot().tick
        assert wait_for(lambda: rt.snapshot().mode is Mode.ACTIVE and rt.snapshot().tick > t0 + 300)
        # telemetry comes from shared memory, rows in time order
        cols = rt.telemetry_since(0.0)
        assert cols["t_s"].size > 200 and np.all(np.diff(cols["t_s"]) > 0)
        assert cols["u_spool_v"].shape[1] == 8
        assert any(e.kind == "task_started" for e in rt.events_since(0))
        # errors raised in the child reach the caller
        with pytest.raises(ValueError):
            rt.set_params({"no_such_gain": 1.0})
        learned = rt.export_learned()
        assert learned["version"] == 1 and len(learned["a_hat"]) == 360
        # e-stop reaches the loop and vents every valve
        rt.estop("test")
        assert wait_for(lambda: rt.snapshot().mode is Mode.ESTOPPED, 2.0)
        assert wait_for(lambda: np.allclose(rt.telemetry_since(0.0)["u_spool_v"][-1], 0.0), 2.0)
        assert any(e.kind == "estop" for e in rt.events_since(0)) or wait_for(
            lambda: any(e.kind == "estop" for e in rt.events_since(0)), 2.0
        )
    finally:
        rt.close()
    assert not rt._proc.is_alive()
