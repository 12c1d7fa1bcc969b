"""The runtime's safety and handoff claims, shown on the simulated arm (runtime issue).

Everything runs on :class:`control.clock.SimClock`: the plant, the controller and the
supervisor advance tick by tick in this thread (the reader test adds one thread that
only reads). Each test prints the figures it measures; ``pytest -s`` shows them and
``docs/runtime.md`` quotes them.
Zeroing of the pressure transducers is off here (``zeroing=None``): these runs start a
task at once from the start pose, as before; ``test_zeroing.py`` tests the zeroing.
"""

from __future__ import annotations

import dataclasses
import json
import sys
import threading

import numpy as np
import pytest

from control import controller as ctl
from control.clock import SimClock
from control.compose import build_runtime, build_sim_rig, build_sim_runtime
from control.laws.kinematics import arm_kinematics, task_forces
from control.params.physical import P_ATM_PA
from control.runtime.api import Mode, TaskSpec
from control.runtime.loop import Runtime
from control.runtime.supervisor import Rule
from control.runtime.telemetry import COLUMN_SLICES
from tests.control.runtime.faults import FaultRig, LateClock

MODES = list(Mode)
I_ACTIVE = MODES.index(Mode.ACTIVE)
I_FAULT = MODES.index(Mode.FAULT)
I_ESTOPPED = MODES.index(Mode.ESTOPPED)
_T = COLUMN_SLICES["t_s"].start
_MODE = COLUMN_SLICES["mode"].start
_SUP_OK = COLUMN_SLICES["supervisor_ok"].start


def _gauge_kpa(p_pa: np.ndarray) -> np.ndarray:
    return (np.asarray(p_pa) - P_ATM_PA) / 1e3


# ---------------------------------------------------------------------------- 1. zero force
#: The patient moves the hand along x: 5 cm amplitude at 0.32 Hz, so a peak speed of
#: A * 2 pi f = 0.10 m/s (the brief's 10 cm/s).
OSC_A_M = 0.05
OSC_HZ = 0.32
#: Relaxed arm weight of the simulated patient, N (SimConfig default).
ARM_WEIGHT_N = 40.0
#: Felt-force bounds, as fractions of the arm's weight. Ours (the paper gives no
#: number for transparency): in zero-force mode the patient should feel on average
#: under a seventh, and at worst under a third, of what holding up their own arm costs.
FELT_RMS_FRAC = 0.15
FELT_MAX_FRAC = 0.30


def _zero_force_run(prior: str) -> dict[str, float]:
    """Zero-force task with an oscillating patient; the force the patient feels.

    The felt force is the robot's net task force by eq. (41), ``J_e^-T J_c^T f``, from
    the controller's measured cylinder forces (chamber pressures), less the task force
    that would hold the orthosis's own weight, ``-J_e^-T tau_g``: what is left acts on
    the patient's hand. Positive z pushes the hand up.
    """
    rt, rig = build_sim_runtime(
        seed=11,
        rig_overrides={"patient": {"effort": "oscillate", "oscillate_amplitude_m": OSC_A_M,
                                   "oscillate_hz": OSC_HZ}},
        controller={"prior": prior}, zeroing=None,
    )
    rt.run_for(0.2)
    rt.start_task(TaskSpec("zero_force"))
    rt.run_for(1.0)  # let the motion and the chamber forces settle
    g = rt.params.g_packed
    felt, felt_true, speed, p_mean = [], [], [], []
    for k in range(4000):  # 4 s: more than one period of the 0.32 Hz motion
        rt.tick()
        if k % 5:
            continue
        ts = rig.true_state()
        _, J_e, _, J_c = arm_kinematics(ts["q"], g)
        tau_g = rig.orthosis_gravity_torque(ts["q"])
        F_hold = np.linalg.solve(J_e.T, -tau_g)
        F_meas = task_forces(J_e, J_c, rt.state.f_meas.copy())
        F_true = task_forces(J_e, J_c, ts["cylinder_force_n"])
        felt.append((F_meas - F_hold)[:3])
        felt_true.append((F_true - F_hold)[:3])
        speed.append(float(np.linalg.norm(ts["x_dot"][:3])))
        p_mean.append(float(np.mean(ts["pressures_pa"])))
    assert rt.mode is Mode.ACTIVE, f"zero-force run left ACTIVE: {rt.last_trip}"
    felt = np.array(felt)
    fn = np.linalg.norm(felt, axis=1)
    fn_true = np.linalg.norm(np.array(felt_true), axis=1)
    tel = rt.telemetry_since(-np.inf)
    p_gauge = _gauge_kpa(tel["p_chamber_pa"][-4000:])
    out = {
        "peak_speed_m_s": max(speed),
        "felt_rms_n": float(np.sqrt(np.mean(fn**2))),
        "felt_max_n": float(fn.max()),
        "felt_mean_z_n": float(felt[:, 2].mean()),
        "felt_true_rms_n": float(np.sqrt(np.mean(fn_true**2))),
        "mean_gauge_kpa": float(np.mean(p_mean) - P_ATM_PA) / 1e3,
        "max_gauge_kpa": float(p_gauge.max()),
        "supply_gauge_kpa": float(rig.p_supply_pa - P_ATM_PA) / 1e3,
    }
    print(f"\nzero force, prior {prior!r}: peak hand speed {out['peak_speed_m_s']:.3f} m/s; "
          f"felt force (eq. 41, measured f) RMS {out['felt_rms_n']:.2f} N, max "
          f"{out['felt_max_n']:.2f} N, mean z {out['felt_mean_z_n']:+.2f} N; (true f) RMS "
          f"{out['felt_true_rms_n']:.2f} N; chamber pressure mean {out['mean_gauge_kpa']:.1f}"
          f" kPa, max {out['max_gauge_kpa']:.1f} kPa gauge (supply "
          f"{out['supply_gauge_kpa']:.0f} kPa)")
    return out


