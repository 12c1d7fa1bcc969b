"""Zeroing the chamber pressure transducers against atmosphere while the rig is vented."""

from dataclasses import dataclass, field

import numpy as np
import pytest

from control import controller as ctl
from control.clock import SimClock
from control.compose import build_sim_runtime, zero_transducers
from control.params import geometry as geo
from control.params.physical import P_ATM_PA
from control.rig.base import MockRig, Reading
from control.runtime.api import Mode, TaskSpec
from control.runtime.loop import Runtime
from control.runtime.supervisor import Rule
from control.runtime.zeroing import ZeroingSettings, ZeroState

#: Short timings for the mock rig (noise-free, so one short window is steady).
FAST = ZeroingSettings(vent_s=0.05, window_s=0.04, timeout_s=0.5)


@dataclass
class OffsetRig(MockRig):
    """The mock rig with fixed transducer offsets and an optional drift, Pa and Pa/s."""

    offset_pa: np.ndarray = field(default_factory=lambda: np.zeros(8))
    drift_pa_s: np.ndarray = field(default_factory=lambda: np.zeros(8))

    def read(self) -> Reading:
        r = super().read()
        p = r.p_chamber_pa + self.offset_pa + self.drift_pa_s * r.t_s
        return Reading(r.seq, r.t_s, r.pot_v, r.accel_v, p, r.p_supply_pa)


@dataclass
class MovingArmRig(OffsetRig):
    """The offset mock rig whose potentiometers ramp, V/s, until ``still_from_s``.

    The mock's chamber pressures stay at atmosphere while the arm moves (it pumps
    nothing): only the potentiometers can tell that the arm is moving.
    """

    pot_rate_v_s: np.ndarray = field(default_factory=lambda: np.zeros(4))
    still_from_s: float = 0.0

    def read(self) -> Reading:
        r = super().read()
        pot = r.pot_v + self.pot_rate_v_s * min(r.t_s, self.still_from_s)
        return Reading(r.seq, r.t_s, pot, r.accel_v, r.p_chamber_pa, r.p_supply_pa)


def mock_runtime(rig: MockRig | None = None, zeroing: ZeroingSettings | None = FAST):
    rig = rig or OffsetRig()
    rig.pot_v = geo.POT_V0 + geo.POT_V_PER_RAD * np.asarray(geo.Q_WORK, float)
    rig.accel_v = np.array([1.5, 1.5, 1.5 + 9.80665 / geo.ACCEL_ALPHA_M_S2_PER_V, 1.5])
    params = ctl.ControllerParams.build("arm")
    # the mock's potentiometers never change: keep the stuck rule out of these runs
    return Runtime(rig, params, SimClock(), snapshot_every=1, zeroing=zeroing,
                   limit_overrides={"stuck_ticks": 10**6}), rig


def kinds(rt: Runtime) -> list[str]:
    return [e.kind for e in rt.events_since(0)]


def test_the_zero_is_the_controllers_atmosphere():
    params = ctl.ControllerParams.build("arm")
    assert params.p_atm_pa == P_ATM_PA


def test_a_vented_mock_rig_zeroes_its_offsets_and_every_reading_is_corrected():
    offsets = np.array([1500.0, -800.0, 0.0, 4000.0, -2500.0, 300.0, 7000.0, -6500.0])
    rt, rig = mock_runtime(OffsetRig(offset_pa=offsets))
    rt.run_for(0.02)
    assert rt.snapshot().zeroing == "venting"
    assert np.allclose(rt.snapshot().p_chamber_pa, P_ATM_PA + offsets)  # not yet corrected
    rt.run_for(0.1)
    snap = rt.snapshot()
    assert snap.zeroing == "done" and rt.zeroing.state is ZeroState.DONE
    assert np.allclose(snap.p_offset_pa, offsets, atol=1e-6)
    assert np.allclose(snap.p_chamber_pa, P_ATM_PA, atol=1e-6)  # a vented chamber: p_atm
    zeroed = [e for e in rt.events_since(0) if e.kind == "zeroed"]
    assert len(zeroed) == 1 and np.allclose(zeroed[0].data["offset_pa"], offsets)
    # with the supply on, the supply transducer is not zeroed
    assert not rt.zeroing.supply_shut and rt.zeroing.supply_offset_pa == 0.0
    assert rt._last_reading.p_supply_pa == rig.read().p_supply_pa
    # the controller and the telemetry see the corrected pressures with the valves driven
    rt.start_task(TaskSpec("hold"))
    rt.run_for(0.05)
    assert rt.mode is Mode.ACTIVE
    u = rig._u.copy()
    rt.tick()
    tel = rt.telemetry_since(-np.inf)
    assert np.allclose(tel["p_chamber_pa"][-1], P_ATM_PA + u * 1e4, atol=1e-6)


