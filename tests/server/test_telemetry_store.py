"""Telemetry chunks round-trip through float32 + zlib; range queries decimate."""

from __future__ import annotations

import numpy as np
import pytest

from control.params.geometry import RBF_SIGMA_M as GRID_SIGMA_M
from control.runtime.api import TELEMETRY_COLUMNS
from server.impairment import grid_centres, grid_spec, map_forces, map_summary
from server.telemetry import decimate_indices, decode_chunk, encode_chunk


def _samples(t0: float, n: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
    t = t0 + 1e-3 * np.arange(n)
    out = {"t_s": t}
    for name, width in TELEMETRY_COLUMNS.items():
        if name != "t_s":
            out[name] = rng.normal(size=(n,) if width == 1 else (n, width))
    return out


def test_round_trip_keeps_float32_precision_and_absolute_times() -> None:
    rng = np.random.default_rng(1)
    s = _samples(7200.0, 1000, rng)  # two hours in: float32 alone would keep only ~0.5 ms
    chunk = encode_chunk(3, s)
    assert (chunk.t_start_s, chunk.t_end_s, chunk.n_samples) == (7200.0, s["t_s"][-1], 1000)
    back = decode_chunk(chunk)
    assert set(back) == set(TELEMETRY_COLUMNS)
    np.testing.assert_allclose(back["t_s"], s["t_s"], atol=1e-6, rtol=0)
    for name, values in s.items():
        assert back[name].shape == values.shape
        np.testing.assert_allclose(back[name], values, rtol=1e-6, atol=1e-6)
    assert len(chunk.data) < sum(v.size * 4 for v in s.values()) * 1.01
    only = decode_chunk(chunk, ["x_hat"])
    assert set(only) == {"t_s", "x_hat"}
    with pytest.raises(KeyError):
        decode_chunk(chunk, ["nope"])


def test_encode_refuses_ragged_or_empty() -> None:
    with pytest.raises(ValueError):
        encode_chunk(1, {"t_s": np.zeros(0)})
    with pytest.raises(ValueError):
        encode_chunk(1, {"t_s": np.arange(3.0), "x_hat": np.zeros((2, 4))})


@pytest.mark.parametrize(("n", "points"), [(10, 20), (10, 10), (1000, 7), (1001, 2), (5, 1)])
def test_decimate_indices(n: int, points: int) -> None:
    idx = decimate_indices(n, points)
    assert len(idx) == min(n, points)
    assert np.all(np.diff(idx) > 0) and idx[0] == 0
    if points > 1:
        assert idx[-1] == n - 1


def test_map_forces_against_eq_27() -> None:
    grid = grid_spec((0.0, 0.4, -0.1))
    mu = grid_centres(grid)
    assert mu.shape == (120, 3)
    np.testing.assert_allclose(mu.mean(axis=0), [0.0, 0.4, -0.1], atol=1e-12)
    np.testing.assert_allclose(mu.max(axis=0) - mu.min(axis=0), [0.7, 0.4, 0.2], atol=1e-12)
    k = 40
    a_hat = np.zeros(360)
    a_hat[k] = 2.0  # x weight of RBF k
    a_hat[240 + k] = -1.0  # z weight of RBF k
    F = map_forces(a_hat, grid)
    np.testing.assert_allclose(F[k], [2.0, 0.0, -1.0], atol=1e-12)
    d = np.linalg.norm(mu - mu[k], axis=1)
    g = np.exp(-(d**2) / (2 * GRID_SIGMA_M**2))
    np.testing.assert_allclose(F[:, 0], 2.0 * g, atol=1e-12)
    np.testing.assert_allclose(F[:, 1], 0.0, atol=1e-12)
    s = map_summary(F)
    assert s["max_abs_force_n"] == pytest.approx(np.sqrt(5.0))
    assert s["mean_abs_force_n"] == pytest.approx(np.mean(np.sqrt(5.0) * g))
