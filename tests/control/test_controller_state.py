"""Moving the controller's state by hand: ``control.controller.resync_position``."""

from __future__ import annotations

import numpy as np
import pytest

from control import controller as ctl
from control.laws import kinematics
from control.params import geometry as geo
from control.rig.base import Reading


def _reading(q: np.ndarray) -> Reading:
    return Reading(seq=1, t_s=0.0, pot_v=geo.POT_V0 + geo.POT_V_PER_RAD * q,
                   accel_v=np.array([1.5, 1.5, 1.674, 1.5]), p_chamber_pa=np.full(8, 2.0e5),
                   p_supply_pa=7.9e5)


def test_resync_moves_every_estimated_position_and_keeps_the_rest() -> None:
    params = ctl.ControllerParams.build("arm")
    q0 = np.asarray(geo.Q_WORK, dtype=float)
    state = ctl.initial_state(params, _reading(q0))
    vec = state.vec.copy()
    vec[ctl.STATE_OFFSETS["r_hat"][0] + 2 : ctl.STATE_OFFSETS["r_hat"][1] : 3] = 0.3  # moving
    vec[slice(*ctl.STATE_OFFSETS["F_des"])] = [1.0, 2.0, 3.0, 0.1]
    vec[slice(*ctl.STATE_OFFSETS["leak_hat"])] = 1e-4
    state = ctl.ControllerState(vec)
    q1 = q0 + np.array([0.05, -0.03, 0.04, 0.02])
    new = ctl.resync_position(state, params, _reading(q1))
    x1 = kinematics.forward_kinematics(q1, params.g_packed)
    assert np.allclose(new.x_hat, x1) and np.allclose(new.r_hat[:, 1], x1)
    assert np.allclose(new.q, q1) and np.allclose(new.x_raw, x1)
    assert np.allclose(new.x_butterworth, x1)
    # velocity, accelerometer offsets, assistance and what was learned are untouched
    assert np.array_equal(new.r_hat[:, [0, 2]], state.r_hat[:, [0, 2]])
    for name in ("a_hat", "leak_hat", "F_des", "f_des", "xd_hat"):
        assert np.array_equal(getattr(new, name), getattr(state, name)), name
    assert state.x_hat[0] != new.x_hat[0]  # the old state was not changed


def _hold(state: ctl.ControllerState, params: ctl.ControllerParams,
          reading: Reading) -> ctl.ControllerState:
    from control.runtime.tasks import Reference, RefMode

    ref = Reference(RefMode.POSITION, state.x_hat.copy(), np.zeros(4), np.zeros(4))
    return ctl.step(reading, ref, state, params, 1e-3)[1]


def test_force_law_sees_prefiltered_pressures_and_raw_ones_at_0_hz() -> None:
    q0 = np.asarray(geo.Q_WORK, dtype=float)
    steady = _reading(q0)
    spike = _reading(q0)
    spike.p_chamber_pa[0] += 10e3  # one sample 10 kPa high on cylinder 0's cap side
    for hz in (50.0, 0.0):  # the default, and the paper's raw readings
        params = ctl.update_params(ctl.ControllerParams.build("arm"), {"p_filter_hz": hz})
        s0 = _hold(ctl.initial_state(params, steady), params, steady)
        assert np.array_equal(s0.p_filt, steady.p_chamber_pa)  # started at the reading
        s1 = _hold(s0, params, spike)
        beta = 1.0 - np.exp(-2 * np.pi * hz * 1e-3) if hz else 1.0
        assert s1.p_filt[0] - s0.p_filt[0] == pytest.approx(10e3 * beta, rel=1e-3)
        # the measured force the law acts on moves by the filtered step only
        a_A = params.cylinders[0].area_a_m2
        assert s1.f_meas[0] - s0.f_meas[0] == pytest.approx(10e3 * beta * a_A, rel=1e-3)


def test_step_records_which_valves_it_pinned_and_observe_clears_them() -> None:
    from control.runtime.tasks import Reference, RefMode

    params = ctl.ControllerParams.build("cylinder")
    # cap side far above a zero-force target: its valve opens fully to exhaust
    reading = Reading(seq=1, t_s=0.0, pot_v=np.zeros(4), accel_v=np.zeros(4),
                      p_chamber_pa=np.array([4.0e5, 1.2e5]), p_supply_pa=7.9e5)
    ref = Reference(RefMode.CYLINDER_FORCE, np.zeros(4), np.zeros(4), np.zeros(4))
    u, state = ctl.step(reading, ref, ctl.initial_state(params), params, 1e-3)
    u_min, u_max = params.map_packed[2], params.map_packed[3]
    assert u[0] == u_min and state.pinned[0] == -1.0
    assert u_min < u[1] < u_max and state.pinned[1] == 0.0
    observe = Reference(RefMode.OBSERVE, np.zeros(4), np.zeros(4), np.zeros(4))
    _u, state = ctl.step(reading, observe, state, params, 1e-3)
    assert np.array_equal(state.pinned, np.zeros(8))