def test_a_task_started_before_zeroing_waits_for_it_then_starts():
    rt, rig = mock_runtime(OffsetRig(offset_pa=np.full(8, 2000.0)))
    rt.tick()
    rt.start_task(TaskSpec("hold"))
    rt.tick()
    snap = rt.snapshot()
    assert rt.mode is Mode.INACTIVE and snap.task is None and snap.task_pending == "hold"
    assert np.allclose(rig._u, 0.0)  # still vented while it waits
    waiting = [e for e in rt.events_since(0) if e.kind == "task_waiting"]
    assert waiting and "zeroing" in waiting[0].data["reason"]
    rt.run_for(0.15)
    assert rt.mode is Mode.ACTIVE and rt.snapshot().task == "hold"
    ks = kinds(rt)
    assert ks.index("task_waiting") < ks.index("zeroed") < ks.index("task_started")
    assert rt.snapshot().task_pending is None


def test_stop_or_estop_cancels_a_waiting_task():
    rt, _ = mock_runtime()
    rt.tick()
    rt.start_task(TaskSpec("hold"))
    rt.tick()
    rt.stop_task()
    rt.run_for(0.2)
    assert rt.mode is Mode.INACTIVE and "task_started" not in kinds(rt)
    stopped = [e for e in rt.events_since(0) if e.kind == "task_stopped"]
    assert stopped and stopped[0].data["started"] is False
    rt2, _ = mock_runtime()
    rt2.start_task(TaskSpec("hold"))
    rt2.tick()
    rt2.estop("test")
    rt2.run_for(0.2)
    assert rt2.mode is Mode.ESTOPPED and "task_started" not in kinds(rt2)


def test_an_implausible_offset_trips_naming_the_channel_and_is_not_applied():
    offsets = np.zeros(8)
    offsets[3] = 30e3  # beyond the 20 kPa bound
    rt, _ = mock_runtime(OffsetRig(offset_pa=offsets))
    rt.start_task(TaskSpec("hold"))
    rt.run_for(0.2)
    assert rt.mode is Mode.FAULT and rt.last_trip.rule is Rule.PRESSURE_ZERO
    assert "chamber 3" in rt.last_trip.message and "+30.0 kPa" in rt.last_trip.message
    assert rt.snapshot().supervisor == rt.last_trip.message
    assert rt.zeroing.state is ZeroState.FAILED
    assert np.allclose(rt.snapshot().p_offset_pa, 0.0)  # nothing applied
    assert "task_started" not in kinds(rt)  # the waiting task was cancelled by the fault
    trip = [e for e in rt.events_since(0) if e.kind == "trip"][-1]
    assert trip.data["rule"] == "pressure_zero" and trip.data["channel"] == 3
    # a reset zeroes again; the transducer is still wrong, so it trips again
    rt.reset()
    rt.tick()
    assert rt.mode is Mode.INACTIVE and rt.zeroing.in_progress
    rt.run_for(0.2)
    assert rt.mode is Mode.FAULT and rt.last_trip.rule is Rule.PRESSURE_ZERO


def test_an_offset_inside_the_bound_is_applied():
    offsets = np.zeros(8)
    offsets[5] = -19e3
    rt, _ = mock_runtime(OffsetRig(offset_pa=offsets))
    rt.run_for(0.2)
    assert rt.mode is Mode.INACTIVE and rt.zeroing.done
    assert rt.snapshot().p_offset_pa[5] == pytest.approx(-19e3)


