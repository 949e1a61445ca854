"""The coverage raster: passes per cell, missed and over-sprayed area."""

import numpy as np
import pytest
from shapely.geometry import Point, box

from gcs.coverage.raster import CoverageGrid, figures, passes_per_cell, runs


def line(x0: float, x1: float, y: float, n: int = 41) -> np.ndarray:
    return np.column_stack([np.linspace(x0, x1, n), np.full(n, y)])


def test_runs_are_half_open_ranges() -> None:
    assert runs(np.array([0, 1, 1, 0, 1], bool)) == [(1, 3), (4, 5)]
    assert runs(np.zeros(3, bool)) == []


@pytest.mark.parametrize("res", [0.1, 0.25])
def test_adjacent_passes_one_swath_apart_neither_miss_nor_overlap(res: float) -> None:
    field = box(0, 0, 40, 6)
    grid = CoverageGrid.from_region(field, res)
    # Two passes 3 m apart with radius 1.5, run past both ends so the ends do not matter.
    tracks = [line(-2, 42, 1.5), line(-2, 42, 4.5)]
    count = passes_per_cell(grid, tracks, [np.ones(41, bool)] * 2, 1.5)
    fig = figures(grid, count)
    assert fig.sprayable_m2 == pytest.approx(240.0, rel=0.01)
    assert fig.missed_m2 <= 0.01 * fig.sprayable_m2
    assert fig.over_sprayed_m2 <= 0.01 * fig.sprayable_m2


def test_overlap_and_gap_are_measured() -> None:
    field = box(0, 0, 40, 10)
    grid = CoverageGrid.from_region(field, 0.1)
    # Passes at y = 1.5 and 3.5 overlap by 1 m; y = 8.5 leaves 5 m → 7 m unsprayed.
    tracks = [line(-2, 42, 1.5), line(-2, 42, 3.5), line(-2, 42, 8.5)]
    fig = figures(grid, passes_per_cell(grid, tracks, [np.ones(41, bool)] * 3, 1.5))
    assert fig.over_sprayed_m2 == pytest.approx(40.0, rel=0.05)  # 1 m × 40 m
    assert fig.missed_m2 == pytest.approx(40.0 * 2.0, rel=0.05)  # y 5 … 7
    assert fig.over_sprayed_pct == pytest.approx(100 * 40 / 400, rel=0.05)


def test_a_pass_that_crosses_itself_counts_once_but_two_passes_count_twice() -> None:
    field = box(0, 0, 20, 20)
    grid = CoverageGrid.from_region(field, 0.1)
    there_and_back = np.vstack([line(0, 20, 10), line(20, 0, 10)])
    one = passes_per_cell(grid, [there_and_back], [np.ones(len(there_and_back), bool)], 1.5)
    assert one.max() == 1
    two = passes_per_cell(grid, [line(0, 20, 10)] * 2, [np.ones(41, bool)] * 2, 1.5)
    assert two.max() == 2


def test_the_pump_runs_from_the_first_to_the_last_pump_on_sample() -> None:
    field = box(0, 0, 20, 4)
    grid = CoverageGrid.from_region(field, 0.1)
    xy = line(0, 20, 2, n=21)  # 1 m per sample
    on = np.zeros(21, bool)
    on[5:10] = True  # samples at x = 5 … 9
    count = passes_per_cell(grid, [xy], [on], 1.0)
    cols = np.nonzero(count.any(axis=0))[0]
    xs = grid.origin[0] + (cols + 0.5) * grid.resolution
    assert xs.min() == pytest.approx(4.0, abs=0.15) and xs.max() == pytest.approx(10.0, abs=0.15)


def test_holes_and_footprints_are_not_sprayable() -> None:
    region = box(0, 0, 10, 10).difference(Point(5, 5).buffer(2))
    grid = CoverageGrid.from_region(region, 0.1)
    assert grid.sprayable.sum() * grid.cell_area == pytest.approx(region.area, rel=0.01)
    with pytest.raises(ValueError, match="resolution"):
        CoverageGrid.from_region(region, 0.0)
