"""The re-fly stage's parts on small geometry: the lane lines legs are cut on, where legs
end and run in, and the placement that keeps two crossing drones apart."""

from __future__ import annotations

import numpy as np
import pytest
from shapely.geometry import box

from gcs.coverage.raster import CoverageGrid
from gcs.planning import refly
from gcs.planning.plan import PlanParams
from gcs.planning.refly_flight import (
    REFLY_TRANSIT_MARGIN,
    lane_lines,
    place,
    refly_keep_off,
    refly_run_in,
    share_at,
)


def _ext(pos: np.ndarray) -> refly.Extension:
    return refly.Extension(pos, np.zeros_like(pos), np.zeros_like(pos), np.ones(len(pos), bool))


K = np.linspace(0.0, 1.0, 101)[:, None]
EAST = np.hstack([10 * K, 0 * K])  # (0, 0) → (10, 0) in 100 steps
NORTH = np.hstack([5 + 0 * K, -5 + 10 * K])  # (5, −5) → (5, 5): crosses EAST at (5, 0)


def test_lane_lines_are_every_drones_line_of_every_lane() -> None:
    starts = np.array([[0.0, 0.0], [0.0, 6.0]])
    lines = lane_lines(0.0, starts, np.array([1.5, -1.5]))
    assert lines.tolist() == [-1.5, 1.5, 4.5, 7.5]
    # lanes heading north: offsets along the left normal (west)
    north = lane_lines(np.pi / 2, np.array([[0.0, 0.0], [6.0, 0.0]]), np.array([1.5, -1.5]))
    assert north.tolist() == [-7.5, -4.5, -1.5, 1.5]


def test_legs_end_beyond_the_transits_margin() -> None:
    assert refly_keep_off(1.2) == pytest.approx(1.2 + REFLY_TRANSIT_MARGIN + 0.05)


def test_the_run_in_reaches_the_pumps_run_speed() -> None:
    """(1.2 × 0.2 m/s)² / (2 · 0.65 · 2 m/s²), within a headland; under dose control the
    floor is the pump's min speed, 1 m/s."""
    assert refly_run_in(PlanParams(), None, 1.2) == (pytest.approx(0.24**2 / 2.6), None)
    assert refly_run_in(PlanParams(headland=0.01), None, 1.2)[0] == 0.01
    dosed = PlanParams(application_rate_l_ha=25.0)
    assert refly_run_in(dosed, None, 1.2)[0] == pytest.approx(1.2**2 / 2.6)


def test_share_at_reads_cells_and_is_zero_outside() -> None:
    grid = CoverageGrid.from_region(box(0, 0, 4, 4), 1.0)
    ny, nx = grid.shape
    share = 1.0 + np.arange(ny * nx, dtype=float).reshape(grid.shape)
    got = share_at(grid, share, np.array([[0.5, 0.5], [1.5, 0.5], [0.5, 1.5], [50.0, 50.0]]))
    assert (got[1] - got[0], got[2] - got[0], got[3]) == (1.0, float(nx), 0.0)


def test_two_crossing_drones_are_staggered_by_the_fewest_steps_that_keep_them_apart() -> None:
    """Started together both reach (5, 0) at step 50. Delays are tried 10 steps apart; 20
    steps still brings them within 2 m, 30 passes the second 3 m behind the first."""
    starts, last = place([_ext(EAST), _ext(NORTH)], np.array([EAST[0], NORTH[0]]), 2.0, 1200)
    assert starts.tolist() == [0, 30] and last == 131
    a = EAST[np.clip(np.arange(131), 0, 100)]
    b = NORTH[np.clip(np.arange(131) - 30, 0, 100)]
    assert np.linalg.norm(a - b, axis=1).min() >= 2.0


def test_a_drone_without_legs_hovers_and_too_short_a_wait_fails() -> None:
    empty = refly.Extension(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0, bool))
    starts, last = place([_ext(EAST), empty], np.array([EAST[0], [20.0, 0.0]]), 2.0, 1200)
    assert starts.tolist() == [0, 0] and last == 101
    assert place([_ext(EAST), _ext(NORTH)], np.array([EAST[0], NORTH[0]]), 2.0, 10) is None