def test_a_chamber_that_never_settles_trips_after_the_timeout():
    drift = np.zeros(8)
    drift[6] = 50e3  # still changing by 50 kPa/s: not vented
    rt, _ = mock_runtime(OffsetRig(drift_pa_s=drift))
    rt.run_for(0.45)
    assert rt.mode is Mode.INACTIVE and rt.zeroing.windows_rejected > 0
    rt.run_for(0.1)
    assert rt.mode is Mode.FAULT and rt.last_trip.rule is Rule.PRESSURE_ZERO
    assert "chamber 6" in rt.last_trip.message and "not steady" in rt.last_trip.message


def test_rezero_when_inactive_and_refused_while_a_task_runs():
    rig = OffsetRig(offset_pa=np.full(8, 1000.0))
    rt, _ = mock_runtime(rig)
    rt.run_for(0.15)
    rt.start_task(TaskSpec("hold"))
    rt.tick()
    rt.rezero()
    rt.tick()
    assert rt.mode is Mode.ACTIVE
    assert any(e.kind == "refused" and e.data["command"] == "rezero" for e in rt.events_since(0))
    rt.stop_task()
    rt.tick()
    rig.offset_pa = np.full(8, -3000.0)  # the transducers drifted
    rt.rezero()
    rt.tick()
    assert rt.snapshot().zeroing == "venting"
    rt.run_for(0.2)
    assert rt.zeroing.done and np.allclose(rt.zeroing.offset_pa, -3000.0)


def test_zeroing_off_passes_readings_unchanged_and_starts_at_once():
    rt, _ = mock_runtime(OffsetRig(offset_pa=np.full(8, 1000.0)), zeroing=None)
    rt.tick()
    assert np.allclose(rt._last_reading.p_chamber_pa, P_ATM_PA + 1000.0)
    rt.start_task(TaskSpec("hold"))
    rt.tick()
    assert rt.mode is Mode.ACTIVE and rt.snapshot().zeroing == "off"


def _time_to_zero(rt: Runtime, limit_s: float) -> float:
    """Tick until the zeroing is done (or failed); the runtime's time then, s."""
    for _ in range(round(limit_s / rt.period_s)):
        if not rt.zeroing.in_progress:
            break
        rt.tick()
    return rt.clock.now()


#: The runtime's default zeroing (0.5 s vented, 0.2 s window, 0.05 V on the pots).
DEFAULT = ZeroingSettings()


def test_a_moving_arm_keeps_the_zeroing_from_finishing_until_it_stops():
    # Joint 1 turning at 0.5 rad/s: 0.095 V between the window's half means, > 0.05 V.
    rate = np.array([0.0, 0.5 * geo.POT_V_PER_RAD, 0.0, 0.0])
    offsets = np.array([1500.0, -800.0, 0.0, 4000.0, -2500.0, 300.0, 7000.0, -6500.0])
    rig = MovingArmRig(offset_pa=offsets, pot_rate_v_s=rate, still_from_s=1.5)
    rt, _ = mock_runtime(rig, zeroing=DEFAULT)
    rt.start_task(TaskSpec("hold"))
    rt.run_for(1.45)
    assert rt.zeroing.state is ZeroState.AVERAGING and not rt.zeroing.done
    assert rt.zeroing.windows_rejected == 4  # every window since venting ended at 0.5 s
    assert rt.mode is Mode.INACTIVE and rt.snapshot().task_pending == "hold"
    t_done = _time_to_zero(rt, 1.0)
    assert rt.zeroing.state is ZeroState.DONE
    # the first window that starts after the arm has stopped is steady
    assert 1.5 < t_done <= 1.5 + 2 * DEFAULT.window_s + 0.002
    assert np.allclose(rt.zeroing.offset_pa, offsets, atol=1e-6)
    rt.tick()
    assert rt.mode is Mode.ACTIVE and rt.snapshot().task == "hold"


def test_a_still_arm_zeroes_after_the_first_window_as_before():
    rig = MovingArmRig(offset_pa=np.full(8, 2000.0))
    rt, _ = mock_runtime(rig, zeroing=DEFAULT)
    t_done = _time_to_zero(rt, 2.0)
    assert rt.zeroing.state is ZeroState.DONE and rt.zeroing.windows_rejected == 0
    assert t_done == pytest.approx(DEFAULT.vent_s + DEFAULT.window_s, abs=0.002)
    assert np.allclose(rt.zeroing.offset_pa, 2000.0, atol=1e-6)