def _assert_transparent(m: dict[str, float], what: str) -> None:
    assert 0.07 < m["peak_speed_m_s"] < 0.15, "the patient did not move at about 10 cm/s"
    assert m["felt_rms_n"] < FELT_RMS_FRAC * ARM_WEIGHT_N, (
        f"{what}: the patient feels {m['felt_rms_n']:.1f} N RMS (mean z "
        f"{m['felt_mean_z_n']:+.1f} N), over {FELT_RMS_FRAC:.0%} of the {ARM_WEIGHT_N:.0f} N "
        "arm weight: zero force is not transparent")
    assert m["felt_max_n"] < FELT_MAX_FRAC * ARM_WEIGHT_N, (
        f"{what}: peak felt force {m['felt_max_n']:.1f} N is over {FELT_MAX_FRAC:.0%} of "
        "the arm weight")
    # eq. (13) keeps both chambers near the p_0 margin when the net force is low
    assert m["mean_gauge_kpa"] < m["supply_gauge_kpa"] / 7
    assert m["max_gauge_kpa"] < m["supply_gauge_kpa"] / 2


def test_zero_force_is_transparent_on_the_device_calibration():
    """The robot carries its own weight and nothing more: the patient moves freely."""
    _assert_transparent(_zero_force_run("device"), "device prior")


def test_zero_force_is_transparent_for_a_new_patient_on_the_default_prior():
    """The default composition: a new patient's prior adds their relaxed arm weight.

    Zero force applies the learned model frozen (controller kernel, mode 2); a new
    patient's model is the device calibration plus the arm weight as uniform support,
    so a patient who holds their own arm up is pushed up by it.
    """
    _assert_transparent(_zero_force_run("device+arm"), "default prior (device+arm)")


# ---------------------------------------------------------------------------- 2. e-stop
def _windowed(v: np.ndarray, n: int) -> np.ndarray:
    k = len(v) // n
    return v[: k * n].reshape(k, n).mean(axis=1)


