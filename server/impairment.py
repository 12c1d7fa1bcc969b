"""The learned impairment map: RBF grid (Appendix A, eqs. 27-29) and forces on it."""

from __future__ import annotations

from typing import Any

import numpy as np

from control.laws.position import rbf_centres
from control.params import geometry as geo

__all__ = ["default_grid", "grid_centres", "grid_of", "grid_spec", "map_forces", "map_summary"]


def grid_spec(centre_m) -> dict[str, Any]:
    """A grid description with the controller's spacing, shape and sigma about a centre."""
    return {
        "centre_m": [float(c) for c in centre_m],
        "spacing_m": float(geo.RBF_SPACING_M),
        "shape": list(geo.RBF_GRID_SHAPE),
        "sigma_m": float(geo.RBF_SIGMA_M),
    }


def default_grid() -> dict[str, Any]:
    """The controller's RBF grid (control.params.geometry), as stored with every map."""
    return grid_spec(geo.RBF_GRID_CENTRE_M)


def grid_of(learned: dict[str, Any]) -> dict[str, Any]:
    """The grid a learned state was learned on: its own record, else the controller's."""
    grid = learned.get("grid")
    return dict(grid) if grid else default_grid()


def grid_centres(grid: dict[str, Any]) -> np.ndarray:
    """RBF centres mu_n, shape (N, 3), in the controller's a_hat order."""
    return rbf_centres(
        np.asarray(grid["centre_m"], dtype=float),
        float(grid["spacing_m"]),
        tuple(int(s) for s in grid["shape"]),
    )


def map_forces(a_hat: np.ndarray | list[float], grid: dict[str, Any]) -> np.ndarray:
    """Eq. (29): the model force Y(mu_n) a_hat at every centre, shape (N, 3), N.

    ``a_hat`` is laid out as Y's block-diagonal columns: the first N entries weight the
    x force, the next N the y force, the last N the z force.
    """
    mu = grid_centres(grid)
    n = mu.shape[0]
    a = np.asarray(a_hat, dtype=float).reshape(3, n)
    sigma = float(grid["sigma_m"])
    d2 = np.sum((mu[:, None, :] - mu[None, :, :]) ** 2, axis=2)
    G = np.exp(-d2 / (2.0 * sigma**2))  # eq. (27), G[m, k] = g_k(mu_m)
    return G @ a.T


def map_summary(force_n: np.ndarray) -> dict[str, float]:
    """Mean and max of |Y a_hat| over the grid centres, N."""
    mag = np.linalg.norm(force_n, axis=1)
    return {"mean_abs_force_n": float(mag.mean()), "max_abs_force_n": float(mag.max())}