def test_a_slowly_creeping_arm_is_steady_enough():
    # 0.1 rad/s is 0.019 V between the half means: under 0.05 V, the window is taken
    rate = np.array([0.1 * geo.POT_V_PER_RAD, 0.0, 0.0, 0.0])
    rt, _ = mock_runtime(MovingArmRig(pot_rate_v_s=rate, still_from_s=10.0), zeroing=DEFAULT)
    t_done = _time_to_zero(rt, 2.0)
    assert rt.zeroing.state is ZeroState.DONE and rt.zeroing.windows_rejected == 0
    assert t_done == pytest.approx(DEFAULT.vent_s + DEFAULT.window_s, abs=0.002)


def test_an_arm_that_never_stops_trips_naming_the_joint():
    # FAST's 0.04 s window: 4 V/s is 0.08 V between the half means
    rate = np.array([0.0, 0.0, -4.0, 0.0])
    rt, _ = mock_runtime(MovingArmRig(pot_rate_v_s=rate, still_from_s=10.0))
    rt.run_for(0.6)
    assert rt.mode is Mode.FAULT and rt.last_trip.rule is Rule.PRESSURE_ZERO
    assert "joint 2 potentiometer" in rt.last_trip.message
    assert "not steady" in rt.last_trip.message
    trip = [e for e in rt.events_since(0) if e.kind == "trip"][-1]
    assert trip.data["joint"] == 2 and "channel" not in trip.data


def test_an_oscillating_patient_keeps_the_simulated_arm_from_zeroing():
    def zero(effort: str, settings: ZeroingSettings) -> Runtime:
        rt, _ = build_sim_runtime(seed=5, zeroing=settings, rig_overrides={
            "patient": {"attached": True, "effort": effort}})
        _time_to_zero(rt, 4.0)
        return rt

    settings = ZeroingSettings(timeout_s=3.0)
    rt = zero("oscillate", settings)
    assert rt.zeroing.state is ZeroState.FAILED and rt.zeroing.windows_rejected > 10
    assert rt.last_trip.rule is Rule.PRESSURE_ZERO
    # the pressures alone took a window of the moving arm as steady
    rt = zero("oscillate", ZeroingSettings(timeout_s=3.0, steady_pot_v=1e9))
    assert rt.zeroing.state is ZeroState.DONE
    # the same arm with the patient relaxed comes to rest and zeroes
    rt = zero("relaxed", settings)
    assert rt.zeroing.state is ZeroState.DONE


#: The runtime leaves the supply alone (a real rig's, or an operator's choice).
HANDS_OFF = ZeroingSettings(shut_supply=False)


def _zeroed_bench(overrides: dict, supply: str = "auto") -> tuple[Runtime, object]:
    """The bench zeroed with its supply shut by the runtime (``auto``), left on (``on``) or
    shut by hand before the runtime starts (``shut``)."""
    zeroing = ZeroingSettings() if supply == "auto" else HANDS_OFF
    rt, rig = build_sim_runtime(seed=3, kind="cylinder", rig_overrides=overrides,
                                zeroing=zeroing)
    rig.set_supply(supply != "shut")
    rt.run_for(0.0)
    for _ in range(3000):
        if rt.zeroing.done:
            break
        rt.tick()
    assert rt.zeroing.state is ZeroState.DONE and rt.mode is Mode.INACTIVE
    return rt, rig


def test_zeroing_removes_the_simulated_offsets_on_a_leak_free_bench():
    # Without valve leakage a vented chamber sits at atmosphere: the zero is the offset.
    # 700 Pa rms noise averaged over 200 samples: a 50 Pa standard error.
    rt, rig = _zeroed_bench({"rig": {"leak_scale": 0.0}})
    truth = rig._p_sensors.offset_pa[:2]
    assert np.max(np.abs(truth)) > 300.0  # there is something to remove
    assert np.allclose(rt.zeroing.offset_pa, truth, atol=200.0)
    # corrected readings average to the true pressures
    p_err = []
    for _ in range(200):
        rt.tick()
        p_err.append(rt._last_reading.p_chamber_pa - rig.true_state()["pressures_pa"])
    assert np.all(np.abs(np.mean(p_err, axis=0)) < 200.0)