def test_estop_zeroes_the_valves_next_tick_and_vents_the_chambers():
    rt, rig = build_sim_runtime(seed=12, zeroing=None)
    rt.run_for(0.2)
    rt.start_task(TaskSpec("assist", {"trajectory": "sine", "amplitude_m": 0.03,
                                      "frequency_hz": 0.5, "fade_in_s": 1.0,
                                      "lead_in_s": 0.5}))
    rt.run_for(2.5)
    assert rt.mode is Mode.ACTIVE
    assert np.any(rig.u_held_v > 0.5), "the assist task should be driving the valves"
    t_press = rt.ring.latest(1)[0, _T]
    rt.estop("test: patient distress")
    rt.tick()
    assert rt.mode is Mode.ESTOPPED
    assert np.all(rig.u_held_v == 0.0)
    rt.run_for(0.2)
    tel = rt.telemetry_since(t_press - 1e-4)
    mode, u = tel["mode"], tel["u_spool_v"]
    # row 0: the last ACTIVE tick; row 1: the first tick after estop(), already vented
    assert mode[0] == I_ACTIVE and np.any(u[0] > 0.5)
    assert np.all(mode[1:] == I_ESTOPPED) and np.all(u[1:] == 0.0)
    p = _gauge_kpa(tel["p_chamber_pa"][1:]).mean(axis=1)  # mean chamber gauge, kPa
    f = np.abs(tel["f_meas"][1:]).max(axis=1)  # largest net cylinder force, N
    p_w, f_w = _windowed(p, 10), _windowed(f, 10)  # 10 ms means
    # monotone-ish: no 10 ms mean rises more than 3 % of the start above the lowest so far
    p_rise = np.max(p_w - np.minimum.accumulate(p_w))
    f_rise = np.max(f_w - np.minimum.accumulate(f_w))
    print(f"\ne-stop: mean chamber gauge {p[0]:.1f} kPa -> {p_w[4]:.1f} (50 ms) -> "
          f"{p_w[9]:.1f} (100 ms) -> {p_w[-1]:.1f} kPa (200 ms); largest cylinder force "
          f"{f[0]:.0f} N -> {f_w[4]:.0f} -> {f_w[9]:.0f} -> {f_w[-1]:.0f} N; largest "
          f"rebound {p_rise:.2f} kPa, {f_rise:.1f} N")
    assert p[0] > 20.0 and f[0] > 50.0, "nothing to vent: the test needs loaded chambers"
    assert p_rise < 0.03 * p[0] and f_rise < 0.03 * f[0]
    assert p_w[-1] < 0.05 * p[0] and f_w[-1] < 0.05 * f[0]
    # only reset() leaves ESTOPPED
    rt.start_task(TaskSpec("hold"))
    rt.run_for(0.05)
    assert rt.mode is Mode.ESTOPPED and np.all(rig.u_held_v == 0.0)
    events = rt.events_since(0)
    estops = [e for e in events if e.kind == "estop"]
    assert len(estops) == 1 and estops[0].data["reason"] == "test: patient distress"
    assert any(e.kind == "refused" and e.data["command"] == "start" for e in events)
    rt.reset()
    rt.tick()
    assert rt.mode is Mode.INACTIVE
    rt.start_task(TaskSpec("hold"))
    rt.run_for(0.05)
    assert rt.mode is Mode.ACTIVE


# ---------------------------------------------------------------------------- 3. supervisor
def _fault_runtime(seed: int, clock: SimClock | None = None,
                   limits=None) -> tuple[Runtime, FaultRig, object]:
    """The composition of ``build_sim_runtime`` with a :class:`FaultRig` in between.

    ``limits``: ``(sim, params) -> SafetyLimits`` to replace the default limits.
    """
    clock = clock or SimClock()
    sim = build_sim_rig(clock, "arm", None, seed)
    frig = FaultRig(sim)
    patient = {**sim.patient_geometry(), "arm_weight_n": sim.config.patient.arm_weight_n}
    rt = build_runtime(frig, clock, None, patient,
                       on_target=sim.patient.set_intent_target_callback(), zeroing=None)
    if limits is not None:  # the same runtime, with the caller's limits
        rt = Runtime(frig, rt.params, clock, on_target=rt.on_target,
                     limits=limits(sim, rt.params), zeroing=None)
    return rt, frig, sim


def _run_until_fault(rt: Runtime, max_ticks: int) -> int:
    """Tick until the runtime leaves ACTIVE; the number of ticks it took."""
    for k in range(1, max_ticks + 1):
        rt.tick()
        if rt.mode is not Mode.ACTIVE:
            return k
    return -1


