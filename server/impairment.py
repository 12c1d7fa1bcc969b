"""The learned impairment map: RBF grid (Appendix A, eqs. 27-29) and forces on it."""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = [
    "GRID_SHAPE",
    "GRID_SIGMA_M",
    "GRID_SPACING_M",
    "grid_centres",
    "grid_spec",
    "map_forces",
    "map_summary",
]

#: Eight divisions left to right (x), five in and out (y), three down to up (z).
GRID_SHAPE = (8, 5, 3)
#: Grid spacing, m (10 cm, Appendix A).
GRID_SPACING_M = 0.1
#: RBF width sigma, m (7.62 cm, Appendix A).
GRID_SIGMA_M = 0.0762


def grid_spec(centre_m: tuple[float, float, float] | list[float]) -> dict[str, Any]:
    """The grid description stored with every map."""
    return {
        "centre_m": [float(c) for c in centre_m],
        "spacing_m": GRID_SPACING_M,
        "shape": list(GRID_SHAPE),
        "sigma_m": GRID_SIGMA_M,
    }


def grid_centres(grid: dict[str, Any]) -> np.ndarray:
    """RBF centres mu_n, shape (N, 3), in C order over (x, y, z): z varies fastest.

    The order must match the controller's a_hat layout (n = (ix * ny + iy) * nz + iz).
    """
    shape = tuple(int(s) for s in grid["shape"])
    h = float(grid["spacing_m"])
    axes = [
        float(c) + h * (np.arange(n) - (n - 1) / 2.0)
        for c, n in zip(grid["centre_m"], shape, strict=True)
    ]
    X, Y_, Z = np.meshgrid(*axes, indexing="ij")
    return np.stack([X.ravel(), Y_.ravel(), Z.ravel()], axis=1)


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