def test_with_leakage_the_vented_excess_is_read_as_offset():
    # With the supply on, each valve's supply-side leakage holds a vented chamber above
    # atmosphere: zeroing takes that excess for offset (documented, not removable here).
    rt, rig = _zeroed_bench({}, supply="on")
    excess = rig.true_state()["pressures_pa"] - P_ATM_PA
    assert np.all(excess > 0.0) and np.max(excess) > 1000.0
    assert np.allclose(rt.zeroing.offset_pa, rig._p_sensors.offset_pa[:2] + excess, atol=200.0)


def test_the_arm_zeroes_too_and_a_hold_task_waits_for_it():
    rt, rig = build_sim_runtime(seed=5)
    rt.start_task(TaskSpec("zero_force"))
    rt.run_for(0.3)
    assert rt.mode is Mode.INACTIVE and rt.snapshot().task_pending == "zero_force"
    rt.run_for(2.0)
    assert rt.zeroing.done and rt.mode is Mode.ACTIVE
    # what is left over is the vented excess that valve leakage holds (a few kPa, > 0)
    residual = rt.zeroing.offset_pa - rig._p_sensors.offset_pa[:8]
    assert np.all(residual > -500.0) and np.all(residual < 6000.0)


def test_the_simulated_patient_rests_while_the_arm_is_zeroed():
    """An arm moved while its chambers vent pumps them; the helper has the patient rest,
    so the zero matches the one taken with a relaxed patient, and hands the effort back."""
    zeros, hands = {}, {}
    for effort in ("relaxed", "oscillate"):
        rt, rig = build_sim_runtime(seed=5, rig_overrides={
            "patient": {"attached": True, "effort": effort}})
        out = zero_transducers(rt, rig)
        assert out["zeroing"] == "done"
        assert rig.patient.effort == effort
        zeros[effort] = np.array(out["p_offset_pa"])
        hands[effort] = rig.true_state()["x"][:3]
    # the oscillating patient would have moved the hand by centimetres (5 cm, 1 Hz)
    assert np.linalg.norm(hands["oscillate"] - hands["relaxed"]) < 1e-3
    assert np.abs(zeros["oscillate"] - zeros["relaxed"]).max() < 300.0


def test_with_the_supply_shut_the_zero_is_exact_despite_leakage():
    # Shut, no valve leakage holds a chamber above atmosphere: the zero is the offset,
    # and the vented supply transducer is zeroed too.
    rt, rig = _zeroed_bench({}, supply="shut")
    truth = rig._p_sensors.offset_pa
    assert rt.zeroing.supply_shut
    assert np.allclose(rt.zeroing.offset_pa, truth[:2], atol=200.0)
    assert abs(rt.zeroing.supply_offset_pa - truth[2]) < 200.0
    zeroed = [e for e in rt.events_since(0) if e.kind == "zeroed"][-1]
    assert zeroed.data["supply_shut"] is True
    # no task while the supply is shut: refused at once, naming the supply
    with pytest.raises(ValueError, match="open the supply"):
        rt.start_task(TaskSpec("hold"))
    rt.run_for(0.01)
    assert rt.mode is Mode.INACTIVE
    # opened again, the readings are corrected with both offsets and a task starts
    rig.set_supply(True)
    rt.run_for(0.5)
    sup = [rt._last_reading.p_supply_pa for _ in range(200) if rt.tick() is None]
    assert abs(np.mean(sup) - rig.p_supply_pa) < 200.0
    rt.start_task(TaskSpec("hold"))
    rt.run_for(0.01)
    assert rt.mode is Mode.ACTIVE


def test_a_zero_with_the_supply_on_keeps_the_last_supply_offset():
    rt, rig = _zeroed_bench({}, supply="shut")
    sup_offset = rt.zeroing.supply_offset_pa
    rig.set_supply(True)
    rt.rezero()
    for _ in range(3000):
        rt.tick()
        if rt.zeroing.done:
            break
    assert rt.zeroing.state is ZeroState.DONE and not rt.zeroing.supply_shut
    assert rt.zeroing.supply_offset_pa == sup_offset
    # and the chambers' zero now holds the leak-held excess again
    excess = rig.true_state()["pressures_pa"] - P_ATM_PA
    assert np.max(excess) > 1000.0
    assert np.allclose(rt.zeroing.offset_pa, rig._p_sensors.offset_pa[:2] + excess, atol=200.0)


