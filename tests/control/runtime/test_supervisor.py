import numpy as np
import pytest

from control.params.physical import P_ATM_PA
from control.rig.base import Reading
from control.runtime.supervisor import Rule, SafetyLimits, Supervisor


def reading(seq=1, pot=None, accel=None, p=None):
    return Reading(
        seq=seq,
        t_s=seq * 1e-3,
        pot_v=np.full(4, 5.0) if pot is None else np.asarray(pot, float),
        accel_v=np.full(4, 1.5) if accel is None else np.asarray(accel, float),
        p_chamber_pa=np.full(8, 2e5) if p is None else np.asarray(p, float),
        p_supply_pa=7.9e5,
    )


def outputs(**kw):
    base = dict(
        x_hat=np.zeros(4), xd_hat=np.zeros(4), F_des=np.zeros(4), f_des=np.zeros(4),
        dF_des=np.zeros(4), a_hat=np.zeros(360), position_task=True,
    )
    base.update(kw)
    return base


def test_healthy_reading_and_outputs_pass():
    sup = Supervisor(SafetyLimits())
    assert sup.check_reading(reading()) is None
    assert sup.check_outputs(**outputs()) is None


@pytest.mark.parametrize(
    "kw, rule",
    [
        (dict(pot=[5, np.nan, 5, 5]), Rule.SENSOR_NAN),
        (dict(pot=[5, 5, 10.0, 5]), Rule.POT_RANGE),
        (dict(accel=[1.5, 1.5, 3.2, 1.5]), Rule.ACCEL_RANGE),
        (dict(p=[2e5] * 7 + [5e3]), Rule.PRESSURE_RANGE),
        (dict(p=[2e5] * 7 + [P_ATM_PA + 660e3]), Rule.OVERPRESSURE),
    ],
)
def test_sensor_faults_trip_with_their_values(kw, rule):
    trip = Supervisor().check_reading(reading(**kw))
    assert trip is not None and trip.rule is rule
    assert "p_chamber_kpa" in trip.values and trip.message


def test_stale_readings_trip_after_the_configured_ticks():
    sup = Supervisor(SafetyLimits(stale_ticks=5))
    sup.check_reading(reading(seq=7))
    trips = [sup.check_reading(reading(seq=7)) for _ in range(5)]
    assert trips[:4] == [None] * 4
    assert trips[4].rule is Rule.STALE


def test_stuck_potentiometers_trip_while_a_moving_signal_does_not():
    sup = Supervisor(SafetyLimits(stuck_ticks=50))
    rng = np.random.default_rng(0)
    for k in range(200):
        pot = 5.0 + rng.normal(0, 1e-3, 4)
        assert sup.check_reading(reading(seq=k + 1, pot=pot)) is None
    trip = None
    for k in range(200, 260):
        trip = trip or sup.check_reading(reading(seq=k + 1, pot=[5.1] * 4))
    assert trip is not None and trip.rule is Rule.STUCK


@pytest.mark.parametrize(
    "kw, rule",
    [
        (dict(x_hat=np.array([2.0, 0, 0, 0])), Rule.WORKSPACE),
        (dict(xd_hat=np.array([0.0, 2.5, 0, 0])), Rule.HAND_SPEED),
        (dict(F_des=np.array([0.0, 0, 250.0, 0])), Rule.TASK_FORCE),
        (dict(f_des=np.array([0.0, 1500.0, 0, 0])), Rule.CYLINDER_FORCE),
        (dict(dF_des=np.array([5000.0, 0, 0, 0])), Rule.ASSIST_RATE),
        (dict(a_hat=np.r_[np.zeros(359), 151.0]), Rule.A_HAT_CAP),
        (dict(F_des=np.array([np.nan, 0, 0, 0])), Rule.CONTROLLER_NAN),
    ],
)
def test_output_limits_trip(kw, rule):
    trip = Supervisor().check_outputs(**outputs(**kw))
    assert trip is not None and trip.rule is rule


def test_workspace_and_speed_are_not_checked_for_force_tasks():
    sup = Supervisor()
    assert sup.check_outputs(**outputs(x_hat=np.array([2.0, 0, 0, 0]), position_task=False)) is None


def test_overruns_trip_on_one_long_stall_or_a_burst():
    sup = Supervisor(SafetyLimits(max_lateness_s=0.02, overrun_burst=3))
    assert sup.check_timing(0.0001, 0.001) is None
    assert sup.check_timing(0.03, 0.001).rule is Rule.OVERRUN
    sup.reset()
    assert [sup.check_timing(0.0008, 0.001) for _ in range(2)] == [None, None]
    assert sup.check_timing(0.0008, 0.001).rule is Rule.OVERRUN


def test_a_fault_the_rig_reports_about_itself_trips():
    r = reading()
    faulty = type(r)(**{**{f: getattr(r, f) for f in r.__slots__}, "fault": "estop"})
    trip = Supervisor().check_reading(faulty)
    assert trip is not None and trip.rule is Rule.RIG_FAULT and trip.values["fault"] == "estop"