def _assert_trip_and_latch(rt: Runtime, frig: FaultRig, sim, rule: Rule,
                           keys: tuple[str, ...], clock: LateClock | None = None) -> dict:
    """FAULT now, 0 V written this tick, a trip event with values; only reset() leaves it."""
    assert rt.mode is Mode.FAULT
    assert np.all(frig.commands[-1].u_spool_v == 0.0), "the tripping tick must write 0 V"
    assert np.all(sim.u_held_v == 0.0)
    trips = [e for e in rt.events_since(0) if e.kind == "trip"]
    assert len(trips) == 1, trips
    data = trips[0].data
    assert data["rule"] == rule.name.lower()
    for k in keys:
        assert k in data, f"trip event lacks {k!r}: {data}"
    row = rt.ring.latest(1)[0]
    assert row[_MODE] == I_FAULT and row[_SUP_OK] == 0.0  # the tripping tick's row
    # the fault goes away, but the runtime stays in FAULT and refuses to start a task
    frig.clear()
    if clock is not None:
        clock.on_time()
    rt.run_for(0.1)
    rt.start_task(TaskSpec("hold"))
    rt.run_for(0.05)
    assert rt.mode is Mode.FAULT and np.all(sim.u_held_v == 0.0)
    assert any(e.kind == "refused" for e in rt.events_since(0))
    rt.reset()
    rt.tick()
    assert rt.mode is Mode.INACTIVE and rt.last_trip is None
    # a cleared fault and a reset() must not leave the controller's state poisoned
    bad = {name: int(np.sum(~np.isfinite(vec))) for name, vec in (
        ("x_hat", rt.state.x_hat), ("r_hat", rt.state.r_hat), ("a_hat", rt.state.a_hat))}
    assert not any(bad.values()), (
        f"{rule.name}: the fault cleared and reset() was called, but the controller state "
        f"still holds non-finite values {bad}: the step ran on the faulty reading")
    reset_ev = rt.events_since(0)[-1]
    assert reset_ev.kind == "reset"
    rt.start_task(TaskSpec("hold"))
    rt.tick()  # accepted again (whether the arm, vented meanwhile, holds is another test)
    assert [e.kind for e in rt.events_since(reset_ev.seq)][:1] == ["task_started"]
    return data


def _started(seed: int, clock: SimClock | None = None, limits=None):
    rt, frig, sim = _fault_runtime(seed, clock, limits)
    # Hold from the first tick, at the grid centre where the plant starts: a hold started
    # after the vented arm has sagged would start from a low, weak posture.
    rt.start_task(TaskSpec("hold"))
    rt.run_for(0.5)
    assert rt.mode is Mode.ACTIVE, rt.last_trip
    return rt, frig, sim


# (fault, options, rule, faulty readings until the rule can see it, trip-event keys)
_INSTANT_FAULTS = [
    ("nan_pot", {"channel": 2}, Rule.SENSOR_NAN, ("pot_v", "seq")),
    ("overpressure", {"channel": 3, "pressure_pa": P_ATM_PA + 700e3}, Rule.OVERPRESSURE,
     ("p_chamber_kpa", "seq")),
    ("lost", {}, Rule.RIG_LOST, ("error",)),
]


@pytest.mark.parametrize("fault, opts, rule, keys", _INSTANT_FAULTS,
                         ids=[f[0] for f in _INSTANT_FAULTS])
def test_supervisor_trips_on_the_tick_an_instant_fault_appears(fault, opts, rule, keys):
    rt, frig, sim = _started(21)
    frig.arm(fault, **opts)
    ticks = _run_until_fault(rt, 50)
    print(f"\n{fault}: {rule.name} after {ticks} tick(s)")
    assert ticks == 1, f"{fault}: expected FAULT on the first faulty tick, got {ticks}"
    data = _assert_trip_and_latch(rt, frig, sim, rule, keys)
    if fault == "nan_pot":
        assert data["pot_v"][2] is None  # NaN, made JSON-safe
    if fault == "overpressure":
        assert data["p_chamber_kpa"][3] == pytest.approx((P_ATM_PA + 700e3) / 1e3)


def test_supervisor_trips_on_stuck_sensors():
    rt, frig, sim = _started(22)
    n = rt.supervisor.limits.stuck_ticks
    frig.arm("stuck")
    ticks = _run_until_fault(rt, n + 50)
    # the first frozen reading is new; the rule counts the n identical ones after it
    print(f"\nstuck: {Rule.STUCK.name} after {ticks} ticks (stuck_ticks {n})")
    assert ticks == n + 1, f"expected STUCK on frozen reading {n + 1}, got {ticks}"
    data = _assert_trip_and_latch(rt, frig, sim, Rule.STUCK, ("pot_v", "ticks"))
    assert data["ticks"] == n


