"""Potentiometer calibration on a jig: the fit, its checks, and the simulated rig's use."""

from __future__ import annotations

import json

import numpy as np
import pytest

from control import controller as ctl
from control.calibrate import fit_pot_calibration, jig_poses
from control.clock import SimClock
from control.compose import build_sim_runtime
from control.params import geometry as geo
from control.rig.sim import SimRig


def test_the_fit_recovers_each_potentiometers_own_offset_and_gain():
    rig = SimRig(SimClock(), seed=4)
    rig.configure()
    poses = jig_poses()
    cal = fit_pot_calibration(poses, rig.jig_pot_readings(poses))
    assert np.allclose(cal["v0_v"], rig._pots.v0_true, atol=5e-5)
    assert np.allclose(cal["v_per_rad"], rig._pots.gain_true, rtol=5e-5)
    # the nominal values are off by far more than that
    assert np.abs(rig._pots.gain_true - geo.POT_V_PER_RAD).max() > 1e-3
    assert cal["poses"] == 3 and cal["max_residual_v"] < 1e-3


@pytest.mark.parametrize("seed", [0, 2])
def test_a_calibrated_controller_puts_the_hand_where_it_is(seed):
    """The first estimate (the potentiometers' forward kinematics) against the truth."""
    err = {}
    for name, options in (("calibrated", None), ("nominal", {"pots": None})):
        runtime, rig = build_sim_runtime(seed=seed, controller=options)
        runtime.run_for(0.001)
        err[name] = np.linalg.norm(runtime.state.x_hat[:3] - rig.true_state()["x"][:3])
    # the potentiometers' noise alone is about 0.1 mm at the hand
    assert err["calibrated"] < 3e-4
    assert err["nominal"] > 3 * err["calibrated"]


@pytest.mark.parametrize("bad, message", [
    ({"v0_v": [5.0] * 4}, "v0_v and v_per_rad"),
    ({"v0_v": [5.0] * 3, "v_per_rad": [1.91] * 4}, "four finite numbers"),
    ({"v0_v": [5.0] * 4, "v_per_rad": [1.91, 1.91, 2.5, 1.91]}, "potentiometer 3"),
    ({"v0_v": [5.0, 5.0, 11.0, 5.0], "v_per_rad": [1.91] * 4}, "within 0-10 V"),
])
def test_an_implausible_calibration_is_refused(bad, message):
    with pytest.raises(ValueError, match=message):
        ctl.ControllerParams.build("arm", options={"pots": bad})


def test_a_calibration_file_is_read_and_too_close_poses_are_refused(tmp_path):
    path = tmp_path / "pots.json"
    path.write_text(json.dumps({"v0_v": [4.99, 5.0, 5.01, 5.0],
                                "v_per_rad": [1.92, 1.90, 1.91, 1.91]}))
    params = ctl.ControllerParams.build("arm", options={"pots": str(path)})
    assert np.allclose(params.pots, [4.99, 5.0, 5.01, 5.0, 1.92, 1.90, 1.91, 1.91])
    q = np.tile(geo.Q_WORK, (3, 1)) + np.linspace(0, 0.05, 3)[:, None]
    with pytest.raises(ValueError, match=r"0\.1 rad apart"):
        fit_pot_calibration(q, np.ones((3, 4)))
