"""The runtime on the mock rig and the simulated clock: lifecycle, e-stop, trips, handoff."""

import numpy as np
import pytest

from control import controller as ctl
from control.clock import SimClock
from control.params import geometry as geo
from control.rig.base import MockRig, RigLostError
from control.runtime.api import Mode, TaskSpec
from control.runtime.loop import Runtime
from control.runtime.supervisor import Rule


def make_runtime(rig=None):
    rig = rig or MockRig()
    rig.pot_v = geo.POT_V0 + geo.POT_V_PER_RAD * np.asarray(geo.Q_WORK, float)
    rig.accel_v = np.array([1.5, 1.5, 1.5 + 9.80665 / geo.ACCEL_ALPHA_M_S2_PER_V, 1.5])
    params = ctl.ControllerParams.build("arm")
    # zeroing off: these are tests of the lifecycle; test_zeroing.py has its own
    return Runtime(rig, params, SimClock(), snapshot_every=1, zeroing=None), rig


def test_inactive_runtime_reads_and_sends_only_the_safe_state():
    rt, rig = make_runtime()
    rt.run_for(0.05)
    snap = rt.snapshot()
    assert snap.mode is Mode.INACTIVE and snap.tick == 50
    # the mock mirrors commands into pressures: 0 V everywhere (vented)
    assert np.allclose(rig._u, 0.0)
    assert np.allclose(snap.x_hat[:3], rt.state.x_hat[:3])


def test_hold_task_activates_and_commands_valves():
    rt, rig = make_runtime()
    rt.run_for(0.01)
    rt.start_task(TaskSpec("hold"))
    rt.run_for(0.05)
    assert rt.mode is Mode.ACTIVE
    assert rt.snapshot().task == "hold"
    assert not np.allclose(rig._u, 0.0)  # the force law is driving the valves
    kinds = [e.kind for e in rt.events_since(0)]
    assert "task_started" in kinds


def test_estop_vents_every_chamber_on_the_next_tick_and_needs_a_reset():
    rt, rig = make_runtime()
    rt.start_task(TaskSpec("hold"))
    rt.run_for(0.05)
    rt.estop("test")
    rt.tick()
    assert rt.mode is Mode.ESTOPPED
    assert np.allclose(rig._u, 0.0)
    rt.start_task(TaskSpec("hold"))  # refused while e-stopped
    rt.run_for(0.01)
    assert rt.mode is Mode.ESTOPPED
    assert any(e.kind == "refused" for e in rt.events_since(0))
    rt.reset()
    rt.tick()
    assert rt.mode is Mode.INACTIVE
    rt.start_task(TaskSpec("hold"))
    rt.tick()
    assert rt.mode is Mode.ACTIVE


def test_a_nan_sensor_trips_within_the_tick_and_is_logged():
    rt, rig = make_runtime()
    rt.start_task(TaskSpec("hold"))
    rt.run_for(0.02)
    rig.pot_v = rig.pot_v.copy()
    rig.pot_v[2] = np.nan
    rt.tick()
    assert rt.mode is Mode.FAULT
    assert np.allclose(rig._u, 0.0)
    trip = [e for e in rt.events_since(0) if e.kind == "trip"][-1]
    assert trip.data["rule"] == Rule.SENSOR_NAN.name.lower()
    assert trip.data["pot_v"][2] is None  # the tripping values are recorded


class LosingRig(MockRig):
    lose_after = 30

    def read(self):
        if self._seq >= self.lose_after:
            raise RigLostError("silent for 25 ms")
        return super().read()


def test_a_lost_rig_trips_to_fault():
    rt, _rig = make_runtime(LosingRig())
    rt.start_task(TaskSpec("hold"))
    rt.run_for(0.05)
    assert rt.mode is Mode.FAULT
    assert rt.last_trip.rule is Rule.RIG_LOST


def test_telemetry_rows_and_learned_state_round_trip():
    rt, _ = make_runtime()
    rt.start_task(TaskSpec("hold"))
    rt.run_for(0.1)
    cols = rt.telemetry_since(0.05)
    assert cols["t_s"].shape[0] == pytest.approx(50, abs=1)
    assert cols["x_hat"].shape[1] == 4 and np.all(np.diff(cols["t_s"]) > 0)
    learned = rt.export_learned()
    learned["a_hat"] = list(np.linspace(-5, 5, ctl.N_A))
    rt.import_learned(learned)
    rt.tick()
    assert np.allclose(rt.export_learned()["a_hat"][:3], learned["a_hat"][:3], atol=0.1)
    with pytest.raises(ValueError, match="version"):
        rt.import_learned({**learned, "version": 99})


def test_bad_parameter_changes_are_refused_in_the_callers_thread():
    rt, _ = make_runtime()
    with pytest.raises(ValueError):
        rt.set_params({"no_such_gain": 1.0})
    with pytest.raises(ValueError):
        rt.set_params({"estimator": "median"})


def test_unknown_task_options_are_refused_by_name():
    rt, _ = make_runtime()
    rt.start_task(TaskSpec("position_sine", {"amplitude_m": 0.02, "speed": 3}))
    rt.tick()
    refused = [e for e in rt.events_since(0) if e.kind == "refused"]
    assert refused and "speed" in refused[0].data["reason"]
    assert rt.mode is Mode.INACTIVE