def test_supervisor_trips_on_stale_readings():
    rt, frig, sim = _started(23)
    n = rt.supervisor.limits.stale_ticks
    frig.arm("stale")
    ticks = _run_until_fault(rt, n + 50)
    print(f"\nstale: {Rule.STALE.name} after {ticks} ticks (stale_ticks {n})")
    assert ticks == n, f"expected STALE on repeated reading {n}, got {ticks}"
    data = _assert_trip_and_latch(rt, frig, sim, Rule.STALE, ("seq", "ticks"))
    assert data["ticks"] == n


def test_supervisor_trips_when_the_hand_is_pushed_out_of_the_workspace():
    """A push carries the hand out of a workspace that ends 10 cm in front of it.

    The default box is the arm's whole reach within its joint limits plus 5 cm, which
    the plant's joint stops keep the real hand inside; a box whose +x face is 10 cm from
    the start (as a therapist might narrow it for a patient) lets a push take it out.
    """
    reach_m = 0.10

    def limits(sim, params):
        lim = ctl.default_limits(params)
        x_max = lim.workspace_max_m.copy()
        x_max[0] = sim.true_state()["x"][0] + reach_m
        return dataclasses.replace(lim, workspace_max_m=x_max)

    rt, frig, sim = _started(24, limits=limits)
    lim = rt.supervisor.limits
    sim.push(np.array([40.0, 0.0, 0.0]), 1.5)
    ticks = _run_until_fault(rt, 3000)
    tel = rt.telemetry_since(-np.inf)
    x = tel["x_hat"][:, :3]
    outside = np.any((x < lim.workspace_min_m) | (x > lim.workspace_max_m), axis=1)
    first_out = int(np.argmax(outside)) if outside.any() else -1
    rule = rt.last_trip.rule.name if rt.last_trip else None
    print(f"\nworkspace: {rule} {ticks} ticks into a 40 N push; x_hat at the trip "
          f"{x[-1].round(3).tolist()} m, box {lim.workspace_min_m.round(3).tolist()} .. "
          f"{lim.workspace_max_m.round(3).tolist()}")
    assert ticks > 0, "the push never tripped the supervisor"
    assert rt.last_trip.rule is Rule.WORKSPACE, f"tripped {rule} first"
    # the first row with x_hat outside the box is the tripping tick itself
    assert first_out == len(x) - 1 and tel["mode"][first_out] == I_FAULT
    assert np.all(tel["mode"][first_out - ticks + 1 : first_out] == I_ACTIVE)
    data = _assert_trip_and_latch(rt, frig, sim, Rule.WORKSPACE, ("x_hat", "xd_hat", "F_des"))
    assert data["x_hat"][0] > lim.workspace_max_m[0]


def test_supervisor_trips_on_one_very_late_tick():
    clock = LateClock()
    rt, frig, sim = _started(25, clock)
    late_s = 1.5 * rt.supervisor.limits.max_lateness_s
    clock.late_once(late_s)
    ticks = _run_until_fault(rt, 20)
    print(f"\noverrun (one tick {late_s * 1e3:.0f} ms late): {Rule.OVERRUN.name} after "
          f"{ticks} tick(s)")
    assert ticks == 1
    data = _assert_trip_and_latch(rt, frig, sim, Rule.OVERRUN, ("lateness_s",), clock)
    assert data["lateness_s"] == pytest.approx(late_s, abs=1e-9)


def test_supervisor_trips_on_a_burst_of_overruns():
    clock = LateClock()
    rt, frig, sim = _started(26, clock)
    n = rt.supervisor.limits.overrun_burst
    clock.late_every(0.6 * rt.period_s)  # every tick over half a period late
    ticks = _run_until_fault(rt, n + 50)
    print(f"\noverrun burst: {Rule.OVERRUN.name} after {ticks} ticks (overrun_burst {n})")
    assert ticks == n
    data = _assert_trip_and_latch(rt, frig, sim, Rule.OVERRUN, ("overruns_in_row",), clock)
    assert data["overruns_in_row"] == n


