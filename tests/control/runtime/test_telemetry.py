import numpy as np

from control.runtime.api import TELEMETRY_COLUMNS
from control.runtime.telemetry import COLUMN_SLICES, ROW_WIDTH, TelemetryRing


def _write(ring, t):
    row = ring.row()
    row[:] = t
    row[COLUMN_SLICES["t_s"]] = t
    ring.commit()


def test_columns_cover_the_row_without_overlap():
    assert ROW_WIDTH == sum(TELEMETRY_COLUMNS.values())
    covered = np.zeros(ROW_WIDTH, int)
    for sl in COLUMN_SLICES.values():
        covered[sl] += 1
    assert np.all(covered == 1)


def test_since_returns_newer_rows_in_order_after_wrapping():
    ring = TelemetryRing(capacity=100)
    for k in range(250):
        _write(ring, k * 0.001)
    cols = ring.since(0.2)
    assert np.allclose(cols["t_s"], np.arange(201, 250) * 0.001)
    assert cols["x_hat"].shape == (49, 4)
    assert cols["p_chamber_pa"].shape == (49, 8)
    # once wrapped, the newest capacity - 1 rows are readable: the slot being written
    # next is the oldest and is never handed out
    assert ring.latest(1000).shape == (99, ROW_WIDTH)
    assert ring.latest(1000)[0, 0] == 151 * 0.001


def test_returned_columns_are_copies():
    ring = TelemetryRing(capacity=10)
    _write(ring, 1.0)
    cols = ring.since(0.0)
    cols["x_hat"][:] = -5
    assert ring.since(0.0)["x_hat"][0, 0] == 1.0
