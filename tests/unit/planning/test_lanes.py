import math

import numpy as np
import pytest
import shapely
from shapely import affinity
from shapely.geometry import Polygon, box

from gcs.planning.field import FieldError
from gcs.planning.lanes import field_height, fitted_spacing, longest_edge_heading, plan_lanes


def lane_lines(plan):
    return [shapely.LineString([ln.start, ln.end]) for ln in plan.lanes]


def test_paper_rectangle_gives_six_alternating_lanes_along_x() -> None:
    plan = plan_lanes(box(0, 0, 150, 90), 15.0)
    assert plan.heading == pytest.approx(0.0)
    assert len(plan.lanes) == 6 and plan.cell_count == 1
    ys = [ln.start[1] for ln in plan.lanes]
    assert ys == pytest.approx([7.5, 22.5, 37.5, 52.5, 67.5, 82.5])
    dirs = [np.sign(ln.end[0] - ln.start[0]) for ln in plan.lanes]
    assert dirs == [1, -1, 1, -1, 1, -1]
    for ln in plan.lanes:
        assert sorted([ln.start[0], ln.end[0]]) == pytest.approx([0.0, 150.0])


def test_rotated_field_lanes_follow_its_longest_edge() -> None:
    rect = affinity.rotate(box(0, 0, 150, 90), 30, origin=(0, 0))
    assert math.degrees(longest_edge_heading(rect)) == pytest.approx(30.0)
    plan = plan_lanes(rect, 15.0)
    assert len(plan.lanes) == 6
    for line in lane_lines(plan):
        assert math.degrees(
            math.atan2(line.coords[1][1] - line.coords[0][1], line.coords[1][0] - line.coords[0][0])
        ) % 180 == pytest.approx(30.0)
        assert rect.buffer(1e-6).contains(line)


def test_given_heading_is_used() -> None:
    plan = plan_lanes(box(0, 0, 150, 90), 15.0, heading=math.pi / 2)
    assert len(plan.lanes) == 10  # 150 m across in bands of 15 m


def test_u_shaped_field_is_decomposed_so_no_lane_crosses_the_gap() -> None:
    u = Polygon([(0, 0), (120, 0), (120, 90), (80, 90), (80, 30), (40, 30), (40, 90), (0, 90)])
    plan = plan_lanes(u, 15.0)
    assert plan.cell_count >= 3  # the base and the two arms
    arm_lanes = [ln for ln in plan.lanes if ln.start[1] - 7.5 >= 30.0]
    assert arm_lanes
    for ln in arm_lanes:
        x0, x1 = ln.spray_span
        assert x1 <= 40.0 + 1e-6 or x0 >= 80.0 - 1e-6, ln
    # Boustrophedon inside a cell: neighbours in one cell alternate direction.
    for a, b in zip(plan.lanes, plan.lanes[1:], strict=False):
        if a.cell == b.cell:
            assert np.sign(a.end[0] - a.start[0]) == -np.sign(b.end[0] - b.start[0])


def test_every_part_of_a_concave_field_is_in_some_lane_band() -> None:
    u = Polygon([(0, 0), (120, 0), (120, 90), (80, 90), (80, 30), (40, 30), (40, 90), (0, 90)])
    plan = plan_lanes(u, 15.0)
    bands = shapely.union_all(
        [
            box(ln.spray_span[0], ln.start[1] - 7.5, ln.spray_span[1], ln.start[1] + 7.5)
            for ln in plan.lanes
        ]
    )
    assert u.difference(bands).area < 1e-6


def test_headland_that_eats_the_field_is_an_error() -> None:
    with pytest.raises(FieldError, match="headland"):
        plan_lanes(box(0, 0, 10, 10), 15.0, headland=6.0)


@pytest.mark.parametrize("height", [4.0, 8.89, 19.5, 20.0, 22.0, 29.4, 29.44, 31.7, 90.0])
@pytest.mark.parametrize("overlap", [0.05, 0.1, 0.3])
def test_fitted_spacing_covers_the_width_with_at_least_the_overlap(height, overlap) -> None:
    """m lines s apart, the outer swaths hanging overlap/2 past each edge: every point of
    the width under a swath, neighbours overlapping by ≥ overlap, and no line more than
    needed (one line fewer would leave them less)."""
    swath = 5.0
    s, inset = fitted_spacing(height, swath, overlap)
    assert s <= swath - overlap + 1e-9  # at least the overlap asked, never a little less
    if inset == 0.0:  # one line, or too few to spread: one step apart, the last band flush
        assert s == pytest.approx(swath - overlap)
        return
    m = round((height + overlap - swath) / s) + 1
    first = swath / 2 - overlap / 2
    lines = first + s * np.arange(m)
    assert lines[-1] == pytest.approx(height - first)  # flush at the far edge too
    assert m == 2 or (height + overlap - swath) / (m - 2) > swath - overlap
    assert s >= 0.9 * (swath - overlap)  # spread only where that costs little
    # plan_lanes tiles the width less the inset at each side: exactly m lines' worth
    assert height - 2 * inset == pytest.approx(m * s)


def test_plan_lanes_with_an_inset_puts_the_flush_band_on_the_others_lines() -> None:
    """24 m across, 2 lines a band: 5 lines 4.775 m apart need 3 bands; the last laid flush
    shares a line with the second, which its drone keeps off (not fresh)."""
    s, inset = fitted_spacing(24.0, 5.0, 0.1)
    assert s == pytest.approx(4.775)
    offsets = np.array([s / 2, -s / 2])
    lp = plan_lanes(box(0, 0, 40, 24), 2 * s, 0.0, line_offsets=offsets, inset=inset)
    ys = sorted({round(float(ln.start[1]) + o, 6) for ln in lp.lanes for o in offsets})
    assert len(ys) == 5  # the flush band's lower line is the second band's upper one
    assert np.allclose(np.diff(ys), s)
    assert ys[0] == pytest.approx(2.45) and ys[-1] == pytest.approx(24 - 2.45)
    assert field_height(box(0, 0, 40, 24), 0.0) == pytest.approx(24.0)


def test_a_field_few_lines_wide_keeps_its_lines_one_step_apart() -> None:
    """40 m × 4 m, 3 m swaths, 0.1 m overlap: spread evenly, two lines would be 1.1 m apart
    (every boundary sprayed 1.9 m twice); they stay 2.9 m apart instead."""
    assert fitted_spacing(4.0, 3.0, 0.1) == (pytest.approx(2.9), 0.0)
    assert fitted_spacing(3.0, 3.0, 0.1) == (pytest.approx(2.9), 0.0)  # one line