def _stalled_lift(seed: int) -> tuple[Runtime, float, float]:
    """A 100 ms stall while the robot lifts the arm off the table: the peak estimated and
    true hand speeds (m/s) over the 0.2 s after it."""
    clock = LateClock()
    rt, rig = build_sim_runtime(
        seed=seed, clock=clock, zeroing=None,
        rig_overrides={"patient": {"effort": "reach", "impairment": "gravity",
                                   "strength": 0.5}, "arm": {"table": True}},
        limit_overrides={"max_lateness_s": 1.0, "overrun_burst": 2000})
    rt.run_for(3.0)  # vented, the arm comes to rest on the table
    rt.start_task(TaskSpec("reach_game"))
    for _ in range(3000):  # until the lift is fast
        rt.tick()
        if np.linalg.norm(rig.true_state()["x_dot"][:3]) > 0.5:
            break
    clock.late_once(0.1)
    est, true = 0.0, 0.0
    for _ in range(200):
        rt.tick()
        est = max(est, float(np.linalg.norm(rt.state.xd_hat[:3])))
        true = max(true, float(np.linalg.norm(rig.true_state()["x_dot"][:3])))
    return rt, est, true


@pytest.mark.parametrize("seed", [2, 3])
def test_a_long_stall_moves_the_estimate_to_the_reading_instead_of_a_velocity_spike(
        seed, monkeypatch):
    """The console's simulated rig allows a late loop (its timing rule only catches a hung
    one); in a 100 ms stall the hand moves centimetres in what the estimator takes for one
    period. Without the resync the estimated speed overshoots the true one, and a few
    such stalls tripped the 2 m/s hand-speed rule in the console's browser test on a
    loaded machine; with it the estimate follows the true speed."""
    rt, est, true = _stalled_lift(seed)
    assert rt.loop_stats().resyncs == 1 and rt.mode is Mode.ACTIVE
    monkeypatch.setattr("control.runtime.loop._RESYNC_PERIODS", 10**9)
    rt0, est0, true0 = _stalled_lift(seed)
    assert rt0.loop_stats().resyncs == 0
    print(f"\n100 ms stall, seed {seed}: peak speed true {true:.2f}, estimated {est:.2f} m/s "
          f"with the resync; true {true0:.2f}, estimated {est0:.2f} m/s without")
    assert true > 0.5 and abs(est - true) < 0.15 * true
    assert est0 > 1.4 * true0


# ---------------------------------------------------------------------------- 4. handoff
GRAVITY_PATIENT = {"patient": {"effort": "reach", "impairment": "gravity", "strength": 0.3}}


def _game_error(data: dict | None, seed: int, duration_s: float = 10.0) -> float:
    """RMS of |x_hat - x_des| (m) over the first 5 s of a fresh reaching game."""
    rt, _ = build_sim_runtime(seed=seed, rig_overrides=GRAVITY_PATIENT, zeroing=None)
    rt.run_for(0.2)
    if data is not None:
        rt.import_learned(data)
    rt.run_for(0.05)
    t0 = rt.ring.latest(1)[0, _T]
    rt.start_task(TaskSpec("reach_game"))
    rt.run_for(duration_s)
    assert rt.mode is Mode.ACTIVE, f"game tripped: {rt.last_trip}"
    if data is not None:
        assert any(e.kind == "learned_imported" for e in rt.events_since(0))
    tel = rt.telemetry_since(t0)
    k = tel["t_s"] - t0 <= 5.0
    e = np.linalg.norm(tel["x_hat"][k, :3] - tel["x_des"][k, :3], axis=1)
    return float(np.sqrt(np.mean(e**2)))


def test_learned_state_warm_start_tracks_better_than_a_cold_start():
    rt, _ = build_sim_runtime(seed=31, rig_overrides=GRAVITY_PATIENT, zeroing=None)
    rt.run_for(0.2)
    a_prior = rt.state.a_hat.copy()
    rt.start_task(TaskSpec("reach_game"))
    rt.run_for(60.0)
    assert rt.mode is Mode.ACTIVE, f"learning run tripped: {rt.last_trip}"
    data = json.loads(json.dumps(rt.export_learned()))  # through JSON, as it is stored
    assert data["version"] == ctl.LEARNED_VERSION
    moved = float(np.max(np.abs(np.asarray(data["a_hat"]) - a_prior)))
    err_warm = _game_error(data, seed=32)
    err_cold = _game_error(None, seed=32)
    print(f"\nhandoff: 60 s of reaching moved a_hat by up to {moved:.1f} N; first 5 s of a "
          f"new game: RMS |x_hat - x_des| warm {err_warm * 100:.2f} cm, cold "
          f"{err_cold * 100:.2f} cm")
    assert moved > 1.0, "the learning run learned nothing"
    assert err_warm < err_cold


