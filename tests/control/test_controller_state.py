"""Moving the controller's state by hand: ``control.controller.resync_position``."""

from __future__ import annotations

import numpy as np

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