def test_the_runtime_shuts_a_simulated_supply_to_zero_and_opens_it_again():
    rt, rig = build_sim_runtime(seed=5, rig_overrides={"rig": {"leak_scale": 3.0}})
    rt.start_task(TaskSpec("zero_force"))  # asked for at once: waits
    supply = []
    for _ in range(3000):
        rt.tick()
        supply.append(rig.supply_on)
        if rt.mode is Mode.ACTIVE:
            break
    assert rt.mode is Mode.ACTIVE and rig.supply_on and not all(supply)
    assert rt.zeroing.supply_shut
    residual = rt.zeroing.offset_pa - rig._p_sensors.offset_pa[:8]
    assert np.max(np.abs(residual)) < 200.0
    # zero_transducers returns once the supply reads open again, so a task may start
    rt, rig = build_sim_runtime(seed=5, rig_overrides={"rig": {"leak_scale": 3.0}})
    out = zero_transducers(rt, rig)
    assert out["zeroing"] == "done" and out["supply_shut"] and rt.ready_for_task
    rt.start_task(TaskSpec("zero_force"))
    rt.tick()
    assert rt.mode is Mode.ACTIVE
    # with the supply left on, three times the leakage holds the vented chambers so far
    # above atmosphere that the zero is refused, and the message says what to do
    rt, rig = build_sim_runtime(seed=5, rig_overrides={"rig": {"leak_scale": 3.0}},
                                zeroing=HANDS_OFF)
    out = zero_transducers(rt, rig)
    assert out["zeroing"] == "failed" and rt.last_trip.rule is Rule.PRESSURE_ZERO
    assert "shut the supply" in rt.last_trip.message


def test_a_task_waiting_for_a_zero_taken_with_the_supply_shut_is_refused():
    rt, rig = build_sim_runtime(seed=3, kind="cylinder", zeroing=HANDS_OFF)
    rig.set_supply(False)  # by hand: the runtime does not open it
    rt.start_task(TaskSpec("hold"))  # asked for before the first reading: waits
    rt.run_for(2.0)
    assert rt.zeroing.done and rt.zeroing.supply_shut and rt.mode is Mode.INACTIVE
    refused = [e for e in rt.events_since(0) if e.kind == "refused"]
    assert refused and "open the supply" in refused[-1].data["reason"]


@pytest.mark.parametrize("bad", [{"window_s": 0.0}, {"steady_pa": -1.0},
                                 {"timeout_s": float("nan")}, {"shut_supply": "yes"}])
def test_bad_zeroing_settings_are_refused_naming_the_field(bad):
    with pytest.raises(ValueError, match=next(iter(bad))):
        ZeroingSettings(**bad)


def test_a_task_waits_until_the_reopened_supply_reads_open():
    """A real supply line refills in a while: the runtime must wait for the transducer,
    not for its own command. Here the bench's supply reads shut for 0.3 s after the
    runtime opens it; the waiting task starts only once it reads open."""
    rt, rig = build_sim_runtime(seed=3, kind="cylinder")
    set_supply = rig.set_supply
    opened_at: list[float] = []

    def slow_set_supply(on: bool) -> None:
        if on:
            opened_at.append(rig.clock.now())
        else:
            set_supply(False)

    rig.set_supply = slow_set_supply
    rt.start_task(TaskSpec("hold"))
    started_at = None
    for _ in range(3000):
        if opened_at and rig.clock.now() >= opened_at[0] + 0.3 and not rig.supply_on:
            set_supply(True)  # the line has refilled
        rt.tick()
        if rt.mode is Mode.ACTIVE:
            started_at = rig.clock.now()
            break
    assert rt.zeroing.supply_shut and opened_at and started_at is not None
    assert started_at >= opened_at[0] + 0.3
    assert not [e for e in rt.events_since(0) if e.kind == "refused"]
