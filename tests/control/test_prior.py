"""The starting weights of a new patient (``control.controller.prior_weights``)."""

from __future__ import annotations

import numpy as np

from control import controller as ctl
from control.laws import position
from control.params import geometry as geo

CENTRES = position.rbf_centres(geo.RBF_GRID_CENTRE_M, geo.RBF_SPACING_M, geo.RBF_GRID_SHAPE)


def _box_points(n: tuple[int, int, int]) -> np.ndarray:
    """Points filling the box of the RBF centres (not the points the fit used)."""
    axes = [np.linspace(CENTRES[:, k].min(), CENTRES[:, k].max(), m)
            for k, m in enumerate(n)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)


def _model_force(a: np.ndarray, pts: np.ndarray) -> np.ndarray:
    return np.array([position.model_force(position.rbf_vector(p, CENTRES, geo.RBF_SIGMA_M), a)
                     for p in pts])


def test_arm_part_of_the_prior_is_a_uniform_upward_force_over_the_grid() -> None:
    """The relaxed arm hangs at the hand with the same weight wherever the hand is, so the
    prior's arm part must push up by that weight all over the grid, not only at its
    centre (equal weights gave 0.79 of it on the top and bottom layers, 0.46 at the
    corners)."""
    w_n = 40.0
    arm = ctl.prior_weights("arm", False, w_n)
    F = _model_force(arm, _box_points((15, 9, 7)))
    assert np.all(F[:, :2] == 0.0)
    z = F[:, 2] / w_n
    rms = float(np.sqrt(np.mean((z - 1.0) ** 2)))
    print(f"\narm prior over the grid box: {z.min():.3f}-{z.max():.3f} of the arm weight, "
          f"RMS deviation {rms:.3f}")
    assert z.min() > 0.85 and z.max() < 1.15
    assert rms < 0.05
    # at the centres the patient's reaching visits (the middle three columns of x,
    # the middle of y, all three layers) it is within 5 %
    rel = CENTRES - geo.RBF_GRID_CENTRE_M
    inner = (np.abs(rel[:, 0]) < 0.2) & (np.abs(rel[:, 1]) < 0.15)
    zi = _model_force(arm, CENTRES[inner])[:, 2] / w_n
    assert np.all(np.abs(zi - 1.0) < 0.05), zi


def test_prior_is_device_map_plus_arm_part_within_the_weight_bound() -> None:
    dev = ctl.prior_weights("arm", True, 0.0)
    both = ctl.prior_weights("arm", True, 40.0)
    arm = ctl.prior_weights("arm", False, 40.0)
    np.testing.assert_allclose(both, dev + arm)
    assert np.all(arm[:240] == 0.0)
    # the arm part never needs a weight near the z bound, so the clip at start-up
    # (controller.initial_state) leaves the prior as computed
    bound = ctl.ControllerGains().a_max_n[2]
    assert np.abs(both[240:]).max() < bound
    assert np.all(ctl.prior_weights("cylinder", True, 40.0) == 0.0)