# ---------------------------------------------------------------------------- 5. readers
def _check_rows(tel: dict[str, np.ndarray], after_t: float) -> str | None:
    """Why these rows look torn, or None."""
    t, m = tel["t_s"], tel["mode"]
    if not len(t):
        return None
    if not np.all(np.isfinite(t)):
        return f"non-finite t_s {t.tolist()[:5]}"
    if t[0] <= after_t or np.any(np.diff(t) <= 0):
        i = int(np.argmin(np.diff(t))) if len(t) > 1 else 0
        return f"t_s not increasing after {after_t:.4f}: {t[max(0, i - 1): i + 3].tolist()}"
    if not np.all(np.isin(m, np.arange(len(MODES)))):
        return f"bad mode values {np.unique(m).tolist()}"
    if not np.all(np.isfinite(tel["x_hat"])) or not np.all(np.isfinite(tel["p_chamber_pa"])):
        return "non-finite values in a row"
    return None


def test_telemetry_read_between_a_row_and_its_commit_is_not_torn():
    """A reader that runs just before the writer commits a row (the worst moment).

    Deterministic: once the ring has wrapped, its commit is wrapped so that
    ``telemetry_since`` runs after the row is written and before it is published. The
    reader must get the committed rows only, oldest first.
    """
    rt, _ = build_sim_runtime(seed=41, telemetry_capacity=200, zeroing=None)
    rt.run_for(0.3)  # wrap the 200-row ring
    ring = rt.ring
    real_commit = ring.commit
    problems: list[str] = []
    committed = [float(ring.latest(1)[0, _T])]

    def commit_with_reader() -> None:
        tel = rt.telemetry_since(-np.inf)
        why = _check_rows(tel, -np.inf)
        if why is None and len(tel["t_s"]) and tel["t_s"].max() > committed[0]:
            why = f"a row not yet committed (t_s {tel['t_s'].max():.4f}) was returned"
        if why:
            problems.append(why)
        committed[0] = float(ring.row()[_T])  # the row being committed now
        real_commit()

    ring.commit = commit_with_reader
    rt.run_for(0.05)
    print(f"\nreader between row and commit: {len(problems)} of 50 reads wrong"
          + (f", e.g. {problems[0]}" if problems else ""))
    assert not problems, (
        "telemetry_since returned the row the writer is filling (not yet committed), "
        "ahead of the older rows: " + problems[0])


def test_reader_thread_never_sees_a_torn_row_and_the_loop_completes():
    rt, _ = build_sim_runtime(seed=42, telemetry_capacity=500, zeroing=None)
    rt.run_for(0.1)
    rt.start_task(TaskSpec("hold"))
    stop = threading.Event()
    problems: list[str] = []
    counts = {"reads": 0, "rows": 0, "snapshots": 0}

    def reader() -> None:
        last_t = -np.inf
        last_tick = -1
        while not stop.is_set():
            snap = rt.snapshot()
            counts["snapshots"] += 1
            if snap.tick < last_tick or snap.mode not in MODES:
                problems.append(f"snapshot went back: tick {snap.tick} after {last_tick}")
            last_tick = snap.tick
            tel = rt.telemetry_since(last_t)
            counts["reads"] += 1
            why = _check_rows(tel, last_t)
            if why:
                problems.append(why)
            elif len(tel["t_s"]):
                counts["rows"] += len(tel["t_s"])
                last_t = float(tel["t_s"][-1])

    old = sys.getswitchinterval()
    sys.setswitchinterval(1e-5)  # interleave the two threads as finely as possible
    th = threading.Thread(target=reader, daemon=True)
    th.start()
    try:
        rt.run_for(3.0)
    finally:
        stop.set()
        th.join(5.0)
        sys.setswitchinterval(old)
    ticks = rt.loop_stats().ticks
    print(f"\nreader thread: {counts['reads']} telemetry reads ({counts['rows']} rows), "
          f"{counts['snapshots']} snapshots; {len(problems)} torn"
          + (f", e.g. {problems[0]}" if problems else "") + f"; loop ran {ticks} ticks")
    assert ticks == 3100 and rt.mode is Mode.ACTIVE
    assert counts["reads"] > 100
    assert not problems, problems[0]
